"""The sampler–objective contract of a schedule search, in one place, on Optuna's public APIs.

A trial's schedule is the user attribute ``evo_opt:items`` (its sorted lattice positions) with
``evo_opt:lattice`` (``[n_layers, n_steps]``, and its solver third where it names one), so :func:`schedule_of` reads it from the trial alone;
``evo_opt:origin`` says where it came from (a seed, the GA's operators, a retry). Keys are prefixed as
Optuna prefixes its own (``NSGAIISampler:generation``). Positions are one attribute, not Optuna params:
a schedule has hundreds of them and each param is a storage row.

Who writes it:

* a sampler that proposes whole schedules (the GA) records its candidate in ``before_trial``, in the storage on
  the trial, under the keys it was built with (:data:`SAMPLER_KEYS`), as Optuna's GA samplers record a generation;
* with any other sampler (Random, TPE, NSGA-II) the objective draws the positions from an encoding's
  params and records them;
* seeds and retries are enqueued with :func:`seed_attrs`, which the GA takes (repaired) as its proposal.

Example:
    >>> import optuna
    >>> study = optuna.create_study()
    >>> study.enqueue_trial({}, user_attrs=seed_attrs(Schedule.uniform(2, 10, 2), "seed uniform"))
    >>> trial = study.ask()  # TPE proposes no schedule: the enqueued one is the trial's
    >>> proposed_items(trial) == Schedule.uniform(2, 10, 2).items(), trial.user_attrs[ORIGIN_KEY]
    (True, 'seed uniform')
    >>> schedule_of(trial) == Schedule.uniform(2, 10, 2)
    True
"""

from __future__ import annotations

import optuna
from optuna.trial import FrozenTrial

from evo_opt.policy.schedule import Schedule

ITEMS_KEY = "evo_opt:items"
LATTICE_KEY = "evo_opt:lattice"
ORIGIN_KEY = "evo_opt:origin"
VERIFY_KEY = "evo_opt:verify_at_once"  # a seed formally evaluated whatever its quick score (study.verify_seeds)
SAMPLER_KEYS = {"items_attr": ITEMS_KEY, "origin_attr": ORIGIN_KEY}  # how a proposing sampler is built here


def proposed_items(trial: optuna.Trial) -> list[int] | None:
    """The schedule positions the study's sampler proposed for ``trial``, else those it was enqueued with (both
    recorded on it); ``None`` when neither (then the objective draws them from an encoding)."""
    return trial.user_attrs.get(ITEMS_KEY)


def lattice_attr(n_layers: int, n_steps: int, solver: str | None) -> list:
    """``evo_opt:lattice``: ``[n_layers, n_steps]``, the solver third where the lattice names one."""
    return [n_layers, n_steps, *([solver] if solver else [])]


def record_schedule(trial: optuna.Trial, schedule: Schedule) -> None:
    """Record the schedule ``trial`` evaluates, whoever proposed it."""
    trial.set_user_attr(ITEMS_KEY, schedule.items())
    trial.set_user_attr(LATTICE_KEY, lattice_attr(schedule.n_layers, schedule.n_steps, schedule.solver))


def seed_attrs(schedule: Schedule, origin: str, **extra) -> dict:
    """User attributes of an enqueued trial that evaluates ``schedule`` (``study.enqueue_trial({}, user_attrs=...)``)."""
    return {ITEMS_KEY: schedule.items(), LATTICE_KEY: lattice_attr(schedule.n_layers, schedule.n_steps, schedule.solver), ORIGIN_KEY: origin, **extra}


def schedule_of(trial: FrozenTrial | optuna.Trial) -> Schedule | None:
    """The schedule ``trial`` evaluated (or will), ``None`` if none is recorded yet."""
    attrs = trial.user_attrs
    if ITEMS_KEY not in attrs or LATTICE_KEY not in attrs:
        return None
    n_layers, n_steps, *solver = attrs[LATTICE_KEY]
    return Schedule.from_items(attrs[ITEMS_KEY], n_layers, n_steps, solver=solver[0] if solver else None)
