"""``python -m evo_opt.run study=<preset> sampler=<evo|random|tpe|nsga2>``: one EVO search.

Creates (or resumes) an Optuna study in an RDB, computes q_base and the redundancy prior once per
study, searches until a schedule is accepted by formal verification or the evaluation cap is
reached, then writes the best schedule, a summary and the final 3 × 50 evaluation into the run
folder ``runs/<study>-<sampler>/``. Rerunning the same command resumes the study.
"""

from __future__ import annotations

import logging
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import optuna
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from evo_opt.common.paired import confidence_text, percent_bounds
from evo_opt.common.typed import validated
from evo_opt.common.workers import threads_setting, use_threads
from evo_opt.objectives.early_stopping import Q_BASE, TargetEarlyStopping, stop_record, verifications
from evo_opt.objectives.openloop_pruner import OpenLoopPruner
from evo_opt.objectives.trial_schedule import SAMPLER_KEYS
from evo_opt.policy.schedule import Schedule, unit_name
from evo_opt.samplers.encodings import ENCODINGS
from evo_opt.samplers.fixed_cardinality import trial_generation
from evo_opt.search.config import Openloop
from evo_opt.search.dashboard import LiveDashboard
from evo_opt.search.results import matching_evaluation
from evo_opt.search.run_folder import default_storage, study_bank, this_command, write_run_record
from evo_opt.search.seeds import enqueue_seeds, screened_seeds, seed_schedules
from evo_opt.search.settings import check_run_settings, check_study_settings
from evo_opt.search.storage import adopt_shared_evaluations, check_resumable, open_storage, recover_trials, wait_for_running
from evo_opt.sim.tasks import check_policy_fits, get_task


def make_sampler(cfg: DictConfig, k: int, n_layers: int, n_steps: int, prior: np.ndarray | None):
    """The preset's sampler, built from its ``build`` block by Hydra's ``instantiate``, and the encoding a stock Optuna
    sampler searches through (None for a sampler that proposes whole schedules, EVO's GA, which gets the lattice, K
    and the prior here)."""
    s = cfg.sampler
    n_units = 3 * n_layers
    required = Schedule.required_items(n_layers, n_steps)
    if "encoding" in s:  # every point of the encoding decodes to K valid positions
        try:
            sampler = instantiate(s.build)
        except InstantiationException as exc:  # Hydra names the target over lines; the cause is the error to tell
            raise ValueError(str(exc.__cause__ or exc)) from None
        return sampler, ENCODINGS[s.encoding](n_units * n_steps, k, required)
    groups = quota = None
    if s.block_wise:
        groups = np.repeat(np.arange(n_units), n_steps)
        quota = {b: cfg.study.refreshes_per_unit for b in range(n_units)}
    return instantiate(s.build)(n_items=n_units * n_steps, k=k, required=required, groups=groups, group_quota=quota,
                                prior=prior.ravel() if (prior is not None and s.use_prior) else None, n_steps=n_steps,
                                **SAMPLER_KEYS), None


def sampler_settings(sampler: DictConfig) -> dict:
    """The sampler's settings as a study stores and compares them: its options, not ``build`` (made from them)."""
    return {key: value for key, value in OmegaConf.to_container(sampler).items() if key != "build"}


class ProgressPrinter:
    """One line per finished trial: number, evaluated schedules against the cap, generation, score,
    best so far, q_base and the target, formal checks, elapsed time and an estimate of the time left."""

    def __init__(self, log, cap: int | None, delta_acc: float):
        self.log, self.cap, self.delta_acc, self.start = log, cap, delta_acc, time.perf_counter()
        self.first_done: int | None = None  # evaluated schedules when this process finished its first trial

    def __call__(self, study: optuna.Study, trial) -> None:
        gen = trial_generation(trial)
        gen = "-" if gen is None else gen
        value = "pruned (duplicate)" if trial.value is None else f"{trial.value:.3f}"
        try:
            best = f"{study.best_value:.3f}"
        except ValueError:
            best = "-"
        done = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
        elapsed = time.perf_counter() - self.start
        left = ""
        if self.first_done is None:
            self.first_done = done - 1
        if self.cap is not None and done > self.first_done:  # this process's pace so far, up to the cap at most
            left = f", at most {_minutes(elapsed / (done - self.first_done) * max(self.cap - done, 0))} left"
        q_base = study.user_attrs.get(Q_BASE, float("nan"))
        n_ver = len(verifications(study))
        if self.delta_acc is None:  # acceptance=paired: the value is the screen's retained estimate
            screen = trial.user_attrs.get("screen", {})
            where = (f"screen {screen['verdict']} after {screen.get('played', screen['episodes'])} paired episodes  " if screen else "")
            self.log(f"trial {trial.number:4d}  {done}/{self.cap if self.cap is not None else '-'}  gen {gen}  retained {value}  "
                     f"{where}best {best}  certificates {n_ver}  [{_minutes(elapsed)}{left}]")
            return
        self.log(f"trial {trial.number:4d}  {done}/{self.cap if self.cap is not None else '-'}  gen {gen}  quick {value}  "
                 f"best {best}  q_base {q_base:.3f}  target {q_base - self.delta_acc:.3f}  formal checks {n_ver}  "
                 f"[{_minutes(elapsed)}{left}]")


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


