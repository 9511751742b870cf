"""Episodes a paired certificate spends, simulated at each task's full-precision score, and the minutes that costs.

For success/failure tasks (Lift, Can, Square) a lossless schedule is modelled as one that disagrees with full
precision on a fraction of the episodes, equally often each way (so its true retained score is 100%). For Push-T
(`--store`, a certify store of recorded paired episodes) each recorded schedule's pairs are resampled with
replacement (the bootstrap: its own retained fraction and per-episode spread) up to `--horizon` episodes. Each row:
median [p10, p90] episodes to a decision, the share certified within the cap, and the minutes at the measured
seconds per paired episode (--seconds TASK=S, full precision and the schedule both played).

    python scripts/certification_cost.py --out docs/results/certification_cost.json
    python scripts/certification_cost.py --store docs/results/pusht_v_frontier/certify_store.json --alpha 0.0333 \
        --horizon 20000 --sims 200 --seconds pusht=2.6 --out docs/results/pusht_v_frontier/certification_horizon.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from evo_opt.common import paired

# full precision's formal score of each shipped policy (docs/results_frontiers.md, q_base on the formal seeds)
SUCCESS_TASKS = {"lift": 0.96, "can": 0.90, "square": 0.58}


def simulate(c: np.ndarray, f: np.ndarray, margin: float, alpha: float) -> np.ndarray:
    """Episodes each simulated decision used (the cap where undecided) and whether it accepted."""
    y, m = paired._ratio_terms(c, f, 1 - margin)
    up, down = paired._crossed(y, np.full(c.shape[0], m), alpha)
    cap = c.shape[1]
    first_up = np.where(up.any(axis=1), up.argmax(axis=1), cap)
    first_down = np.where(down.any(axis=1), down.argmax(axis=1), cap)
    return np.minimum(np.minimum(first_up, first_down) + 1, cap), first_up < first_down


def bootstrap(store: dict, args, seconds: float | None, rng) -> list[dict]:
    """Per recorded schedule: episodes to a decision over ``args.sims`` resamplings of its pairs (with replacement,
    pairs kept together) up to ``args.horizon`` episodes."""
    runs: dict[str, dict[int, list]] = {}
    for key, scores in store.items():  # episodes:<digest>:<steps>:<noise seed>:<signature | uncached>:<first seed>:<chunk>
        *_, signature, first, _chunk = key.split(":")
        runs.setdefault(signature, {})[int(first)] = scores
    full = runs.pop("uncached")
    rows = []
    for signature, chunks in runs.items():
        seeds = sorted(set(chunks) & set(full))
        c = np.concatenate([chunks[s] for s in seeds])
        f = np.concatenate([full[s] for s in seeds])
        pick = rng.integers(0, len(c), (args.sims, args.horizon))
        used, accepted = simulate(c[pick], f[pick], args.margin, args.alpha)
        rows.append({"signature": signature, "recorded": int(len(c)), "retained": float(c.mean() / f.mean()),
                     "median": float(np.median(used)), "p10": float(np.percentile(used, 10)),
                     "p90": float(np.percentile(used, 90)), "certified_within_cap": float(accepted.mean()),
                     "hours_median": float(np.median(used)) * seconds / 3600 if seconds else None})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margin", type=float, default=0.03)
    parser.add_argument("--alpha", type=float, default=0.05, help="the first decision of a study at confidence 0.9")
    parser.add_argument("--cap", type=int, default=1000)
    parser.add_argument("--sims", type=int, default=1000)
    parser.add_argument("--disagree", type=float, nargs="+", default=[0.04, 0.08],
                        help="fractions of episodes on which the schedule and full precision disagree (at most 2 (1 - p))")
    parser.add_argument("--seconds", nargs="*", default=[], help="TASK=seconds per paired episode")
    parser.add_argument("--store", type=Path, help="a certify store: bootstrap each recorded schedule's paired episodes")
    parser.add_argument("--horizon", type=int, default=20000, help="--store: the episodes each resampled decision may use")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    seconds = {k: float(v) for k, v in (s.split("=") for s in args.seconds)}
    rng = np.random.default_rng(0)
    rows = []
    if args.store:
        rows = bootstrap(json.loads(args.store.read_text()), args, seconds.get("pusht"), rng)
        args.cap = args.horizon
    for task, p in ({} if args.store else SUCCESS_TASKS).items():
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
        if "signature" in row:
            print(f"{row['signature'][:12]}: retained {100 * row['retained']:.1f}% over {row['recorded']} pairs -> "
                  f"{row['median']:.0f} [{row['p10']:.0f}, {row['p90']:.0f}] episodes, certified {row['certified_within_cap']:.2f}")
            continue
        print(f"{row['task']}: p_full {row['p_full']}, {100 * row['disagree']:.0f}% of episodes disagree -> "
              f"{row['median']:.0f} [{row['p10']:.0f}, {row['p90']:.0f}] episodes, certified {row['certified_within_cap']:.2f}")
    if args.out:
        args.out.write_text(json.dumps({"margin": args.margin, "alpha": args.alpha, "cap": args.cap, "sims": args.sims,
                                        "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
