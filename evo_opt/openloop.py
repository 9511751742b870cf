"""Does a schedule's open-loop error (:mod:`evo_opt.fidelity`) predict its closed-loop score?

``python -m evo_opt.openloop`` measures it: for schedules drawn as a search draws them at one budget (uniformly
random, guided by the redundancy prior as the GA's generation 0, and step-aligned: every unit refreshing at the same
random steps), the open-loop error on a bank of uncached rollouts' observations and the quick-protocol score (20
episodes from seed 300000, noise seed 0), and their Spearman correlation, overall and per kind:

    python -m evo_opt.openloop --checkpoint checkpoints/pusht_v --m 8 --schedules 210 --json docs/results/pusht_v_openloop.json
"""

from __future__ import annotations

import sys

import numpy as np

from evo_opt.cli import Parser, count, output_file, positive_int, threads, write_json
from evo_opt.fidelity import BANK_SEED_START, ObservationBank


KINDS = ("random", "guided", "aligned")
QUICK = {"n_episodes": 20, "seed_start": 300000, "noise_seed": 0}  # the study presets' quick protocol


def draw(kind: str, policy, m: int, prior, rng: np.random.Generator):
    """A schedule with K = 3 x n_layer x m, as a search draws it (``kind`` of :data:`KINDS`)."""
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.schedule import Schedule

    n_layers, n_steps = policy.config.n_layer, policy.config.num_inference_steps
    if kind == "aligned":
        steps = [0, *sorted(rng.choice(np.arange(1, n_steps), size=m - 1, replace=False).tolist())]
        return Schedule.together(steps, n_layers, n_steps)
    k = 3 * n_layers * m
    sampler = FixedCardinalityGASampler(n_items=3 * n_layers * n_steps, k=k, required=Schedule.required_items(n_layers, n_steps),
                                        prior=None if kind == "random" else prior.ravel())
    return Schedule.from_items(sampler.random_individual(rng, guided=kind == "guided").tolist(), n_layers, n_steps, k=k)


def spearman(x, y) -> float | None:
    from evo_opt.methods import pearson, ranks

    return pearson(ranks(x), ranks(y))


def main(argv=None) -> int:
    from evo_opt.checkpoint import CheckpointError, checkpoint_task, load_policy
    from evo_opt.evaluate import evaluate
    from evo_opt.redundancy import redundancy_prior
    from evo_opt.workers import use_threads

    parser = Parser(description="Does a schedule's open-loop error predict its quick-protocol score? (Spearman)")
    parser.add_argument("--checkpoint", default="checkpoints/pusht_v")
    parser.add_argument("--m", type=positive_int, default=8, help="refreshes per unit of every schedule (K = 3 x n_layer x M)")
    parser.add_argument("--schedules", type=positive_int, default=210, help="schedules in all, a third of each kind")
    parser.add_argument("--bank-episodes", type=positive_int, default=4)
    parser.add_argument("--seed", type=count, default=0)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--json", type=output_file, required=True)
    args = parser.parse_args(argv)
    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint)
        task = checkpoint_task(args.checkpoint) or "pusht"
        if not 1 <= args.m <= policy.config.num_inference_steps:
            raise ValueError(f"--m {args.m} is outside [1, {policy.config.num_inference_steps}]")
    except (CheckpointError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    bank = ObservationBank.record(policy, task, args.bank_episodes, BANK_SEED_START)
    prior = redundancy_prior(policy, task, metrics=("cosine",), n_episodes=2, max_queries=16)["cosine"]
    rng = np.random.default_rng(args.seed)
    rows = []
    for i in tqdm(range(args.schedules), desc="schedules", disable=None):
        kind = KINDS[i % len(KINDS)]
        schedule = draw(kind, policy, args.m, prior, rng)
        quick = evaluate(policy, task, QUICK["n_episodes"], 1, seed_start=QUICK["seed_start"], schedule=schedule,
                         noise_seed=QUICK["noise_seed"], progress=False)["mean_score"]
        rows.append({"kind": kind, "signature": schedule.signature(), "items": schedule.items(), "openloop_error": bank.error(policy, schedule), "quick": quick})
        write_json(args.json, _result(args, task, len(bank.obs), rows))  # kept as it goes: a long run can be read early
    result = _result(args, task, len(bank.obs), rows)
    print(f"| schedules (K = {3 * policy.config.n_layer * args.m}) | n | Spearman (open-loop error, quick score) |\n|---|---|---|")
    for name, value in result["spearman"].items():
        print(f"| {name} | {result['n'][name]} | {value:.3f} |" if value is not None else f"| {name} | {result['n'][name]} | - |")
    return 0


def _result(args, task: str, bank_size: int, rows: list[dict]) -> dict:
    groups = {"all": rows} | {k: [r for r in rows if r["kind"] == k] for k in KINDS}
    return {"checkpoint": args.checkpoint, "task": task, "m": args.m, "bank_queries": bank_size,
            "bank_episodes": args.bank_episodes, "bank_seed_start": BANK_SEED_START, "quick": QUICK,
            "n": {g: len(r) for g, r in groups.items()},
            "spearman": {g: spearman([x["openloop_error"] for x in r], [x["quick"] for x in r]) if len(r) > 2 else None
                         for g, r in groups.items()},
            "rows": rows}


if __name__ == "__main__":
    raise SystemExit(main())