class Interrupted(Exception):
    """Ctrl-C: what was interrupted, said in one line (the CLIs exit 130 without a traceback)."""


def search(cfg: DictConfig, log=print) -> dict:
    study_cfg = check_study_settings(cfg.study)  # before the imports: bad input is told in seconds, not after torch loads
    openloop = validated(Openloop, cfg.openloop, "openloop.")
    check_run_settings(cfg)
    # imported here: runner loads without torch, so the commands importing it start fast
    from evo_opt.policy.checkpoint import load_any_policy
    from evo_opt.search.redundancy import prior_heatmap, redundancy_prior, save_study_prior, study_prior
    from evo_opt.search.study_report import publish_files, write_study_report
    from evo_opt.objectives.paired_acceptance import EpisodeStore, PairedAcceptance, PairedScreen, PairedSettings
    from evo_opt.objectives.rollout import RolloutObjective

    acceptance = OmegaConf.to_container(cfg.acceptance)
    paired = PairedSettings(**{k: v for k, v in acceptance.items() if k != "name"}) if acceptance["name"] == "paired" else None
    if paired is not None and cfg.study.protocol.get("noise") != "episode":
        raise ValueError("acceptance=paired needs study.protocol.noise=episode (paired episodes)")

    run_dir = Path(cfg.runs_dir) / cfg.study_name
    pruner = OpenLoopPruner(parents=openloop.parents, ratio=openloop.ratio) if openloop.prune else None
    threads = threads_setting(cfg.threads)
    use_threads(threads)
    policy = trained = load_any_policy(cfg.study.checkpoint, trust_pickle=cfg.trust_pickle)
    task = get_task(study_cfg.task)  # resolved once, passed as the Task from here on
    check_policy_fits(task, policy.config)
    ddim_steps = study_cfg.ddim_steps
    if ddim_steps is not None:
        if ddim_steps > policy.config.num_inference_steps:
            raise ValueError(f"study.ddim_steps={ddim_steps} is outside its valid range [1, {policy.config.num_inference_steps}]")
        policy = policy.with_solver(study_cfg.lattice_solver, ddim_steps)  # the search's lattice: that solver in fewer steps
    pc = policy.config
    n_units, n_steps = 3 * pc.n_layer, pc.num_inference_steps
    m = study_cfg.refreshes_per_unit
    if m > n_steps:
        raise ValueError(f"study.refreshes_per_unit={m} is outside its valid range [1, {n_steps}] (K = M x {n_units})")
    k = m * n_units
    seeds = seed_schedules(cfg.study.get("seed_schedules") or [], policy, m, k)  # errors before anything is written
    # the sampler's options, checked by its own constructor (on a flat prior) before anything is written
    try:
        make_sampler(cfg, k, pc.n_layer, n_steps, np.ones((n_units, n_steps)))
    except ValueError as exc:
        raise ValueError(f"sampler={cfg.sampler.name}: {exc}") from None
    protocol = study_cfg.protocol
    full_result = None
    if cfg.full_result:
        full_result = matching_evaluation(cfg.full_result, trained.source, task, protocol)
    if cfg.storage is None:
        run_dir.mkdir(parents=True, exist_ok=True)  # the default SQLite file lives in the run folder
    storage_url = cfg.storage or default_storage(run_dir)
    storage = open_storage(storage_url)
    run_dir.mkdir(parents=True, exist_ok=True)
    study = optuna.create_study(study_name=cfg.study_name, storage=storage, direction="maximize", load_if_exists=True)
    settings = {"study": OmegaConf.to_container(cfg.study), "sampler": sampler_settings(cfg.sampler),
                "seed": cfg.seed, "k": k, "weights_sha256": trained.source.weights_sha256, "acceptance": acceptance}
    if "settings" not in study.user_attrs:
        study.set_user_attr("settings", settings)
    else:
        check_resumable(study.user_attrs["settings"], settings, f"study {cfg.study_name!r} in {storage_url}", cfg.study.checkpoint)

    write_run_record(run_dir, study=cfg.study_name, storage=storage_url, preset=cfg.study.name, sampler=cfg.sampler.name,
                     checkpoint=cfg.study.checkpoint, weights_sha256=settings["weights_sha256"], command=this_command())
    enqueue_seeds(study, seeds, cfg.study.verify_seeds, log)
    adopt_shared_evaluations(study, storage, settings, log)
    prior = None
    if cfg.sampler.name.startswith("evo") and cfg.sampler.use_prior:
        if study_prior(study) is None:
            log("computing the redundancy prior from uncached rollouts ...")
            p = cfg.study.prior
            weights = redundancy_prior(policy, task, metrics=(p.metric,), n_episodes=p.episodes, max_queries=p.max_queries)
            save_study_prior(study, weights[p.metric], p.metric)
        prior, metric = study_prior(study)
        units = [unit_name(b) for b in range(prior.shape[0])]
        publish_files(study, run_dir, {"redundancy.html": prior_heatmap(prior, metric),
                                         "prior.json": {"metric": metric, "units": units, "weights": prior.tolist()}})
    sampler, encoding = make_sampler(cfg, k, pc.n_layer, n_steps, prior)
    study = optuna.load_study(study_name=cfg.study_name, storage=storage, sampler=sampler, pruner=pruner)
    bank = study_bank(policy, task, openloop.bank_episodes, run_dir, study, log) if pruner or openloop.screen else None
    if openloop.screen:
        enqueue_seeds(study, screened_seeds(study, policy, bank, m, openloop.screen, openloop.screen_keep, cfg.seed, log), 0, log)
    objective = RolloutObjective(policy, task, k, protocol, encoding, fidelity=bank if pruner else None)
    # full precision: the policy as trained (with ddim_steps the target stays its score, not its DDIM sampling's)
    full = objective if ddim_steps is None else RolloutObjective(trained, task, k, protocol)
    if paired is not None:
        store = EpisodeStore(study, paired.chunk)
        objective.screen = PairedScreen(objective, full, paired, store)
        stopper = PairedAcceptance(objective, full, paired, store, cfg.study.max_evaluations, log=log)
    else:
        stopper = TargetEarlyStopping(objective, cfg.study.delta_acc, cfg.study.max_evaluations, log=log)
    log(f"study {cfg.study_name}: K={k} (M={cfg.study.refreshes_per_unit}), sampler {cfg.sampler.name}, "
        f"acceptance {acceptance['name']}, storage {storage_url}")
    if ddim_steps is not None and paired is None:
        TargetEarlyStopping(full, log=log).q_base(study)
    q_base = stopper.q_base(study)
    log(f"q_base = {q_base:.3f}")
    if q_base <= cfg.study.delta_acc:
        log(f"warning: q_base {q_base:.3f} <= delta_acc {cfg.study.delta_acc}: the uncached policy scores (almost) nothing "
            "on the formal seeds, so any schedule meets the target; train the policy further before searching")
    if cfg.init_only:  # create the study once, then start the workers (docs/search.md)
        log(f"study {cfg.study_name} initialised")
        return {}
    stopper.reopen_if_cap_raised(study)
    stopper.verify_pending(study)
    live = LiveDashboard(title=cfg.study_name, policy=cfg.study.checkpoint, weights_sha256=settings["weights_sha256"],
                         task=task.name, n_layers=pc.n_layer, n_steps=n_steps, k=k, protocol=protocol,
                         delta_acc=cfg.study.delta_acc, cap=cfg.study.max_evaluations, paired=paired)
    live.describe(study)
    if stop_record(study) is None:
        recover_trials(study, log)
        printer = ProgressPrinter(log, cfg.study.max_evaluations, None if paired else cfg.study.delta_acc)
        def recover(study, trial):  # a dead worker's trial, before the cap counts; threads for the workers now here
            recover_trials(study, log)
            use_threads(threads)
        callbacks = [recover, printer, stopper, live] if cfg.progress else [recover, stopper, live]
        try:
            study.optimize(objective, n_jobs=cfg.n_jobs, callbacks=callbacks, catch=())
        except KeyboardInterrupt:
            n = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
            raise Interrupted(f"stopped after {n} evaluated schedules of study {cfg.study_name}") from None
    log(f"search stopped: {stop_record(study)}")
    wait_for_running(study, log)
    if ddim_steps is not None and cfg.final_eval and full_result is None and "final_uncached" not in study.user_attrs:
        log("final evaluation of the policy as trained (uncached, its own sampler) ...")
        full_result = full.final(None, study)
    summary = write_study_report(study, objective, run_dir, final_eval=cfg.final_eval, log=log, full_result=full_result,
                                 full_objective=full, stopper=stopper)
    log(outcome(summary, run_dir))
    return summary


