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

import numpy as np
import optuna
from omegaconf import DictConfig, OmegaConf, open_dict

from evo_opt.common.files import write_atomically
from evo_opt.analysis.frontier_outputs import FORMAT, LABELS, METHODS, UNCACHED_METHODS, write_frontier
from evo_opt.analysis.frontier_points import SEARCHES_FILE, Points, adopt_frontier, adopt_searches, earlier_frontier, export_searches
from evo_opt.search.results import brief
from evo_opt.search.runner import SCREEN_KEY, check_runs_dir, check_study_settings, search
from evo_opt.search.run_folder import default_storage
from evo_opt.search.storage import UNCACHED_SETTINGS, adopt_shared_evaluations, open_storage, settings_as_now, settings_key
from evo_opt.common.workers import threads_setting, use_threads

# what a stored point depends on: a frontier resumed with other values would mix incomparable points
_SAME = (*UNCACHED_SETTINGS, ("study", "delta_acc"))


def frontier(cfg: DictConfig, command: str, log=print) -> dict:
    f = cfg.frontier  # its options first, before the imports: bad input is told in seconds
    unknown = sorted(set(f.methods) - set(METHODS))
    if unknown:
        raise ValueError(f"frontier.methods: unknown {', '.join(unknown)}; choose from {', '.join(METHODS)}")
    for name in ("rungs", "ddim_steps", "lattice_rungs", "auto.steps"):
        if not OmegaConf.select(f, name) or any(not isinstance(m, int) or m < 1 for m in OmegaConf.select(f, name)):
            raise ValueError(f"frontier.{name}={list(OmegaConf.select(f, name))}: expected a list of positive integers")
    if not isinstance(f.cap, int) or f.cap < 1:
        raise ValueError(f"frontier.cap={f.cap}: expected a positive integer")
    if not isinstance(f.descent_seeds, int) or f.descent_seeds < 1:
        raise ValueError(f"frontier.descent_seeds={f.descent_seeds}: expected a positive integer")
    if f.descent not in ("thin", "prior"):
        raise ValueError(f"frontier.descent={f.descent!r}: choose thin or prior")
    a = f.auto
    if not a.speedups or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 1 for x in a.speedups):
        raise ValueError(f"frontier.auto.speedups={list(a.speedups)}: expected a list of numbers above 1")
    if not set(a.solvers) <= set(UNCACHED_METHODS):
        raise ValueError(f"frontier.auto.solvers={list(a.solvers)}: choose from {', '.join(UNCACHED_METHODS)}")
    for name in ("lattices", "screen"):
        if not isinstance(a[name], int) or a[name] < 1:
            raise ValueError(f"frontier.auto.{name}={a[name]}: expected a positive integer")
    from evo_opt.policy.schedule import SOLVERS

    if f.lattice_solver not in SOLVERS:
        raise ValueError(f"frontier.lattice_solver={f.lattice_solver!r}: choose one of {', '.join(SOLVERS)}")
    check_study_settings(cfg.study)
    check_runs_dir(cfg.runs_dir)
    from evo_opt.policy.checkpoint import load_any_policy, weights_digest
    from evo_opt.sim.tasks import check_policy_fits, get_task
    from evo_opt.objectives.early_stopping import TargetEarlyStopping
    from evo_opt.objectives.rollout import RolloutObjective

    policy = load_any_policy(cfg.study.checkpoint, trust_pickle=cfg.trust_pickle)
    check_policy_fits(get_task(cfg.study.task), policy.config)
    n = policy.config.num_inference_steps
    for used, name, values, high, of in (
            (set(UNCACHED_METHODS) & set(f.methods), "ddim_steps", list(f.ddim_steps), n, "the policy's"),
            ("evo" in f.methods, "rungs", list(f.rungs), n, "the policy's"),
            ("evo_ddim" in f.methods, "lattice_steps", [f.lattice_steps], n, "the policy's"),
            ("evo_ddim" in f.methods, "lattice_rungs", list(f.lattice_rungs), f.lattice_steps, "lattice_steps'"),
            ("evo_auto" in f.methods, "auto.steps", list(f.auto.steps), n, "the policy's")):
        if used and max(values) > high:
            raise ValueError(f"frontier.{name}={values if len(values) > 1 else values[0]}: above {of} {high} steps")
    earlier = earlier_frontier(f.resume_from, cfg, weights_digest(cfg.study.checkpoint)) if f.resume_from else None
    use_threads(threads_setting(cfg.threads))
    folder = Path(cfg.runs_dir) / f"{cfg.study_name}-frontier"
    folder.mkdir(parents=True, exist_ok=True)
    storage_url = cfg.storage or default_storage(folder)
    storage = open_storage(storage_url)
    pc, task, protocol = policy.config, cfg.study.task, _protocol(cfg)
    points_study = optuna.create_study(study_name=f"{cfg.study_name}-frontier", storage=storage,
                                       direction="maximize", load_if_exists=True)
    settings = {"study": OmegaConf.to_container(cfg.study) | {"ddim_steps": None}, "sampler": None, "seed": cfg.seed,
                "k": None, "weights_sha256": weights_digest(cfg.study.checkpoint),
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
    log(f"frontier of {cfg.study.checkpoint} on {task}: q_base {q_base:.3f}, target {target:.3f}, storage {storage_url}")

    point = Points(points_study, target, command, log, report_only=f.report_only)
    points = []
    if {"efficientvla", "bac"} & set(f.methods):
        points += baseline_points(cfg, policy, objective, point, folder, log)
    for solver in (m for m in UNCACHED_METHODS if m in f.methods):
        for n in sorted(set(f.ddim_steps), reverse=True):
            points.append(point(f"{solver}:N{n}", lambda s=solver, n=n: _uncached_record(policy, task, protocol, s, n)))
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
                best = _with_final(best, policy, task, protocol, point, log)
                points = [best if p["key"] == best["key"] else p for p in points]
            cheapest[method] = best["key"]
    adopt_shared_evaluations(points_study, storage, settings, log=lambda *_: None)  # e.g. from a run's search
    if "final_uncached" not in points_study.user_attrs and not f.report_only:
        log("final evaluation of the uncached policy ...")
        points_study.set_user_attr("final_uncached", brief(objective.final(None, points_study)))
    full = _full_point(policy, points_study)
    result = {
        "format": FORMAT, "task": task, "checkpoint": cfg.study.checkpoint, "weights_sha256": settings["weights_sha256"],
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
    from evo_opt.objectives.early_stopping import stop_record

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
    from evo_opt.analysis.baselines import bac, efficientvla
    from evo_opt.policy.checkpoint import weights_digest

    pc, f, points = policy.config, cfg.frontier, []
    similarity_file = folder / f"similarity-{weights_digest(cfg.study.checkpoint)[:12]}.npy"
    for m in sorted(set(f.rungs), reverse=True):
        if "efficientvla" in f.methods:
            schedule = efficientvla(pc.n_layer, pc.num_inference_steps, m)
            points.append(point(f"efficientvla:M{m}", lambda s=schedule, m=m: _schedule_record(objective, s, "efficientvla", m)))
        if "bac" in f.methods:
            points.append(point(f"bac:M{m}", lambda m=m: _schedule_record(
                objective, bac(_step_similarity(policy, cfg.study.task, similarity_file, log), m, f.bubble_units), "bac", m)))
    return points


def ladder(cfg, policy, method: str, lattice_steps: int | None, rungs, storage_url: str, folder: Path, point: Points,
           log) -> list[dict]:
    """One EVO search per rung, most expensive first, each seeded from the rung above; stops at the first
    rung whose search reaches the cap without an accepted schedule."""
    from evo_opt.policy.schedule import Schedule
    from evo_opt.objectives.rollout import RolloutObjective

    solver = cfg.frontier.lattice_solver
    peer = policy if lattice_steps is None else policy.with_solver(solver, lattice_steps)
    pc, storage, protocol = policy.config, open_storage(storage_url), _protocol(cfg)
    points = []
    # the ladder starts at full precision (on a solver's lattice: the uncached solver)
    above = (Schedule.full(pc.n_layer, peer.config.num_inference_steps, peer.schedule_solver), None)
    for m in sorted(set(rungs), reverse=True):
        name = rung_study(cfg, lattice_steps, m)
        if f"{method}:M{m}" in point or point.report_only:  # a finished rung: nothing to run (unless its cap is raised)
            done = point(f"{method}:M{m}", None)
            if done is None:
                break
            if not point.report_only and _raised_cap(done, cfg.frontier.cap, storage, log):
                point.reopen(done["key"])  # its search goes on below, to the new cap
            elif done["stop"]["reason"] != "accepted":
                points.append(done)
                break
            else:
                above = _accepted(done, storage)
                if "schedule" not in done:  # stored before points held their schedule: add it, for a later resume_from
                    done = point.amend(done | {"schedule": above[0].to_dict()})
                if done.get("final") is None and not point.report_only:  # accepted, its final cut off: go on with it
                    done = _with_final(done, policy, cfg.study.task, protocol, point, log)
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
        points.append(point(f"{method}:M{m}", lambda: _search_record(
            summary, study, method, m, lattice_steps, best, rung_formal(summary, best, lambda: RolloutObjective(
                peer, cfg.study.task, best.k, protocol).formal(best)["mean_score"]))))
        if not accepted:
            break
        points[-1] = _with_final(points[-1], policy, cfg.study.task, protocol, point, log)
        above = _accepted(points[-1], storage)
    # rungs below the stop that were searched before (a rung added above them since): measured, so in the report
    reported = {p["key"] for p in points}
    return points + [point(key, None) for m in sorted(set(rungs), reverse=True)
                     if (key := f"{method}:M{m}") not in reported and key in point]


def auto_ladder(cfg, policy, storage_url: str, folder: Path, point: Points, log) -> list[dict]:
    """``evo_auto``: per budget (``frontier.auto.speedups``, the smallest first) the lattice, its M and the schedule
    chosen together. An accepted uncached solver inside the budget is the budget's point; otherwise every lattice whose
    uncached solver is accepted (``auto.solvers`` at ``auto.steps``, evaluated as peer points where missing), and the
    policy's own, at the largest M whose schedule fits the budget, is ranked by its open-loop screen's best error
    (``auto.screen`` candidates against that lattice's own uncached sampling) and searched in that order, at most
    ``auto.lattices`` of them; the first accepted is the point. Stops at the first budget nothing meets."""
    from evo_opt.search.fidelity import BANK_SEED_START, ObservationBank
    from evo_opt.policy.flops import reference_flops, schedule_flops
    from evo_opt.objectives.rollout import RolloutObjective
    from evo_opt.policy.schedule import Schedule

    a, pc, task, protocol = cfg.frontier.auto, policy.config, cfg.study.task, _protocol(cfg)
    full_gflops = reference_flops(pc) / 1e9
    lattices, points, above = [(None, pc.num_inference_steps)], [], None  # the policy's own sampler first
    accepted_peers = []  # the uncached solvers that passed the gate
    for solver in a.solvers:
        for n in sorted(set(a.steps), reverse=True):
            peer = point(f"{solver}:N{n}", lambda s=solver, n=n: _uncached_record(policy, task, protocol, s, n))
            points += [peer] if peer else []  # in the report as the peers they are
            if peer is not None and peer["accepted"]:
                lattices.append((solver, n))
                accepted_peers.append(peer)
    bank_file = folder / f"openloop_bank_{cfg.openloop.bank_episodes}.npz"  # one bank, copied into every rung's folder
    for speedup in sorted(set(a.speedups)):
        budget, key = full_gflops / speedup, f"evo_auto:x{speedup:g}"
        if key in point or point.report_only:
            done = point(key, None)
            if done is None or not done["accepted"]:
                points += [done] if done else []
                break
            points.append(done if done.get("final") is not None or point.report_only else
                          _with_final(done, policy, task, protocol, point, log))
            above = Schedule.from_dict(done["schedule"])
            continue
        solvers = [p for p in accepted_peers if p["gflops"] <= budget]
        if solvers:  # the cheapest accepted solver that fits: the full schedule on its lattice
            peer = min(solvers, key=lambda p: p["gflops"])
            schedule = Schedule.full(pc.n_layer, peer["n"], peer["method"] if peer["method"] != "ddim" else None)
            record = point(key, lambda: {**{k: peer[k] for k in ("m", "n", "k", "gflops", "formal", "accepted")},
                                         "key": key, "method": "evo_auto", "lattice": f"{schedule.n_units} x {peer['n']} ({peer['method']})",
                                         "budget_gflops": budget, "chosen": peer["key"], "schedule": schedule.to_dict(),
                                         # the solver's own final where it has one (its full schedule is it, within 1e-6)
                                         "final": peer.get("final"), **({"final_of": peer["key"]} if peer.get("final") else {})})
            points.append(record if record.get("final") else _with_final(record, policy, task, protocol, point, log))
            above = schedule
            continue
        if not bank_file.exists():
            log(f"recording the open-loop bank of the lattice choice: {cfg.openloop.bank_episodes} uncached rollouts ...")
            ObservationBank.record(policy, task, cfg.openloop.bank_episodes, BANK_SEED_START).to_npz(bank_file)
        ranked = []
        for solver, n in lattices:
            peer = policy if solver is None else policy.with_solver(solver, n)
            fits = [m for m in range(1, n) if schedule_flops(peer.config, Schedule.uniform(pc.n_layer, n, m)) / 1e9 <= budget]
            if not fits:
                continue
            rung = _auto_rung(cfg, solver, n, max(fits), above, folder, storage_url, bank_file)
            search(rung, log=log)  # init_only: the study, its q_base, the screen's ranking
            screen = optuna.load_study(study_name=rung.study_name, storage=storage_url).user_attrs[SCREEN_KEY]
            ranked.append((screen["best"][0][0], solver, n, peer, rung))
        ranked.sort(key=lambda r: r[0])
        choice = [{"lattice": f"{solver or 'own'}:N{n}", "m": rung.study.refreshes_per_unit, "study": rung.study_name,
                   "screen_error": error} for error, solver, n, _, rung in ranked]
        log(f"{key}: lattices by their screen's best error: " +
            ", ".join(f"{c['lattice']} M={c['m']} {c['screen_error']:.3g}" for c in choice))
        searched = []
        for error, solver, n, peer, rung in ranked[:a.lattices]:
            with open_dict(rung):
                rung.init_only = False
            log(f"--- EVO, lattice chosen: {key} on {rung.study_name} ---")
            summary = search(rung, log=log)
            study = optuna.load_study(study_name=rung.study_name, storage=storage_url)
            best = Schedule.load(folder / rung.study_name / "best_schedule.json")
            formal = rung_formal(summary, best, lambda: RolloutObjective(peer, task, best.k, protocol).formal(best)["mean_score"])
            searched.append(_search_record(summary, study, "evo_auto", rung.study.refreshes_per_unit, rung.study.ddim_steps,
                                           best, formal) | {"key": key, "budget_gflops": budget, "lattice_choice": choice})
            if searched[-1]["accepted"]:
                break
        if not searched:
            log(f"{key}: no lattice has a schedule within {budget:.4f} GFLOP")
            break
        # the accepted one, else the best formal score of the lattices searched
        record = max(searched, key=lambda r: (r["accepted"], r["formal"]))
        record["searched"] = [r["study"] for r in searched]
        points.append(point(key, lambda: record))
        if not points[-1]["accepted"]:
            break
        points[-1] = _with_final(points[-1], policy, task, protocol, point, log)
        above = Schedule.from_dict(points[-1]["schedule"])
    # budgets beyond the stop measured before (a smaller one added since): measured, so in the report
    reported = {p["key"] for p in points}
    return points + [point(key, None) for x in sorted(set(a.speedups))
                     if (key := f"evo_auto:x{x:g}") not in reported and key in point]


def _auto_rung(cfg, solver, n: int, m: int, above, folder: Path, storage_url: str, bank_file: Path) -> DictConfig:
    """The search of ``evo_auto`` on one lattice at M = ``m`` (``init_only``: the study and its screen first), seeded
    with the thin cut of the budget above's accepted schedule where that was on the same lattice."""
    import shutil

    own = solver is None
    name = f"{cfg.study_name}-auto-M{m}" if own else f"{cfg.study_name}-auto-{solver}{n}-M{m}"
    rung = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    seeds = []  # the thin cut verified at once, then random cuts, as a ladder's rung
    if above is not None and above.n_steps == n and above.solver == (None if solver == "ddim" else solver) and above.k > 3 * above.n_layers * m:
        seeds = descended_seeds(above, None, cfg.frontier, m, folder / name)
    with open_dict(rung):
        rung.study.refreshes_per_unit, rung.study.max_evaluations = m, cfg.frontier.cap
        rung.study.ddim_steps = None if own else n
        if not own and solver != "ddim":
            rung.study.lattice_solver = solver
        rung.study_name, rung.storage, rung.runs_dir, rung.final_eval, rung.init_only = name, storage_url, str(folder), False, True
        preset = list(cfg.study.seed_schedules or [])
        rung.study.seed_schedules, rung.study.verify_seeds = [*seeds[:1], *preset, *seeds[1:]], len(seeds[:1]) + len(preset)
        rung.openloop.screen = cfg.frontier.auto.screen
    (folder / name).mkdir(parents=True, exist_ok=True)
    if not (folder / name / bank_file.name).exists():
        shutil.copyfile(bank_file, folder / name / bank_file.name)
    return rung


def _protocol(cfg):
    from evo_opt.objectives.rollout import Protocol

    return Protocol(**OmegaConf.to_container(cfg.study.protocol))


def _raised_cap(done: dict, cap: int, storage, log) -> bool:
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


def _accepted(point: dict, storage) -> tuple:
    """A finished rung's accepted schedule and, where its study is in this storage, the study's redundancy
    prior (the next rung's descent by ``prior``)."""
    here = point["study"] in optuna.get_all_study_names(storage)
    from evo_opt.search.redundancy import study_prior

    study = optuna.load_study(study_name=point["study"], storage=storage) if here else None
    prior = study_prior(study) if study else None
    return _schedule_of(point, study), None if prior is None else prior[0]


def _schedule_of(point: dict, study: optuna.Study | None):
    """A rung's accepted schedule: in its point, else (points stored before they held it) its study's accepted trial."""
    from evo_opt.policy.schedule import Schedule
    from evo_opt.objectives.early_stopping import stop_record
    from evo_opt.objectives.trial_schedule import schedule_of

    if "schedule" in point:
        return Schedule.from_dict(point["schedule"])
    if study is None:
        raise ValueError(f"the point {point['key']} holds no schedule and its study is not here; "
                         "rerun that rung here instead of adopting it")
    return schedule_of(study.trials[stop_record(study)["trial"]])


def _search_record(summary: dict, study: optuna.Study, method: str, m: int, lattice_steps, best, formal: float) -> dict:
    """A rung of a ladder: accepted when its search accepted, with :func:`rung_formal`'s score."""
    return {"key": f"{method}:M{m}", "method": method, "m": m, "n": lattice_steps, "k": summary["k"],
            "lattice": f"{3 * best.n_layers} x {best.n_steps}" + (f" ({best.solver})" if best.solver else ""), "gflops": summary["gflops_cached"], "formal": formal,
            "evaluations": summary["evaluated_schedules"], "stop": summary["stop"], "study": study.study_name,
            "schedule_signature": best.signature(), "schedule": best.to_dict(), "final": summary.get("final"),
            "search_wall_time_s": summary["search_wall_time_s"],
            "accepted": summary["stop"]["reason"] == "accepted"}  # the search's decision, also for an unverified best


def _schedule_record(objective, schedule, method: str, m: int) -> dict:
    from evo_opt.policy.flops import flops_report

    result = objective.formal(schedule)
    return {"key": f"{method}:M{m}", "method": method, "m": m, "n": None, "k": schedule.k,
            "lattice": f"{schedule.n_units} x {schedule.n_steps}", "gflops": flops_report(objective.policy.config, schedule)["gflops_cached"],
            "formal": result["mean_score"], "formal_ci95": result["ci95"], "schedule": schedule.to_dict(), "final": None}


def _uncached_record(policy, task, protocol, solver: str, n: int) -> dict:
    from evo_opt.policy.flops import reference_flops
    from evo_opt.objectives.rollout import RolloutObjective

    peer = policy.with_solver(solver, n)
    result = RolloutObjective(peer, task, 0, protocol).formal(None)
    return {"key": f"{solver}:N{n}", "method": solver, "m": None, "n": n, "k": None, "lattice": None,
            "gflops": reference_flops(peer.config) / 1e9, "formal": result["mean_score"], "formal_ci95": result["ci95"],
            "final": None}


def _with_final(p: dict, policy, task, protocol, point: Points, log) -> dict:
    """``p`` with its final 3 x 50 (finished seed groups are kept in the frontier study: a cut-off one goes on)."""
    from evo_opt.policy.schedule import Schedule
    from evo_opt.objectives.rollout import RolloutObjective

    log(f"final evaluation of {p['key']} ({protocol.final_groups} x {protocol.final_episodes}) ...")
    schedule = Schedule.from_dict(p["schedule"]) if p.get("schedule") else None  # on its own lattice
    peer = policy.with_solver(p["method"], p["n"]) if schedule is None else policy  # a solver in N steps, uncached
    return point.amend(p | {"final": brief(RolloutObjective(peer, task, 0, protocol).final(schedule, point.study))})


def _full_point(policy, points_study) -> dict:
    from evo_opt.policy.flops import reference_flops

    return {"method": "full", "gflops": reference_flops(policy.config) / 1e9, "formal": points_study.user_attrs["q_base"],
            "final": points_study.user_attrs.get("final_uncached")}


def _step_similarity(policy, task, path: Path, log) -> np.ndarray:
    """BAC's input, recorded once per weights (a file beside the storage)."""
    from evo_opt.analysis.methods import step_similarity

    if not path.exists():
        log("recording each unit's step similarity for BAC (uncached rollouts) ...")
        similarity = step_similarity(policy, task)
        return np.load(write_atomically(path, lambda p: np.save(p, similarity)))
    return np.load(path)
