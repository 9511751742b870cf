"""Per-generation and per-origin quick scores of finished searches, and their trials as JSON.

    python scripts/search_stats.py runs/pusht_v_m8-evo runs/pusht_v_m8-random --json docs/results/pusht_v_m8_search/trials.json

For each run folder (its study is the folder's name, in ``study.db``): how many trials scored
at least 0.6 / 0.65 / 0.7 quick, the mean quick score per GA generation and per origin of the GA's
initial individuals (prior-guided or random). The JSON keeps every completed trial's number,
generation, origin and quick score, so the figures survive the run folders.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import optuna

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evo_opt.search.run_folder import load_run_study  # noqa: E402
from evo_opt.samplers.fixed_cardinality import trial_generation  # noqa: E402
from evo_opt.objectives.trial_schedule import ORIGIN_KEY  # noqa: E402


def trials_of(run_dir: Path) -> list[dict]:
    study = load_run_study(run_dir)
    rows = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        rows.append({"number": t.number, "generation": trial_generation(t),
                     "origin": t.user_attrs.get(ORIGIN_KEY), "quick": t.value})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = {}
    for run_dir in args.runs:
        rows = trials_of(run_dir)
        out[run_dir.name] = rows
        q = np.array([r["quick"] for r in rows])
        print(f"## {run_dir.name}: {len(rows)} trials, mean quick {q.mean():.3f}, best {q.max():.3f}; "
              + ", ".join(f"≥ {c}: {(q >= c).sum()}" for c in (0.6, 0.65, 0.7)))
        by_gen, by_origin = defaultdict(list), defaultdict(list)
        for r in rows:
            if r["generation"] is not None:
                by_gen[r["generation"]].append(r["quick"])
            if r["generation"] == 0 and r["origin"]:
                by_origin[r["origin"]].append(r["quick"])
        if by_gen:
            print("generation means: " + ", ".join(f"{g}: {np.mean(v):.3f}" for g, v in sorted(by_gen.items())))
            print("generation bests: " + ", ".join(f"{g}: {np.max(v):.3f}" for g, v in sorted(by_gen.items())))
        if by_origin:
            print("initial individuals: " + ", ".join(f"{o} {np.mean(v):.3f} (n={len(v)})" for o, v in sorted(by_origin.items())))
    if args.json:
        Path(args.json).write_text(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