def outcome(s: dict, run_dir: Path) -> str:
    """The run's last line: what it found and where the report is."""
    where = f"report: {run_dir / 'summary.md'}"
    found = (f"K={s['k']}, {s['flops_ratio']:.2f}x fewer FLOPs than full precision" +
             (f", final {s['final']['mean_score']:.3f} ± {s['final']['std_across_groups']:.3f} "
              f"({100 * s['retained']:.1f}% of full precision's {s['final_uncached']['mean_score']:.3f})" if "final" in s else ""))
    if s.get("acceptance", {}).get("name") == "paired":
        return paired_outcome(s, found, where)
    if s["stop"] and s["stop"]["reason"] == "accepted":
        v = next(v for v in s["verifications"] if v["accepted"])
        return (f"accepted: trial {v['trial']}'s schedule (formal {v['formal']:.3f} >= target "
                f"{v['q_base'] - v['delta_acc']:.3f}), {found}; {where}")
    return f"no schedule accepted in {s['evaluated_schedules']} evaluations; best trial {s['best_trial']}: {found}; {where}"


def paired_outcome(s: dict, found: str, where: str) -> str:
    """The last line under acceptance=paired: certified or not, retained % [bounds] and the episodes spent."""
    a = s["acceptance"]
    spent = sum(v["decision"]["episodes"] for v in s["verifications"])
    held = s.get("held_out")
    held = (f"; held-out {held['episodes']} paired episodes: retained {percent_bounds(held['retained'], held['lo'], held['hi'])}"
            if held else "")
    if s["stop"] and s["stop"]["reason"] == "accepted":
        v = next(v for v in s["verifications"] if v["accepted"])
        d = v["decision"]
        return (f"certified: trial {v['trial']}'s schedule keeps >= {100 * (1 - a['margin']):.0f}% of full precision "
                f"(retained {percent_bounds(d['retained'], d['lo'], d['hi'])} at "
                f"{100 * a['confidence']:.0f}% across the study, {d['episodes']} paired episodes; {spent} in "
                f"{len(s['verifications'])} decision(s)), {found}{held}; {where}")
    best = next((v["decision"] for v in s["verifications"] if v["trial"] == s["best_trial"]), None) or s.get("best_screen")
    shown = (f"{'certificate' if best is not s.get('best_screen') else 'screen'} retained "
             f"{percent_bounds(best['retained'], best['lo'], best['hi'])} ({confidence_text(best['alpha'])} bounds) over {best['episodes']} paired episodes, "
             f"{best['verdict']}" if best else f"screen retained {100 * s['best_quick']:.1f}%")
    return (f"not certified: {s.get('screens_passed', 0)} of {s['evaluated_schedules']} screened schedules passed the screen "
            f"({s.get('screen_episodes', 0)} paired episodes), {len(s['verifications'])} certificate(s) ({spent} paired "
            f"episodes); best trial {s['best_trial']} ({shown}): {found}{held}; {where}")


