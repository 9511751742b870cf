"""How a policy call's wall time grows with the batch: the ceiling of any batched evaluator.

    python benchmarks/policy_batch_scaling.py --checkpoint checkpoints/pusht --json docs/results/pusht_policy_batch_scaling.json

Times ``predict_action`` under one cache schedule (default: random K=192, as in
``eval_speed.py``) at batch 1 and batch ``--batch`` for each torch thread count, alternating,
median of ``--repeats`` calls after ``--warmup``. A lockstep evaluator of N episodes makes one
call at batch N where a one-at-a-time loop makes N calls at batch 1, so even with environments
that cost nothing its speedup cannot pass ``N * t(1) / t(N)``; the script prints that bound.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evo_opt.policy.cache import apply_schedule  # noqa: E402
from evo_opt.policy.checkpoint import load_policy  # noqa: E402
from evo_opt.policy.schedule import Schedule  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/pusht")
    parser.add_argument("--schedule", default="random:192:0", help="as evaluate --schedule; 'full' for none")
    parser.add_argument("--batch", type=int, default=20)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()
    policy = load_policy(args.checkpoint).eval()
    if args.schedule != "full":
        apply_schedule(policy, Schedule.from_spec(args.schedule, policy.config.n_layer, policy.config.num_inference_steps))
    c = policy.config
    generator = torch.Generator().manual_seed(0)
    obs = {b: {"obs": torch.rand(b, c.n_obs_steps, c.obs_dim, generator=generator)} for b in (1, args.batch)}
    times = {f"{t}_threads": {1: [], args.batch: []} for t in args.threads}
    for r in range(args.warmup + args.repeats):
        for t in args.threads:
            torch.set_num_threads(t)
            for b in (1, args.batch):
                start = time.perf_counter()
                policy.predict_action(obs[b], generator=generator)
                if r >= args.warmup:
                    times[f"{t}_threads"][b].append(time.perf_counter() - start)
    out = {"checkpoint": args.checkpoint, "schedule": args.schedule, "batch": args.batch, "repeats": args.repeats,
           "median_ms": {}, "bound": {}}
    for name, per_batch in times.items():
        med = {b: 1e3 * statistics.median(v) for b, v in per_batch.items()}
        bound = args.batch * med[1] / med[args.batch]
        out["median_ms"][name] = {str(b): round(m, 2) for b, m in med.items()}
        out["bound"][name] = round(bound, 2)
        print(f"{name}: batch 1 {med[1]:.1f} ms, batch {args.batch} {med[args.batch]:.1f} ms per call; "
              f"{args.batch} calls at batch 1 / one at batch {args.batch} = {bound:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
