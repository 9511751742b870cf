"""``python -m evo_opt.frontier study=<preset>``: how fast the policy runs while keeping its score.

The speed–quality frontier of one policy: for every method, the formal score (50 episodes on the
formal seeds) against GFLOP per query over a ladder of budgets, the target ``q_base - delta_acc``,
and each method's cheapest accepted point with its final 3 × 50.

* ``evo`` — one EVO search per rung M (K = B·M), from the most expensive down, each its own Optuna
  study ``<study>-M<m>`` in one storage (resumable like every study here). A rung is seeded with
  the schedule accepted on the rung above, cut down to the new K (``Schedule.cut_to``; the top rung
  cuts down the full schedule), the preset's seed schedules, and random cuts of the accepted one,
  plus the sampler's usual initial population. The cut and the preset's seeds get a formal evaluation
  at once, so a rung where one of them still holds costs a quick and a formal evaluation each. The ladder stops at the first rung that reaches its cap
  without an accepted schedule; that rung's best schedule still gets a formal evaluation. An accepted rung's
  final 3 × 50 runs after its point is stored, so a ladder cut off during a final keeps the rung and, resumed
  (also from a ``frontier.json``), goes on with the final.
* ``efficientvla``, ``bac`` — the baselines at every rung; ``ddim`` — the same weights sampled
  with DDIM at N steps, uncached.
* ``evo_ddim`` — EVO on a DDIM lattice: the policy sampled with DDIM at ``lattice_steps`` and
  searched as above on the B × N lattice at M in ``lattice_rungs`` (studies ``<study>-ddim<N>-M<m>``);
  with ``lattice_solver`` another solver's lattice (studies ``<study>-<solver><N>-M<m>``).

q_base, the redundancy prior and the uncached final evaluation are computed once and shared by
every study of the storage. Every point is kept in the storage (the ``<study>-frontier`` study),
so a rerun evaluates nothing twice. Outputs in ``runs/<study>-frontier/``: ``frontier.json``,
``frontier.md`` (its table), ``frontier.html`` (and ``.png``), also an artifact of the frontier study and of each rung's study.

    python -m evo_opt.frontier study=pusht_v_m8
    python -m evo_opt.frontier study=pusht_v_m8 frontier.methods=[evo] frontier.cap=60 threads=1
"""

from __future__ import annotations

import datetime
from pathlib import Path

import optuna
from omegaconf import DictConfig, OmegaConf, open_dict

from evo_opt.analysis.baselines import bac, efficientvla
from evo_opt.analysis.frontier_auto import auto_ladder
from evo_opt.analysis.frontier_config import Frontier
from evo_opt.analysis.frontier_outputs import FORMAT, LABELS, UNCACHED_METHODS, write_frontier
from evo_opt.analysis.frontier_points import Points, SEARCHES_FILE, adopt_frontier, adopt_searches, earlier_frontier, export_searches
from evo_opt.analysis.frontier_records import accepted_and_prior, descended_seeds, full_point, protocol_of, raised_cap, rung_formal, rung_study, schedule_record, search_record, step_similarity_file, uncached_record, with_final
from evo_opt.common.typed import validated
from evo_opt.common.workers import threads_setting, use_threads
from evo_opt.objectives.early_stopping import TargetEarlyStopping, stop_record
from evo_opt.policy.schedule import Schedule
from evo_opt.search.results import brief
from evo_opt.search.run_folder import default_storage
from evo_opt.search.runner import search
from evo_opt.search.settings import check_runs_dir, check_study_settings
from evo_opt.search.storage import UNCACHED_SETTINGS, adopt_shared_evaluations, open_storage, settings_as_now, settings_key
from evo_opt.sim.tasks import check_policy_fits, get_task

# what a stored point depends on: a frontier resumed with other values would mix incomparable points
_SAME = (*UNCACHED_SETTINGS, ("study", "delta_acc"))