def run_job(job, cfg: DictConfig) -> None:
    """What the Hydra CLIs (run, frontier) do around their job: stdout line-buffered, Optuna's per-trial logging
    off where ours reports progress, bad input as one line on stderr and exit status 2."""
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    sys.stdout.reconfigure(line_buffering=True)  # progress lines reach a pipe or a nohup log as they are printed
    if cfg.progress:
        optuna.logging.set_verbosity(optuna.logging.WARNING)  # ProgressPrinter reports each trial
    quiet = _QuietInterrupts()
    for handler in logging.getLogger("optuna").handlers + logging.getLogger().handlers:  # records of optuna.* reach these
        handler.addFilter(quiet)
    try:
        job()
    except (ValueError, optuna.exceptions.StorageInternalError) as exc:  # CheckpointError, ScheduleError among them
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, Interrupted) as exc:
        where = f"{exc}; " if isinstance(exc, Interrupted) else ""
        print(f"interrupted: {where}rerun the same command to resume", file=sys.stderr)
        sys.exit(130)


class _QuietInterrupts(logging.Filter):
    """Optuna logs a trial stopped by Ctrl-C as failed, with its traceback, then its value: the CLI says it in one line."""

    interrupted = False

    def filter(self, record) -> bool:
        if record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt):
            self.interrupted = True
            return False
        return not (self.interrupted and "failed with value" in record.getMessage())
