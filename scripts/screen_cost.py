"""What the open-loop screen costs per schedule against a quick rollout evaluation, per task, measured side by side.

    python scripts/screen_cost.py --json docs/results/screen_cost.json

For each task's shipped policy: the bank (--bank-episodes uncached rollouts from evo_opt.search.fidelity.BANK_SEED_START,
recorded once per search), the uncached reference actions on it (once per search), then --schedules random
schedules at M = --m: each one's open-loop error (the screen's cost per schedule) and, for the first --quick of
them, the quick evaluation the search would otherwise play (20 episodes from the quick seeds, as the presets). One
torch thread, one process: the figures are comparable across tasks and with each other.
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

TASKS = {"pusht": "checkpoints/pusht_v", "lift": "checkpoints/lift", "can": "checkpoints/can", "square": "checkpoints/square"}


def main(argv=None) -> int:
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.sim.evaluate import evaluate
    from evo_opt.search.fidelity import BANK_SEED_START, ObservationBank
    from evo_opt.policy.schedule import Schedule

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--m", type=int, default=8)
    ap.add_argument("--bank-episodes", type=int, default=4)
    ap.add_argument("--schedules", type=int, default=5)
    ap.add_argument("--quick", type=int, default=1, help="of the schedules, this many also get a quick evaluation")
    ap.add_argument("--quick-episodes", type=int, default=20)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for task in args.tasks:
        policy = load_policy(TASKS[task])
        c = policy.config
        rng = np.random.default_rng(0)
        schedules = [Schedule.random(args.m * 3 * c.n_layer, rng, c.n_layer, c.num_inference_steps) for _ in range(args.schedules)]
        start = time.perf_counter()
        bank = ObservationBank.record(policy, task, args.bank_episodes, BANK_SEED_START)
        bank_s = time.perf_counter() - start
        start = time.perf_counter()
        bank.actions(policy)  # what error() computes once per policy: the uncached reference
        reference_s = time.perf_counter() - start
        bank._reference[id(policy)] = bank.actions(policy)
        errors = []
        for schedule in schedules:
            start = time.perf_counter()
            bank.error(policy, schedule)
            errors.append(time.perf_counter() - start)
        quick = []
        for schedule in schedules[:args.quick]:
            start = time.perf_counter()
            evaluate(policy, task, n_episodes=args.quick_episodes, n_groups=1, seed_start=300000, schedule=schedule,
                     progress=False)
            quick.append(time.perf_counter() - start)
        row = {"task": task, "checkpoint": TASKS[task], "k": schedules[0].k, "bank_queries": int(bank.obs.shape[0]),
               "bank_episodes": args.bank_episodes, "bank_s": round(bank_s, 1), "reference_s": round(reference_s, 2),
               "openloop_s_median": round(statistics.median(errors), 2), "openloop_s": [round(e, 2) for e in errors],
               "quick_episodes": args.quick_episodes, "quick_s": [round(q, 1) for q in quick],
               "quick_over_openloop": round(statistics.median(quick) / statistics.median(errors), 1) if quick else None}
        print(json.dumps(row), flush=True)
        rows.append(row)
    if args.json:
        Path(args.json).write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "threads": 1, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
