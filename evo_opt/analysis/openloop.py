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

import numpy as np

from evo_opt.analysis.methods import pearson, ranks
from evo_opt.objectives.trial_schedule import schedule_of
from evo_opt.policy.schedule import Schedule
from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
from evo_opt.search.run_folder import load_run_study, run_record

KINDS = ("random", "guided", "aligned")
QUICK = {"n_episodes": 20, "seed_start": 300000, "noise_seed": 0}  # the study presets' quick protocol


def draw(kind: str, policy, m: int, prior, rng: np.random.Generator):
    """A schedule with K = 3 x n_layer x m, as a search draws it (``kind`` of :data:`KINDS`)."""
    n_layers, n_steps = policy.config.n_layer, policy.config.num_inference_steps
    if kind == "aligned":
        steps = [0, *sorted(rng.choice(np.arange(1, n_steps), size=m - 1, replace=False).tolist())]
        return Schedule.together(steps, n_layers, n_steps)
    k = 3 * n_layers * m
    sampler = FixedCardinalityGASampler(n_items=3 * n_layers * n_steps, k=k, required=Schedule.required_items(n_layers, n_steps),
                                        prior=None if kind == "random" else prior.ravel())
    return Schedule.from_items(sampler.random_individual(rng, guided=kind == "guided").tolist(), n_layers, n_steps, k=k)


def spearman(x, y) -> float | None:
    return pearson(ranks(x), ranks(y))


def drawn_rows(policy, task: str, bank, prior, protocol: dict, m: int, n: int, seed: int, kept: list[dict], save) -> list[dict]:
    """``n`` schedules drawn at ``m`` (the kinds in turn, from one stream seeded by ``seed``), each with its open-loop
    error on ``bank`` and its quick score under ``protocol``; ``kept``, an earlier run's rows, are taken over (drawn
    again, so the stream goes on; another probe's rows are a ValueError) and ``save`` gets the rows after each one."""
    from tqdm import tqdm

    # imported here: openloop loads without torch, so the commands importing it start fast
    from evo_opt.sim.evaluate import LockstepEvaluator, evaluate

    rng = np.random.default_rng(seed)
    evaluator = LockstepEvaluator(task, protocol["batch_size"], protocol["workers"])
    rows = []
    try:
        for i in tqdm(range(n), desc="schedules", disable=None):
            kind = KINDS[i % len(KINDS)]
            schedule = draw(kind, policy, m, prior, rng)
            if i < len(kept):
                if kept[i]["signature"] != schedule.signature():
                    raise ValueError("holds other schedules than this probe draws; give another file or remove it")
                rows.append(kept[i])
                continue
            quick = evaluate(policy, task, protocol["n_episodes"], 1, seed_start=protocol["seed_start"], schedule=schedule,
                             noise_seed=protocol["noise_seed"], progress=False, evaluator=evaluator)["mean_score"]
            rows.append({"kind": kind, "signature": schedule.signature(), "items": schedule.items(),
                         "openloop_error": bank.error(policy, schedule), "quick": quick})
            save(rows)
    finally:
        evaluator.close()
    return rows


def searched_rows(run_dirs: list[str], source) -> list[dict]:
    """Every evaluated schedule of the searches in ``run_dirs`` (once per schedule: its first evaluation), with its
    quick score, its search and the search's sampler as its kind; the searches must be of ``source``'s weights (a loaded
    policy's PolicySource), on any lattice ( a schedule runs on its own, and its open-loop error is taken against full precision)."""
    from optuna.trial import TrialState

    digest, rows, seen = source.weights_sha256, [], set()
    for run_dir in run_dirs:
        record = run_record(run_dir)
        study = load_run_study(run_dir)
        settings = study.user_attrs.get("settings") or {}
        if record.get("weights_sha256") != digest:
            raise ValueError(f"{run_dir}: its search is of other weights than {source.path}")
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
