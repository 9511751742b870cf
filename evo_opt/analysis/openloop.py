"""Does a schedule's open-loop error (:mod:`evo_opt.search.fidelity`) predict its closed-loop score?

``python -m evo_opt.openloop`` measures it: for schedules drawn as a search draws them at one budget (uniformly
random, guided by the redundancy prior as the GA's generation 0, and step-aligned: every unit refreshing at the same
random steps), the open-loop error on a bank of uncached rollouts' observations and the quick-protocol score (20
episodes from seed 300000, noise seed 0; ``--quick-episodes``), and their Spearman correlation, overall and per kind:

    python -m evo_opt.openloop --checkpoint checkpoints/pusht_v --m 8 --schedules 210 --json docs/results/pusht_v_openloop.json

or, where rollouts are dear (robosuite), for the schedules searches have already evaluated, with their quick scores
(each search's own quick protocol), so only the open-loop errors are computed (``--from-study RUN_DIR``, repeatable;
the kind of a row is its search's sampler). Beside the JSON it draws quick score against open-loop error
(``<json stem>.html``, and ``.png`` where kaleido works); ``--figure-only`` draws it again from the JSON alone.
"""

from __future__ import annotations

import sys

import numpy as np

from evo_opt.common.arguments import Parser, count, output_file, positive_int, threads

from evo_opt.common.files import write_json
from evo_opt.search.fidelity import BANK_SEED_START, ObservationBank


KINDS = ("random", "guided", "aligned")
QUICK = {"n_episodes": 20, "seed_start": 300000, "noise_seed": 0}  # the study presets' quick protocol


def draw(kind: str, policy, m: int, prior, rng: np.random.Generator):
    """A schedule with K = 3 x n_layer x m, as a search draws it (``kind`` of :data:`KINDS`)."""
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.policy.schedule import Schedule

    n_layers, n_steps = policy.config.n_layer, policy.config.num_inference_steps
    if kind == "aligned":
        steps = [0, *sorted(rng.choice(np.arange(1, n_steps), size=m - 1, replace=False).tolist())]
        return Schedule.together(steps, n_layers, n_steps)
    k = 3 * n_layers * m
    sampler = FixedCardinalityGASampler(n_items=3 * n_layers * n_steps, k=k, required=Schedule.required_items(n_layers, n_steps),
                                        prior=None if kind == "random" else prior.ravel())
    return Schedule.from_items(sampler.random_individual(rng, guided=kind == "guided").tolist(), n_layers, n_steps, k=k)


def spearman(x, y) -> float | None:
    from evo_opt.analysis.methods import pearson, ranks

    return pearson(ranks(x), ranks(y))


