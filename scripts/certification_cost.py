"""Episodes a paired certificate spends, simulated at each task's full-precision score, and the minutes that costs.

For success/failure tasks (Lift, Can, Square) a lossless schedule is modelled as one that disagrees with full
precision on a fraction of the episodes, equally often each way (so its true retained score is 100%); for Push-T
the certify runs measure it directly (docs/acceptance.md). Each row:
median [p10, p90] episodes to a decision, the share certified within the cap, and the minutes at the measured
seconds per paired episode (--seconds TASK=S, full precision and the schedule both played).

    python scripts/certification_cost.py --out docs/results/certification_cost.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from evo_opt import paired

# full precision's formal score of each shipped policy (docs/RESULTS.md, q_base on the formal seeds)
SUCCESS_TASKS = {"lift": 0.96, "can": 0.90, "square": 0.58}


def simulate(c: np.ndarray, f: np.ndarray, margin: float, alpha: float) -> np.ndarray:
    """Episodes each simulated decision used (the cap where undecided) and whether it accepted."""
    y, m = paired._ratio_terms(c, f, 1 - margin)
    up, down = paired._crossed(y, np.full(c.shape[0], m), alpha)
    cap = c.shape[1]
    first_up = np.where(up.any(axis=1), up.argmax(axis=1), cap)
    first_down = np.where(down.any(axis=1), down.argmax(axis=1), cap)
    return np.minimum(np.minimum(first_up, first_down) + 1, cap), first_up < first_down


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margin", type=float, default=0.03)
    parser.add_argument("--alpha", type=float, default=0.05, help="the first decision of a study at confidence 0.9")
    parser.add_argument("--cap", type=int, default=1000)
    parser.add_argument("--sims", type=int, default=1000)
    parser.add_argument("--disagree", type=float, nargs="+", default=[0.04, 0.08],
                        help="fractions of episodes on which the schedule and full precision disagree (at most 2 (1 - p))")
    parser.add_argument("--seconds", nargs="*", default=[], help="TASK=seconds per paired episode")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    seconds = {k: float(v) for k, v in (s.split("=") for s in args.seconds)}
    rng = np.random.default_rng(0)
    rows = []
    for task, p in SUCCESS_TASKS.items():
        for q in args.disagree:
            f = rng.random((args.sims, args.cap)) < p
            # half the disagreements lose a success, half gain one: rates q / 2p and q / 2(1 - p) keep the mean
            u = rng.random((args.sims, args.cap))
            c = np.where(f, u >= q / (2 * p), u < q / (2 * (1 - p))).astype(float)
            f = f.astype(float)
            used, accepted = simulate(c, f, args.margin, args.alpha)
            rows.append({"task": task, "p_full": p, "disagree": q, "median": float(np.median(used)),
                         "p10": float(np.percentile(used, 10)), "p90": float(np.percentile(used, 90)),
                         "certified_within_cap": float(accepted.mean()),
                         "minutes_median": float(np.median(used)) * seconds[task] / 60 if task in seconds else None})
    for row in rows:
        print(f"{row['task']}: p_full {row['p_full']}, {100 * row['disagree']:.0f}% of episodes disagree -> "
              f"{row['median']:.0f} [{row['p10']:.0f}, {row['p90']:.0f}] episodes, certified {row['certified_within_cap']:.2f}")
    if args.out:
        args.out.write_text(json.dumps({"margin": args.margin, "alpha": args.alpha, "cap": args.cap, "sims": args.sims,
                                        "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
