"""``evo_auto``: a frontier whose lattice the search chooses per budget: the cheapest accepted uncached solver that fits,
else each accepted solver's lattice and the policy's own ranked by their open-loop screens and searched in that order."""

from __future__ import annotations

from pathlib import Path

import optuna
from omegaconf import DictConfig, OmegaConf, open_dict

from evo_opt.analysis.frontier_points import Points
from evo_opt.analysis.frontier_records import descended_seeds, protocol_of, rung_formal, search_record, uncached_record, with_final
from evo_opt.policy.flops import reference_flops, schedule_flops
from evo_opt.policy.schedule import Schedule
from evo_opt.search.runner import search
from evo_opt.search.seeds import SCREEN_KEY


def auto_ladder(cfg, policy, storage_url: str, folder: Path, point: Points, log) -> list[dict]:
    """``evo_auto``: per budget (``frontier.auto.speedups``, the smallest first) the lattice, its M and the schedule
    chosen together. An accepted uncached solver inside the budget is the budget's point; otherwise every lattice whose
    uncached solver is accepted (``auto.solvers`` at ``auto.steps``, evaluated as peer points where missing), and the
    policy's own, at the largest M whose schedule fits the budget, is ranked by its open-loop screen's best error
    (``auto.screen`` candidates against that lattice's own uncached sampling) and searched in that order, at most
    ``auto.lattices`` of them; the first accepted is the point. Stops at the first budget nothing meets."""
    # imported here: frontier_auto loads without torch, so the commands importing it start fast
    from evo_opt.search.fidelity import BANK_SEED_START, ObservationBank
    from evo_opt.objectives.rollout import RolloutObjective

    a, pc, task, protocol = cfg.frontier.auto, policy.config, cfg.study.task, protocol_of(cfg)
    full_gflops = reference_flops(pc) / 1e9
    lattices, points, above = [(None, pc.num_inference_steps)], [], None  # the policy's own sampler first
    accepted_peers = []  # the uncached solvers that passed the gate
    for solver in a.solvers:
        for n in sorted(set(a.steps), reverse=True):
            peer = point(f"{solver}:N{n}", lambda s=solver, n=n: uncached_record(policy, task, protocol, s, n))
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
                          with_final(done, policy, task, protocol, point, log))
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
            points.append(record if record.get("final") else with_final(record, policy, task, protocol, point, log))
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
            rung = auto_rung(cfg, solver, n, max(fits), above, folder, storage_url, bank_file)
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
            searched.append(search_record(summary, study, "evo_auto", rung.study.refreshes_per_unit, rung.study.ddim_steps,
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
        points[-1] = with_final(points[-1], policy, task, protocol, point, log)
        above = Schedule.from_dict(points[-1]["schedule"])
    # budgets beyond the stop measured before (a smaller one added since): measured, so in the report
    reported = {p["key"] for p in points}
    return points + [point(key, None) for x in sorted(set(a.speedups))
                     if (key := f"evo_auto:x{x:g}") not in reported and key in point]


def auto_rung(cfg, solver, n: int, m: int, above, folder: Path, storage_url: str, bank_file: Path) -> DictConfig:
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