def main(argv=None) -> int:
    from evo_opt.policy.checkpoint import CheckpointError, checkpoint_task, load_policy
    from evo_opt.sim.evaluate import LockstepEvaluator, default_batch_size, evaluate
    from evo_opt.search.redundancy import redundancy_prior
    from evo_opt.sim.tasks import get_task
    from evo_opt.common.workers import use_threads

    parser = Parser(description="Does a schedule's open-loop error predict its quick-protocol score? (Spearman)")
    parser.add_argument("--checkpoint", default="checkpoints/pusht_v")
    parser.add_argument("--m", type=positive_int, default=8, help="refreshes per unit of every schedule (K = 3 x n_layer x M)")
    parser.add_argument("--schedules", type=positive_int, default=210, help="schedules in all, a third of each kind")
    parser.add_argument("--bank-episodes", type=positive_int, default=4)
    parser.add_argument("--quick-episodes", type=positive_int, default=QUICK["n_episodes"],
                        help="episodes of each drawn schedule's quick score (default: the study presets' quick protocol)")
    parser.add_argument("--seed", type=count, default=0)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--workers", type=count, default=0, help="env worker processes of the quick evaluations (robosuite: 2)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="envs played at once (default: the task's)")
    parser.add_argument("--from-study", action="append", default=[], metavar="RUN_DIR",
                        help="take the schedules and quick scores a search of this checkpoint evaluated instead of drawing "
                             "and rolling out new ones (--m, --schedules and --seed are then unused); repeatable")
    parser.add_argument("--json", type=output_file, required=True)
    parser.add_argument("--figure-only", action="store_true",
                        help="draw the figure of the probe in --json again and exit (no checkpoint, no rollouts)")
    args = parser.parse_args(argv)
    if args.figure_only:
        return _figure_only(args.json)
    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint)
        task = checkpoint_task(args.checkpoint) or "pusht"
        if not 1 <= args.m <= policy.config.num_inference_steps:
            raise ValueError(f"--m {args.m} is outside [1, {policy.config.num_inference_steps}]")
        searched = searched_rows(args.from_study, args.checkpoint) if args.from_study else None
        protocol = QUICK | {"n_episodes": args.quick_episodes, "workers": args.workers,
                            "batch_size": args.batch_size or default_batch_size(get_task(task), args.quick_episodes)}
        kept = [] if args.from_study else _kept_rows(args, task, protocol)
    except (CheckpointError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    if kept:
        print(f"going on from {args.json}: {len(kept)} of {args.schedules} schedules kept")
    bank = ObservationBank.record(policy, task, args.bank_episodes, BANK_SEED_START)
    if searched is not None:
        from evo_opt.policy.schedule import Schedule

        pc = policy.config
        for row in tqdm(searched, desc="open-loop errors", disable=None):
            row["openloop_error"] = bank.error(policy, Schedule.from_items(row["items"], pc.n_layer, row["n_steps"]))
        result = _result(args, task, len(bank.obs), searched)
        write_json(args.json, result)
        _report(result, "searched schedules", args.json)
        return 0
    prior = redundancy_prior(policy, task, metrics=("cosine",), n_episodes=2, max_queries=16)["cosine"]
    rng = np.random.default_rng(args.seed)
    evaluator = LockstepEvaluator(task, protocol["batch_size"], protocol["workers"])
    rows = []
    try:
        for i in tqdm(range(args.schedules), desc="schedules", disable=None):
            kind = KINDS[i % len(KINDS)]
            schedule = draw(kind, policy, args.m, prior, rng)  # drawn again for a kept row too: the same stream goes on
            if i < len(kept):
                if kept[i]["signature"] != schedule.signature():
                    print(f"error: --json {args.json} holds other schedules than this probe draws; give another file or remove it",
                          file=sys.stderr)
                    return 2
                rows.append(kept[i])
                continue
            quick = evaluate(policy, task, protocol["n_episodes"], 1, seed_start=protocol["seed_start"], schedule=schedule,
                             noise_seed=protocol["noise_seed"], progress=False, evaluator=evaluator)["mean_score"]
            rows.append({"kind": kind, "signature": schedule.signature(), "items": schedule.items(), "openloop_error": bank.error(policy, schedule), "quick": quick})
            write_json(args.json, _result(args, task, len(bank.obs), rows, protocol))  # kept as it goes: a rerun goes on
    finally:
        evaluator.close()
    _report(_result(args, task, len(bank.obs), rows, protocol), f"schedules (K = {3 * policy.config.n_layer * args.m})", args.json)
    return 0


def _figure_only(path) -> int:
    import json

    try:
        result = json.loads(path.read_text())
        if not isinstance(result, dict) or not result.get("rows") or not {"task", "n", "spearman"} <= result.keys():
            raise ValueError("it holds no probe's schedules")
    except (OSError, ValueError) as exc:  # missing, not JSON, or empty
        print(f"error: --json {path} is not an open-loop probe ({exc})", file=sys.stderr)
        return 2
    _report(result, "schedules", path)
    return 0


def _kept_rows(args, task: str, protocol: dict) -> list[dict]:
    """The rows of an earlier run of this probe in ``--json`` (same checkpoint path, budget, seed, bank and quick
    protocol), to go on from; none if the file is absent. A file of another probe is an error: it is not overwritten."""
    import json
    from pathlib import Path

    path = Path(args.json)
    if not path.is_file():
        return []
    earlier = json.loads(path.read_text())
    same = {"checkpoint": args.checkpoint, "task": task, "m": args.m, "seed": args.seed, "bank_episodes": args.bank_episodes, "quick": protocol}
    differ = [k for k, v in same.items() if earlier.get(k) != v]
    if differ:
        raise ValueError(f"--json {path} holds a probe with other {', '.join(differ)}; give another file or remove it")
    return earlier["rows"]


def searched_rows(run_dirs: list[str], checkpoint: str) -> list[dict]:
    """Every evaluated schedule of the searches in ``run_dirs`` (once per schedule: its first evaluation), with its
    quick score, its search and the search's sampler as its kind; the searches must be of ``checkpoint``'s weights
    (on any lattice: a schedule runs on its own, and its open-loop error is taken against full precision)."""
    from optuna.trial import TrialState

    from evo_opt.policy.checkpoint import weights_digest
    from evo_opt.search.run_folder import load_run_study, run_record
    from evo_opt.objectives.trial_schedule import schedule_of

    digest, rows, seen = weights_digest(checkpoint), [], set()
    for run_dir in run_dirs:
        record = run_record(run_dir)
        study = load_run_study(run_dir)
        settings = study.user_attrs.get("settings") or {}
        if record.get("weights_sha256") != digest:
            raise ValueError(f"{run_dir}: its search is of other weights than {checkpoint}")
        for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            schedule = schedule_of(trial)
            if schedule.signature() not in seen:
                seen.add(schedule.signature())
                rows.append({"kind": record["sampler"], "study": record["study"], "trial": trial.number, "k": schedule.k,
                             "signature": schedule.signature(), "items": schedule.items(), "n_steps": schedule.n_steps,
                             "quick": trial.value, "quick_protocol": settings["study"]["protocol"]})
    if not rows:
        raise ValueError(f"no evaluated schedule in {', '.join(run_dirs)}")
    return rows


def _report(result: dict, what: str, json_path) -> None:
    """The Spearman table on stdout and the figure beside the JSON."""
    from evo_opt.search.figures import openloop_figure, write_figure

    print(f"| {what} | n | Spearman (open-loop error, quick score) |\n|---|---|---|")
    for name, value in result["spearman"].items():
        print(f"| {name} | {result['n'][name]} | {value:.3f} |" if value is not None else f"| {name} | {result['n'][name]} | - |")
    print("figure:", ", ".join(write_figure(openloop_figure(result), json_path.with_suffix(""))))


def _result(args, task: str, bank_size: int, rows: list[dict], quick: dict | None = None) -> dict:
    kinds = KINDS if not args.from_study else dict.fromkeys(r["kind"] for r in rows)
    groups = {"all": rows} | {k: [r for r in rows if r["kind"] == k] for k in kinds}
    searched = ({"from_studies": args.from_study} if args.from_study else
                {"m": args.m, "seed": args.seed, "quick": quick})
    return {"checkpoint": args.checkpoint, "task": task, **searched, "bank_queries": bank_size,
            "bank_episodes": args.bank_episodes, "bank_seed_start": BANK_SEED_START,
            "n": {g: len(r) for g, r in groups.items()},
            "spearman": {g: spearman([x["openloop_error"] for x in r], [x["quick"] for x in r]) if len(r) > 2 else None
                         for g, r in groups.items()},
            "rows": rows}
