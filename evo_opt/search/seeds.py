"""A search's seed schedules: the preset's (``uniform``, ``uniform:M``, ``random:K[:seed]``, files), enqueued once
whatever the sampler, and the open-loop screen's multi-fidelity seeds (``openloop.screen``: schedules drawn from the
step spaces, ranked by their open-loop error, the best evaluated first)."""

from __future__ import annotations

import time

import numpy as np
import optuna

from evo_opt.objectives.trial_schedule import VERIFY_KEY, schedule_of, seed_attrs
from evo_opt.policy.schedule import Schedule, lattice_name
from evo_opt.policy.schedule_formats import GENERATED
from evo_opt.samplers.encodings import StepSetEncoding, StepWarpEncoding


def seed_schedules(specs, policy, m: int, k: int) -> list[tuple]:
    """The preset's seed schedules, as (spec, Schedule): ``uniform`` is the EfficientVLA schedule at the study's M;
    ``uniform:M``, ``random:K[:seed]`` and schedule files are read as by ``evaluate --schedule``, a generated one on
    the search's lattice. Each must have the study's K and lattice."""
    pc, solver = policy.config, policy.schedule_solver
    n_steps = pc.num_inference_steps
    schedules = []
    for spec in map(str, specs):
        text = f"uniform:{m}" if spec == "uniform" else spec
        if solver and text.partition(":")[0] in GENERATED and "@" not in text:
            text += f"@{solver}:{n_steps}"
        schedule = Schedule.from_spec(text, pc.n_layer, n_steps)
        if schedule.k != k:
            raise ValueError(f"seed schedule {spec!r} has K={schedule.k}, the study has K={k}")
        if (schedule.n_layers, schedule.n_steps, schedule.solver) != (pc.n_layer, n_steps, solver):
            raise ValueError(f"seed schedule {spec!r} is on the lattice {schedule.n_layers} layers x "
                             f"{schedule.lattice_name()}, the search on {pc.n_layer} layers x {lattice_name(n_steps, solver)}")
        schedules.append((spec, schedule))
    return schedules


def enqueue_seeds(study: optuna.Study, seeds: list, verify: int = 0, log=print) -> None:
    """Enqueue each seed schedule that no trial of the study holds yet, whatever the sampler: all of them as a new
    study's first trials; in a resumed one only those that changed (a frontier rung whose rung above was accepted
    anew). The first ``verify`` seeds get a formal evaluation whatever their quick score."""
    held = {s.signature() for t in study.get_trials(deepcopy=False) if (s := schedule_of(t)) is not None}
    new = []
    for i, (spec, schedule) in enumerate(seeds):
        if schedule.signature() not in held:
            held.add(schedule.signature())
            new.append(spec)
            study.enqueue_trial({}, user_attrs=seed_attrs(schedule, f"seed {spec}", **({VERIFY_KEY: True} if i < verify else {})))
    if new:
        if "seed_schedules" in study.user_attrs:
            log(f"study {study.study_name}: {len(new)} seed schedule(s) new to it enqueued ({', '.join(new)})")
        study.set_user_attr("seed_schedules", [*study.user_attrs.get("seed_schedules", []), *new])


SCREEN_KEY = "openloop_screen"


def screened_seeds(study: optuna.Study, policy, bank, m: int, n: int, keep: int, seed: int, log=print) -> list[tuple]:
    """Multi-fidelity seeds (``openloop.screen``): ``n`` schedules drawn from the step spaces (half shared warps, half
    shared step sets, ``samplers/encodings.py``), ranked by their open-loop error on ``bank``, the ``keep`` best as
    (spec, Schedule). The ranking is kept in the study, so a resumed search draws and scores nothing again."""
    from tqdm import tqdm


    pc, solver = policy.config, policy.schedule_solver  # the search's lattice
    n_layers, n_steps = pc.n_layer, pc.num_inference_steps
    stored = study.user_attrs.get(SCREEN_KEY)
    if stored is None:
        lattice = (3 * n_layers * n_steps, 3 * n_layers * m, Schedule.required_items(n_layers, n_steps))
        warp, steps = StepWarpEncoding(*lattice), StepSetEncoding(*lattice)
        rng = np.random.default_rng([seed, 43])
        low, high = np.log(warp.WARP_RANGE)
        drawn = list(dict.fromkeys(  # the distinct ones, in the order drawn
            tuple(warp.decode(*np.exp(rng.uniform(low, high, 2))) if i % 2 == 0
                  else steps.decode(rng.integers(1, n_steps, m - 1))) for i in range(n)))
        log(f"open-loop screen: {len(drawn)} distinct schedules of {n} drawn, ranked by their open-loop error ...")
        start = time.perf_counter()
        errors = [bank.error(policy, Schedule.from_items(items, n_layers, n_steps, solver=solver))
                  for items in tqdm(drawn, desc="open-loop screen", disable=None)]
        order = np.argsort(errors, kind="stable")[:keep]
        stored = {"drawn": n, "distinct": len(drawn), "seconds": time.perf_counter() - start,
                  "errors": sorted(map(float, errors)), "best": [[float(errors[i]), list(drawn[i])] for i in order]}
        study.set_user_attr(SCREEN_KEY, stored)
        log(f"open-loop screen: {stored['seconds']:.0f} s; the {len(order)} best errors "
            f"{errors[order[0]]:.3g} .. {errors[order[-1]]:.3g} are enqueued")
    return [(f"openloop screen #{i} (error {e:.3g})", Schedule.from_items(items, n_layers, n_steps, solver=solver))
            for i, (e, items) in enumerate(stored["best"])]
