"""What a refactor must leave unchanged, as one JSON: of a run folder, every trial's state, values, schedule and
origin, the study's user attributes and the run's summary; of an output JSON (``evaluate --out``), its content; floats
to 12 digits (gym-pusht's coverage varies in its last bit between runs of the same code), times, dates, paths and
process ids left out. Two checkouts' digests of the same command are equal exactly when they played the same.

    python -m evo_opt.run study=pusht_m8 threads=1 study.max_evaluations=8 sampler.population_size=4 \\
        sampler.n_elites=2 final_eval=false runs_dir=runs/identity-before          # on the old checkout
    python scripts/identity_digest.py runs/identity-before/pusht_m8-evo --out before.json
    # the same two commands on the new checkout, with identity-after, then
    diff before.json after.json && echo identical
    python -m evo_opt.evaluate --checkpoint checkpoints/pusht --episodes 4 --schedule uniform:8 --out eval-before.json
    python scripts/identity_digest.py eval-before.json --out eval-before.digest.json   # likewise after, then diff
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import optuna

# times, dates and where things ran (a key's words, split at non-letters): differ between any two runs
VOLATILE = {"wall", "time", "date", "datetime", "path", "dir", "storage", "command", "started", "finished", "host", "pid",
            "worker"}


def volatile(key: str) -> bool:
    return bool(VOLATILE & set(re.split(r"[^a-z]+", key.lower())))


def rounded(value):
    """``value`` with floats to 12 significant digits and volatile keys dropped, recursively."""
    if isinstance(value, float):
        return float(f"{value:.12g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in sorted(value.items()) if not volatile(str(k))}
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    return value


def digest(run_dir: Path, study_name: str | None = None) -> dict:
    storage = f"sqlite:///{run_dir / 'study.db'}"
    name = study_name or run_dir.name
    study = optuna.load_study(study_name=name, storage=storage)
    trials = [{"number": t.number, "state": t.state.name, "values": t.values, "params": t.params,
               "user_attrs": t.user_attrs, "system_attrs": t.system_attrs} for t in study.get_trials(deepcopy=False)]
    summary = run_dir / "summary.json"
    return rounded({"study": name, "user_attrs": study.user_attrs, "trials": trials,
                    "summary": json.loads(summary.read_text()) if summary.exists() else None})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a run folder of python -m evo_opt.run (its study.db, summary.json), "
                                                   "or an output JSON file")
    parser.add_argument("--study", help="study name (default: the folder's name)")
    parser.add_argument("--out", type=Path, help="write the digest here (default: stdout)")
    args = parser.parse_args(argv)
    if args.run_dir.is_file():
        result = rounded(json.loads(args.run_dir.read_text()))
    elif (args.run_dir / "study.db").is_file():
        result = digest(args.run_dir, args.study)
    else:
        parser.error(f"{args.run_dir}: neither a JSON file nor a run folder with a study.db (python -m evo_opt.run's default storage)")
    text = json.dumps(result, indent=1, sort_keys=True) + "\n"
    if args.out:
        args.out.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
