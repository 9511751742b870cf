"""The records of a frontier's points: a rung's search or a schedule or an uncached solver evaluated once, its final
3 × 50, the full-precision point, and how a rung's accepted schedule seeds the rung below (its thin cut and random cuts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import optuna

from evo_opt.analysis.frontier_points import Points
from evo_opt.analysis.methods import step_similarity
from evo_opt.common.files import write_atomically
from evo_opt.common.typed import validated
from evo_opt.objectives.early_stopping import stop_record
from evo_opt.objectives.protocol import Protocol
from evo_opt.objectives.trial_schedule import schedule_of
from evo_opt.policy.flops import flops_report, reference_flops
from evo_opt.policy.schedule import Schedule
from evo_opt.search.results import brief


def protocol_of(cfg) -> Protocol:
    return validated(Protocol, cfg.study.protocol, "study.protocol.")


def raised_cap(done: dict, cap: int, storage, log) -> bool:
    """Whether a rung that stopped at its cap goes on: ``cap`` is higher now and its search is in this storage (a
    point adopted without its search is kept as it is, said in one line)."""
    if done["stop"]["reason"] != "cap" or done["stop"]["evaluations"] >= cap:
        return False
    if done["study"] not in optuna.get_all_study_names(storage):
        log(f"{done['key']}: stopped at its cap of {done['stop']['evaluations']} and its search is not in this storage, "
            f"so frontier.cap={cap} does not reopen it")
        return False
    log(f"{done['key']}: cap raised from {done['stop']['evaluations']} to {cap}, its search goes on")
    return True


def rung_formal(summary: dict, best, evaluate) -> float:
    """A rung's formal score: its accepted schedule's, else (cap reached) its best schedule's as its search's
    verification measured it, evaluated (``evaluate()``, for the figure) only if the search never verified it: a
    second draw of a rejected schedule's formal score could pass where the first did not."""
    verifications = summary["verifications"]
    measured = ([v["formal"] for v in verifications if v["accepted"]]
                or [v["formal"] for v in verifications if v["signature"] == best.signature()])
    return measured[0] if measured else evaluate()


def rung_study(cfg, lattice_steps: int | None, m: int) -> str:
    """The study name of a ladder's rung M (EVO on the lattice of ``lattice_steps`` of ``frontier.lattice_solver``,
    DDIM by default, else on the policy's own)."""
    if lattice_steps is None:
        return f"{cfg.study_name}-M{m}"
    return f"{cfg.study_name}-{cfg.frontier.lattice_solver}{lattice_steps}-M{m}"


def descended_seeds(schedule, prior, f, m: int, folder: Path) -> list[str]:
    """Seed files of a rung from the schedule accepted above: its cut by ``f.descent`` (verified at once),
    then ``f.descent_seeds - 1`` random cuts of it (seeded), so the GA's first generation starts near it."""
    folder.mkdir(parents=True, exist_ok=True)
    k = 3 * schedule.n_layers * m
    rng = np.random.default_rng(m)
    if f.descent == "prior" and prior is None:
        raise ValueError(f"frontier.descent=prior: the rung above M={m} was adopted without its study, so its "
                         "redundancy prior is not here; use frontier.descent=thin")
    cuts = [schedule.cut_to(k, prior if f.descent == "prior" else None),
            *(schedule.random_subset(k, rng) for _ in range(f.descent_seeds - 1))]
    paths = []
    for i, cut in enumerate(cuts):
        path = folder / (f"descended_{f.descent}.json" if i == 0 else f"descended_random{i}.json")
        cut.save(path)
        paths.append(str(path))
    return paths


def accepted_and_prior(point: dict, storage) -> tuple:
    """A finished rung's accepted schedule and, where its study is in this storage, the study's redundancy
    prior (the next rung's descent by ``prior``)."""
    here = point["study"] in optuna.get_all_study_names(storage)
    # imported here: frontier_records loads without torch, so the commands importing it start fast
    from evo_opt.search.redundancy import study_prior

    study = optuna.load_study(study_name=point["study"], storage=storage) if here else None
    prior = study_prior(study) if study else None
    return point_schedule(point, study), None if prior is None else prior[0]


