"""Wall time of the quick evaluation (20 Push-T episodes) and of batched vs one-at-a-time rollouts.

    python benchmarks/eval_speed.py --checkpoint checkpoints/pusht --repeats 5

Runs, side by side and alternating, the batched lockstep evaluator (one ``predict_action`` per
chunk for all live episodes) with its envs in this process, the same with the envs in
``--workers`` worker processes (pipelined with the policy), and a plain loop that plays the same
20 episodes one at a time, all under the same random K=192 schedule; prints the median wall
time of each and the ratios. Episodes and seeds are the study preset's quick protocol.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evo_opt.cache import apply_schedule  # noqa: E402
from evo_opt.checkpoint import load_policy  # noqa: E402
from evo_opt.evaluate import LockstepEvaluator  # noqa: E402
from evo_opt.schedule import Schedule  # noqa: E402
from objectives.rollout import Protocol  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/pusht")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--k", type=int, default=192)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2, help="env worker processes of the third variant")
    parser.add_argument("--json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy(args.checkpoint)
    cfg = policy.config
    schedule = Schedule.random(args.k, np.random.default_rng(0), cfg.n_layer, cfg.num_inference_steps)
    apply_schedule(policy, schedule)
    seeds = list(range(Protocol.quick_seed_start, Protocol.quick_seed_start + args.episodes))
    evaluators = {"batched": LockstepEvaluator("pusht", args.episodes),
                  f"batched_{args.workers}_workers": LockstepEvaluator("pusht", args.episodes, args.workers),
                  "one_at_a_time": LockstepEvaluator("pusht", 1)}
    times = {name: [] for name in evaluators}
    for r in range(args.repeats):
        for name, ev in evaluators.items():
            start = time.perf_counter()
            episodes = ev.run(policy, seeds, progress=False)
            times[name].append(time.perf_counter() - start)
            print(f"repeat {r + 1}: {name} {times[name][-1]:.2f} s, mean score "
                  f"{np.mean([e.score for e in episodes]):.3f}", flush=True)
    for ev in evaluators.values():
        ev.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    ratios = {k: med["one_at_a_time"] / v for k, v in med.items() if k != "one_at_a_time"}
    out = {"episodes": args.episodes, "k": args.k, "threads": args.threads, "workers": args.workers,
           "checkpoint": args.checkpoint, "median_s": med, "ratio_vs_one_at_a_time": ratios, "times_s": times}
    print(f"{args.episodes} episodes, K={args.k}: " + ", ".join(f"{k} median {v:.2f} s" for k, v in med.items()))
    print("ratio to one-at-a-time: " + ", ".join(f"{k} {v:.2f}x" for k, v in ratios.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
