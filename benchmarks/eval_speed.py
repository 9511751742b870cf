"""Wall time of the quick evaluation (20 episodes) and of batched vs one-at-a-time rollouts.

    python benchmarks/eval_speed.py --checkpoint checkpoints/pusht --repeats 5
    python benchmarks/eval_speed.py --checkpoint checkpoints/lift --schedule uniform:8 --repeats 3

Runs, side by side and alternating, the batched lockstep evaluator (one ``predict_action`` per
chunk for all live episodes) with its envs in this process, the same with the envs in
``--workers`` worker processes (pipelined with the policy), and a plain loop that plays the same
episodes one at a time, all under the same cache schedule (default: random K=192); prints the
median wall time of each and the ratios. Episodes and seeds are the study presets' quick
protocol; the batch size is the task's default (robosuite: 10 envs, refilled as episodes end).
Each evaluator builds its envs once, before the timed runs (the time is reported apart), as a
search worker does.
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
from evo_opt.policy.cache import apply_schedule  # noqa: E402
from evo_opt.policy.checkpoint import checkpoint_task, load_policy  # noqa: E402
from evo_opt.sim.evaluate import LockstepEvaluator, default_batch_size  # noqa: E402
from evo_opt.policy.schedule import Schedule  # noqa: E402
from evo_opt.sim.tasks import get_task  # noqa: E402
from evo_opt.objectives.rollout import Protocol  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/pusht")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--schedule", default="random:192:0", help="as evaluate --schedule")
    parser.add_argument("--batch-size", type=int, default=None, help="envs of the batched variants (default: the task's, else --episodes)")
    parser.add_argument("--skip-one-at-a-time", action="store_true")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2, help="env worker processes of the third variant")
    parser.add_argument("--json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy(args.checkpoint)
    task = get_task(checkpoint_task(args.checkpoint) or "pusht")
    schedule = Schedule.from_spec(args.schedule, policy.config.n_layer, policy.config.num_inference_steps)
    apply_schedule(policy, schedule)
    seeds = list(range(Protocol.quick_seed_start, Protocol.quick_seed_start + args.episodes))
    batch = args.batch_size or default_batch_size(task, args.episodes)
    variants = {"batched": (batch, 0), f"batched_{args.workers}_workers": (batch, args.workers)}
    if not args.skip_one_at_a_time:
        variants["one_at_a_time"] = (1, 0)
    evaluators, build_s = {}, {}
    for name, (size, workers) in variants.items():
        start = time.perf_counter()
        evaluators[name] = LockstepEvaluator(task, size, workers)
        if workers:  # worker processes build their envs asynchronously: wait for them with one reset
            evaluators[name].run(policy, seeds[:1], progress=False)
        build_s[name] = time.perf_counter() - start
        print(f"{name}: {size} envs, {workers} workers, built in {build_s[name]:.1f} s", flush=True)
    times = {name: [] for name in evaluators}
    env_steps, scores = {}, {}
    for r in range(args.repeats):
        for name, ev in evaluators.items():
            start = time.perf_counter()
            episodes = ev.run(policy, seeds, progress=False)
            times[name].append(time.perf_counter() - start)
            # the variants batch the policy's noise differently, so their episodes (and lengths) differ
            env_steps[name] = sum(e.steps for e in episodes)
            scores[name] = float(np.mean([e.score for e in episodes]))
            print(f"repeat {r + 1}: {name} {times[name][-1]:.2f} s, mean score {scores[name]:.3f}, "
                  f"{env_steps[name]} env steps", flush=True)
    for ev in evaluators.values():
        ev.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    baseline = "one_at_a_time" if "one_at_a_time" in med else "batched"
    ratios = {k: med[baseline] / v for k, v in med.items() if k != baseline}
    steps_per_s = {k: env_steps[k] / v for k, v in med.items()}
    throughput_ratios = {k: steps_per_s[k] / steps_per_s[baseline] for k in med if k != baseline}
    out = {"task": task.name, "episodes": args.episodes, "k": schedule.k, "schedule": args.schedule,
           "batch_size": batch, "threads": args.threads, "workers": args.workers, "checkpoint": args.checkpoint,
           "median_s": med, f"ratio_vs_{baseline}": ratios, "times_s": times, "build_s": build_s,
           "mean_score": scores, "env_steps": env_steps, "env_steps_per_s": steps_per_s,
           f"steps_per_s_ratio_vs_{baseline}": throughput_ratios}
    print(f"{task.name}, {args.episodes} episodes, K={schedule.k}: " + ", ".join(f"{k} median {v:.2f} s" for k, v in med.items()))
    print(f"ratio to {baseline}: " + ", ".join(f"{k} {v:.2f}x" for k, v in ratios.items()))
    print("env steps per second: " + ", ".join(f"{k} {v:.0f}" for k, v in steps_per_s.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