def point_schedule(point: dict, study: optuna.Study | None):
    """A rung's accepted schedule: in its point, else (points stored before they held it) its study's accepted trial."""
    if "schedule" in point:
        return Schedule.from_dict(point["schedule"])
    if study is None:
        raise ValueError(f"the point {point['key']} holds no schedule and its study is not here; "
                         "rerun that rung here instead of adopting it")
    return schedule_of(study.trials[stop_record(study)["trial"]])


def search_record(summary: dict, study: optuna.Study, method: str, m: int, lattice_steps, best, formal: float) -> dict:
    """A rung of a ladder: accepted when its search accepted, with :func:`rung_formal`'s score."""
    return {"key": f"{method}:M{m}", "method": method, "m": m, "n": lattice_steps, "k": summary["k"],
            "lattice": f"{3 * best.n_layers} x {best.n_steps}" + (f" ({best.solver})" if best.solver else ""), "gflops": summary["gflops_cached"], "formal": formal,
            "evaluations": summary["evaluated_schedules"], "stop": summary["stop"], "study": study.study_name,
            "schedule_signature": best.signature(), "schedule": best.to_dict(), "final": summary.get("final"),
            "search_wall_time_s": summary["search_wall_time_s"],
            "accepted": summary["stop"]["reason"] == "accepted"}  # the search's decision, also for an unverified best


def schedule_record(objective, schedule, method: str, m: int) -> dict:
    result = objective.formal(schedule)
    return {"key": f"{method}:M{m}", "method": method, "m": m, "n": None, "k": schedule.k,
            "lattice": f"{schedule.n_units} x {schedule.n_steps}", "gflops": flops_report(objective.policy.config, schedule)["gflops_cached"],
            "formal": result["mean_score"], "formal_ci95": result["ci95"], "schedule": schedule.to_dict(), "final": None}


def uncached_record(policy, task, protocol, solver: str, n: int) -> dict:
    # imported here: frontier_records loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import RolloutObjective

    peer = policy.with_solver(solver, n)
    result = RolloutObjective(peer, task, 0, protocol).formal(None)
    return {"key": f"{solver}:N{n}", "method": solver, "m": None, "n": n, "k": None, "lattice": None,
            "gflops": reference_flops(peer.config) / 1e9, "formal": result["mean_score"], "formal_ci95": result["ci95"],
            "final": None}


def with_final(p: dict, policy, task, protocol, point: Points, log) -> dict:
    """``p`` with its final 3 x 50 (finished seed groups are kept in the frontier study: a cut-off one goes on)."""
    # imported here: frontier_records loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import RolloutObjective

    log(f"final evaluation of {p['key']} ({protocol.final_groups} x {protocol.final_episodes}) ...")
    schedule = Schedule.from_dict(p["schedule"]) if p.get("schedule") else None  # on its own lattice
    peer = policy.with_solver(p["method"], p["n"]) if schedule is None else policy  # a solver in N steps, uncached
    return point.amend(p | {"final": brief(RolloutObjective(peer, task, 0, protocol).final(schedule, point.study))})


def full_point(policy, points_study) -> dict:
    return {"method": "full", "gflops": reference_flops(policy.config) / 1e9, "formal": points_study.user_attrs["q_base"],
            "final": points_study.user_attrs.get("final_uncached")}


def step_similarity_file(policy, task, path: Path, log) -> np.ndarray:
    """BAC's input, recorded once per weights (a file beside the storage)."""
    if not path.exists():
        log("recording each unit's step similarity for BAC (uncached rollouts) ...")
        similarity = step_similarity(policy, task)
        return np.load(write_atomically(path, lambda p: np.save(p, similarity)))
    return np.load(path)
