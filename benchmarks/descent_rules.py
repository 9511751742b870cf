"""Which positions to drop when a frontier rung is seeded from the one above: the two rules measured.

For every EVO rung of a frontier whose schedule was accepted, the schedule is cut down to each lower
rung's K by ``thin`` (each unit keeps its share, evenly spread over its steps) and by ``prior``
(the least informative positions by the rung's redundancy prior go first), and each cut is scored
on the formal protocol (the frontier's target decides). A random cut of the same K is the control.

    python benchmarks/descent_rules.py runs/pusht_v_m8-evo-frontier --out docs/results/pusht_v_descent_rules.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import optuna
import torch


def main(argv=None) -> int:
    from evo_opt.policy.checkpoint import load_any_policy
    from evo_opt.search.redundancy import study_prior
    from evo_opt.policy.schedule import Schedule
    from evo_opt.objectives.rollout import Protocol, RolloutObjective

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="a frontier's run folder (holds frontier.json and the rungs' folders)")
    parser.add_argument("--out", help="write the table as JSON here")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    folder = Path(args.folder)
    result = json.loads((folder / "frontier.json").read_text())
    storage = result["storage"]
    rungs = sorted((p for p in result["points"] if p["method"] == "evo"), key=lambda p: -p["m"])
    policy = load_any_policy(result["checkpoint"])
    objective = RolloutObjective(policy, result["task"], 0, Protocol(**result["protocol"]))
    rows = []
    for upper, lower in zip(rungs, rungs[1:]):
        if not upper["accepted"]:
            break
        study = optuna.load_study(study_name=upper["study"], storage=storage)
        accepted = Schedule.load(folder / upper["study"] / "best_schedule.json")
        prior = study_prior(study)[0]
        k = lower["k"]
        for rule, cut in (("thin", accepted.cut_to(k)), ("prior", accepted.cut_to(k, prior)), ("random", accepted.random_subset(k, np.random.default_rng(0)))):
            formal = objective.formal(cut)["mean_score"]
            rows.append({"from": upper["key"], "to_k": k, "rule": rule, "formal": formal,
                         "accepted": formal >= result["target"], "signature": cut.signature()})
            print(f"{upper['key']} -> K={k} by {rule}: formal {formal:.3f} ({'accepted' if formal >= result['target'] else 'below target'})",
                  flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps({"frontier": str(folder / "frontier.json"), "target": result["target"],
                                              "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
