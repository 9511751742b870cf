"""Is the redundancy prior informative? Quick-protocol scores of the GA's initial individuals.

For each prior metric (cosine = paper Eq. 7, MSE, L1, Wasserstein-1), draws ``--n`` guided
individuals exactly as the GA's generation 0 does (``p ∝ (eps + w)^gamma`` over the free
positions, step 0 of every unit required) and ``--n`` uniformly random ones, and scores each on
the quick protocol (20 episodes from seed 300000, noise seed 0). An informative prior scores
above random. Quoted in docs/search.md.

    python scripts/prior_probe.py --checkpoint checkpoints/pusht_v --n 8 --json docs/results/pusht_v_prior_probe.json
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
from evo_opt.search.redundancy import METRICS, redundancy_prior  # noqa: E402
from evo_opt.policy.schedule import Schedule  # noqa: E402
from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="checkpoints/pusht_v")
    ap.add_argument("--task", default="pusht")
    ap.add_argument("--refreshes-per-unit", type=int, default=8)
    ap.add_argument("--n", type=int, default=8, help="individuals per group")
    ap.add_argument("--gamma", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)

    policy = load_policy(args.checkpoint)
    L, T = policy.config.n_layer, policy.config.num_inference_steps
    k = 3 * L * args.refreshes_per_unit
    priors = redundancy_prior(policy, args.task, metrics=METRICS, n_episodes=2, max_queries=16)
    groups = {"random": None} | {m: np.asarray(priors[m]).ravel() for m in METRICS}
    rows = []
    print(f"| individuals (K = {k}) | quick scores | mean |\n|---|---|---|")
    for name, prior in groups.items():
        sampler = FixedCardinalityGASampler(n_items=3 * L * T, k=k, required=Schedule.required_items(L, T),
                                            prior=prior, prior_gamma=args.gamma, seed=args.seed)
        rng = np.random.default_rng([args.seed, len(rows)])
        scores = []
        for _ in range(args.n):
            items = sampler.random_individual(rng, guided=prior is not None)
            schedule = Schedule.from_items(items.tolist(), L, T, k=k)
            scores.append(evaluate(policy, args.task, 20, 1, seed_start=300000, schedule=schedule, noise_seed=0,
                                   progress=False)["mean_score"])
        rows.append({"group": name, "scores": scores, "mean": float(np.mean(scores))})
        print(f"| {name} | {', '.join(f'{s:.3f}' for s in scores)} | {np.mean(scores):.3f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"checkpoint": args.checkpoint, "k": k, "gamma": args.gamma,
                                               "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