def frontier(cfg: DictConfig, command: str, log=print) -> dict:
    f = cfg.frontier
    validated(Frontier, f, "frontier.")  # its options first, before the imports: bad input is told in seconds
    check_study_settings(cfg.study)
    check_runs_dir(cfg.runs_dir)
    # imported here: frontier loads without torch, so the commands importing it start fast
    from evo_opt.policy.checkpoint import load_any_policy
    from evo_opt.objectives.rollout import RolloutObjective

    policy = load_any_policy(cfg.study.checkpoint, trust_pickle=cfg.trust_pickle)
    task = get_task(cfg.study.task)  # resolved once, passed as the Task from here on
    check_policy_fits(task, policy.config)
    n = policy.config.num_inference_steps
    for used, name, values, high, of in (
            (set(UNCACHED_METHODS) & set(f.methods), "ddim_steps", list(f.ddim_steps), n, "the policy's"),
            ("evo" in f.methods, "rungs", list(f.rungs), n, "the policy's"),
            ("evo_ddim" in f.methods, "lattice_steps", [f.lattice_steps], n, "the policy's"),
            ("evo_ddim" in f.methods, "lattice_rungs", list(f.lattice_rungs), f.lattice_steps, "lattice_steps'"),
            ("evo_auto" in f.methods, "auto.steps", list(f.auto.steps), n, "the policy's")):
        if used and max(values) > high:
            raise ValueError(f"frontier.{name}={values if len(values) > 1 else values[0]}: above {of} {high} steps")
    earlier = earlier_frontier(f.resume_from, cfg, policy.source.weights_sha256) if f.resume_from else None
    use_threads(threads_setting(cfg.threads))
    folder = Path(cfg.runs_dir) / f"{cfg.study_name}-frontier"
    folder.mkdir(parents=True, exist_ok=True)
    storage_url = cfg.storage or default_storage(folder)
    storage = open_storage(storage_url)
    pc, protocol = policy.config, protocol_of(cfg)
    points_study = optuna.create_study(study_name=f"{cfg.study_name}-frontier", storage=storage,
                                       direction="maximize", load_if_exists=True)
    settings = {"study": OmegaConf.to_container(cfg.study) | {"ddim_steps": None}, "sampler": None, "seed": cfg.seed,
                "k": None, "weights_sha256": policy.source.weights_sha256,
                "acceptance": OmegaConf.to_container(cfg.acceptance)}
    stored = points_study.user_attrs.get("settings")
    if stored is None:
        points_study.set_user_attr("settings", settings)
    elif settings_key(settings_as_now(stored), _SAME) != settings_key(settings, _SAME):
        raise ValueError(f"the frontier {points_study.study_name!r} in {storage_url} was made with other weights, task, "
                         "protocol or delta_acc; use another study_name or the original options")
    if earlier:
        adopt_frontier(points_study, earlier, f.resume_from, log)
        adopt_searches(storage, f.resume_from, log)
    adopt_shared_evaluations(points_study, storage, settings, log)
    objective = RolloutObjective(policy, task, 3 * pc.n_layer * pc.num_inference_steps, protocol)
    if f.report_only and "q_base" not in points_study.user_attrs:
        raise ValueError(f"frontier.report_only: {storage_url} holds no frontier of {cfg.study_name} yet")
    q_base = TargetEarlyStopping(objective, log=log).q_base(points_study)
    target = q_base - cfg.study.delta_acc
    log(f"frontier of {cfg.study.checkpoint} on {task.name}: q_base {q_base:.3f}, target {target:.3f}, storage {storage_url}")

    point = Points(points_study, target, command, log, report_only=f.report_only)
    points = []
    if {"efficientvla", "bac"} & set(f.methods):
        points += baseline_points(cfg, policy, objective, point, folder, log)
    for solver in (m for m in UNCACHED_METHODS if m in f.methods):
        for n in sorted(set(f.ddim_steps), reverse=True):
            points.append(point(f"{solver}:N{n}", lambda s=solver, n=n: uncached_record(policy, task, protocol, s, n)))
    points = [p for p in points if p is not None]  # report_only: the points not evaluated yet
    if "evo" in f.methods:
        points += ladder(cfg, policy, "evo", None, f.rungs, storage_url, folder, point, log)
    if "evo_ddim" in f.methods:
        points += ladder(cfg, policy, "evo_ddim", f.lattice_steps, f.lattice_rungs, storage_url, folder, point, log)
    if "evo_auto" in f.methods:
        points += auto_ladder(cfg, policy, storage_url, folder, point, log)
    points = list({p["key"]: p for p in points}.values())  # (evo_auto's peer solvers may be the methods' own points)

    cheapest = {}
    for method in f.methods:
        accepted = [p for p in points if p["method"] == method and p["accepted"]]
        if accepted:
            best = min(accepted, key=lambda p: p["gflops"])
            if best.get("final") is None and not f.report_only:  # the baselines' final 3 x 50, once (searches made their own)
                best = with_final(best, policy, task, protocol, point, log)
                points = [best if p["key"] == best["key"] else p for p in points]
            cheapest[method] = best["key"]
    adopt_shared_evaluations(points_study, storage, settings, log=lambda *_: None)  # e.g. from a run's search
    if "final_uncached" not in points_study.user_attrs and not f.report_only:
        log("final evaluation of the uncached policy ...")
        points_study.set_user_attr("final_uncached", brief(objective.final(None, points_study)))
    full = full_point(policy, points_study)
    result = {
        "format": FORMAT, "task": task.name, "checkpoint": cfg.study.checkpoint, "weights_sha256": settings["weights_sha256"],
        "study": cfg.study_name, "storage": storage_url, "protocol": OmegaConf.to_container(cfg.study.protocol),
        "q_base": q_base, "q_base_eval": points_study.user_attrs.get("q_base_eval"), "delta_acc": cfg.study.delta_acc, "target": target, "full": full,
        "points": points, "cheapest_accepted": cheapest, "command": command,
        "date": datetime.date.today().isoformat(),
    }
    here = set(optuna.get_all_study_names(storage))  # a point adopted from another machine has no study here
    # the searches another machine can go on with: unfinished rungs, and rungs stopped at their cap (a raised cap reopens them)
    going_on = [name for method, lattice_steps, rungs in (("evo", None, f.rungs), ("evo_ddim", f.lattice_steps, f.lattice_rungs))
                for m in rungs if (name := rung_study(cfg, lattice_steps, m)) in here
                and ((key := f"{method}:M{m}") not in point or point(key, None)["stop"]["reason"] == "cap")]

    going_on += [name for name in sorted(here) if name.startswith(f"{cfg.study_name}-auto-")  # evo_auto's, screened or searched
                 and (stop_record(optuna.load_study(study_name=name, storage=storage)) or {}).get("reason") != "accepted"]
    export_searches(storage, going_on, folder / SEARCHES_FILE)  # every ladder's, whichever methods this process runs
    write_frontier(result, folder, [points_study] + [optuna.load_study(study_name=p["study"], storage=storage)
                                                     for p in points if p.get("study") in here])
    log(f"frontier: {folder / 'frontier.json'}")
    for method, key in cheapest.items():
        p = next(p for p in points if p["key"] == key)
        log(f"  {LABELS[method]}: cheapest accepted {key}, {p['gflops']:.4f} GFLOP/query "
            f"({full['gflops'] / p['gflops']:.2f}x), formal {p['formal']:.3f}")
    for method in set(f.methods) - set(cheapest):
        log(f"  {LABELS[method]}: no accepted point")
    return result


