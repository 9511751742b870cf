"""Quick-protocol scores (20 episodes, seeds 300000..) of hand-built K = 192 schedules on Push-T:
do units need to refresh *together*? Quoted in docs/search.md.

    python scripts/pusht_schedule_probe.py [--prior-study runs/pusht_m8-evo]

Schedules (8 refreshes per unit, step 0 always):
- uniform: EfficientVLA, every unit at steps 0, 12, 25, ..., 87 (all units together);
- late / early: all units together at steps denser towards the end / the start of denoising;
- per-unit guided: 7 steps per unit drawn independently with p ~ (eps + w) over the unit's steps;
- per-unit systematic: 7 evenly spaced steps of the prior's CDF per unit, each unit with its own
  random phase (as evenly spread as uniform, but not together);
- prior-proportional counts: as systematic, with unit counts proportional to the unit's prior mass.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evo_opt.policy.checkpoint import load_policy  # noqa: E402
from evo_opt.sim.evaluate import evaluate  # noqa: E402
from evo_opt.search.redundancy import study_prior  # noqa: E402
from evo_opt.search.run_folder import load_run_study  # noqa: E402
from evo_opt.policy.schedule import Schedule  # noqa: E402

EPS = 0.005


def systematic(weights: np.ndarray, n: int, rng) -> list[int]:
    """Step 0 and n - 1 steps at evenly spaced quantiles (random phase) of ``weights`` over steps 1.."""
    cdf = np.cumsum(weights[1:])
    cdf /= cdf[-1]
    steps = np.searchsorted(cdf, (rng.random() + np.arange(n - 1)) / (n - 1)) + 1
    return sorted({0, *steps.tolist()})


def schedules(prior: np.ndarray, rng) -> dict[str, Schedule]:
    units, T = prior.shape
    L = units // 3
    together = lambda steps: Schedule.together(steps, L, T)  # noqa: E731
    out = {"uniform (all units together)": Schedule.uniform(L, T, 8),
           "late-dense, together": together([0, 30, 55, 72, 84, 92, 96, 99]),
           "early-dense, together": together([0, 4, 8, 16, 28, 45, 70, 99])}
    for i in range(2):
        pos = []
        for u in range(units):
            p = EPS + prior[u, 1:]
            pos += [(u, 0)] + [(u, int(t) + 1) for t in rng.choice(T - 1, 7, replace=False, p=p / p.sum())]
        out[f"per-unit guided #{i}"] = Schedule(pos, L, T)
    for i in range(2):
        out[f"per-unit systematic, own phase #{i}"] = Schedule(
            [(u, t) for u in range(units) for t in systematic(EPS + prior[u], 8, rng)], L, T)
    mass = (EPS + prior).sum(1)
    raw = mass / mass.sum() * 8 * units
    for i in range(2):
        counts = np.maximum(1, np.floor(raw)).astype(int)
        while counts.sum() < 8 * units:
            counts[np.argmax(raw - counts)] += 1
        pos = [(u, t) for u in range(units) for t in systematic(EPS + prior[u], int(counts[u]), rng)]
        out[f"prior-proportional counts #{i}"] = Schedule(pos, L, T)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="checkpoints/pusht")
    ap.add_argument("--prior-study", default="runs/pusht_m8-evo", help="run folder whose study holds the prior")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.checkpoint)
    study = load_run_study(args.prior_study)
    prior = study_prior(study)[0].reshape(3 * policy.config.n_layer, policy.config.num_inference_steps)
    rows = []
    print("| schedule (K = 192) | quick score (20 episodes) |\n|---|---|")
    for name, schedule in schedules(prior, np.random.default_rng(0)).items():
        assert schedule.k == 192, (name, schedule.k)
        score = evaluate(policy, "pusht", 20, 1, seed_start=300000, schedule=schedule, noise_seed=0, progress=False)["mean_score"]
        rows.append({"schedule": name, "quick": score})
        print(f"| {name} | {score:.3f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