def baseline_points(cfg, policy, objective, point: Points, folder: Path, log) -> list[dict]:
    """EfficientVLA and BAC at every rung, formal protocol."""
    pc, f, points = policy.config, cfg.frontier, []
    similarity_file = folder / f"similarity-{policy.source.weights_sha256[:12]}.npy"
    for m in sorted(set(f.rungs), reverse=True):
        if "efficientvla" in f.methods:
            schedule = efficientvla(pc.n_layer, pc.num_inference_steps, m)
            points.append(point(f"efficientvla:M{m}", lambda s=schedule, m=m: schedule_record(objective, s, "efficientvla", m)))
        if "bac" in f.methods:
            points.append(point(f"bac:M{m}", lambda m=m: schedule_record(
                objective, bac(step_similarity_file(policy, cfg.study.task, similarity_file, log), m, f.bubble_units), "bac", m)))
    return points


def ladder(cfg, policy, method: str, lattice_steps: int | None, rungs, storage_url: str, folder: Path, point: Points,
           log) -> list[dict]:
    """One EVO search per rung, most expensive first, each seeded from the rung above; stops at the first
    rung whose search reaches the cap without an accepted schedule."""
    # imported here: frontier loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import RolloutObjective

    solver = cfg.frontier.lattice_solver
    peer = policy if lattice_steps is None else policy.with_solver(solver, lattice_steps)
    pc, storage, protocol = policy.config, open_storage(storage_url), protocol_of(cfg)
    points = []
    # the ladder starts at full precision (on a solver's lattice: the uncached solver)
    above = (Schedule.full(pc.n_layer, peer.config.num_inference_steps, peer.schedule_solver), None)
    for m in sorted(set(rungs), reverse=True):
        name = rung_study(cfg, lattice_steps, m)
        if f"{method}:M{m}" in point or point.report_only:  # a finished rung: nothing to run (unless its cap is raised)
            done = point(f"{method}:M{m}", None)
            if done is None:
                break
            if not point.report_only and raised_cap(done, cfg.frontier.cap, storage, log):
                point.reopen(done["key"])  # its search goes on below, to the new cap
            elif done["stop"]["reason"] != "accepted":
                points.append(done)
                break
            else:
                above = accepted_and_prior(done, storage)
                if "schedule" not in done:  # stored before points held their schedule: add it, for a later resume_from
                    done = point.amend(done | {"schedule": above[0].to_dict()})
                if done.get("final") is None and not point.report_only:  # accepted, its final cut off: go on with it
                    done = with_final(done, policy, cfg.study.task, protocol, point, log)
                points.append(done)
                continue
        rung = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        with open_dict(rung):
            rung.study.refreshes_per_unit, rung.study.max_evaluations = m, cfg.frontier.cap
            rung.study.ddim_steps = lattice_steps
            if lattice_steps is not None and solver != "ddim":  # (DDIM rungs keep the settings they were made with)
                rung.study.lattice_solver = solver
            # the final 3 x 50 comes after the point is stored, so a ladder cut off during it keeps the formal result
            rung.study_name, rung.storage, rung.runs_dir, rung.final_eval = name, storage_url, str(folder), False
            # seeds: the cut of the schedule accepted above and the preset's own (each verified at once), random cuts
            thin, *cuts = descended_seeds(*above, cfg.frontier, m, folder / name)
            preset = list(cfg.study.seed_schedules or [])
            rung.study.seed_schedules = [thin, *preset, *cuts]
            rung.full_result, rung.study.verify_seeds = None, 1 + len(preset)
        log(f"--- {LABELS[method]}: rung M={m} (study {name}) ---")
        summary = search(rung, log=log)
        study = optuna.load_study(study_name=name, storage=storage)
        accepted = summary["stop"]["reason"] == "accepted"
        best = Schedule.load(folder / name / "best_schedule.json")
        points.append(point(f"{method}:M{m}", lambda: search_record(
            summary, study, method, m, lattice_steps, best, rung_formal(summary, best, lambda: RolloutObjective(
                peer, cfg.study.task, best.k, protocol).formal(best)["mean_score"]))))
        if not accepted:
            break
        points[-1] = with_final(points[-1], policy, cfg.study.task, protocol, point, log)
        above = accepted_and_prior(points[-1], storage)
    # rungs below the stop that were searched before (a rung added above them since): measured, so in the report
    reported = {p["key"] for p in points}
    return points + [point(key, None) for m in sorted(set(rungs), reverse=True)
                     if (key := f"{method}:M{m}") not in reported and key in point]


