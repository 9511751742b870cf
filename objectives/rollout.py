"""Rollout objective: a trial's schedule, applied to a frozen policy, scored by closed-loop rollouts.

The schedule comes from the sampler (the GA's proposal or an enqueued seed, through
:mod:`evo_opt.objectives.trial_schedule`) or, for stock Optuna samplers, from an encoding's parameters. Every trial
records its canonical schedule (:func:`~evo_opt.objectives.trial_schedule.record_schedule`, ``signature``), K, GFLOPs, per-unit counts and the
per-episode quick scores. A schedule whose signature another trial already evaluated (or is
evaluating) is pruned without rollouts, so no schedule is evaluated twice in a study.

The evaluation protocol (paper): quick = 20 episodes on fixed seeds, used as fitness; formal =
50 episodes on independent seeds (early-stopping verification and q_base); final = 3 seed
groups × 50 episodes on the task's test seeds. Optional (off by default): confirm = fresh episodes
that a high quick score must hold on before it counts (:mod:`evo_opt.objectives.early_stopping`).
"""

from __future__ import annotations

import copy
import threading
import time

import optuna
from optuna.trial import TrialState

from evo_opt.sim.evaluate import Episode, LockstepEvaluator, default_batch_size, evaluate
from evo_opt.policy.flops import flops_report
from evo_opt.policy.schedule import Schedule
from evo_opt.sim.tasks import Task, get_task
from evo_opt.common.workers import this_process
from evo_opt.objectives.openloop_pruner import ERROR_STEP
from evo_opt.objectives.protocol import Protocol  # noqa: F401 (where the objective's callers import it from)
from evo_opt.objectives.trial_schedule import LATTICE_KEY, lattice_attr, proposed_items, record_schedule


INTERRUPTED_KEY = "interrupted"  # a trial stopped by Ctrl-C (evo_opt.search.runner evaluates its schedule again on resume)
RETRY_OF_KEY = "retry_of"  # the trial that evaluates an interrupted trial's schedule again: the number it stands for
REFRESHES_PARAM = "refreshes"  # the params every sampler's trials report: refreshes per unit
WORKER_KEY = "worker"  # host:pid:start of the process evaluating the trial (evo_opt.common.workers.this_process)
CLAIM_KEY = "claimed"  # the trial has been evaluated and now decides whether it counts (claimed_by_other)
OPENLOOP_KEY = "openloop_error"  # the schedule's open-loop error, where the objective has a fidelity bank


class RolloutObjective:
    """``fidelity``: an :class:`~evo_opt.search.fidelity.ObservationBank`; each schedule's open-loop error on it is then
    reported (intermediate value at step 0) before its rollouts, which the study's pruner may skip."""

    def __init__(self, policy, task: Task | str, k: int, protocol: Protocol = Protocol(), encoding=None, fidelity=None):
        self.policy, self.k, self.protocol, self.fidelity = policy, k, protocol, fidelity
        self.task = get_task(task) if isinstance(task, str) else task  # a Task or its name, resolved once
        cfg = policy.config
        self.n_layers, self.n_steps = cfg.n_layer, cfg.num_inference_steps
        self.solver = policy.schedule_solver  # what the schedules on the policy's lattice name as their solver
        self.encoding = encoding
        self.screen = None  # acceptance=paired: (trial, schedule) -> the trial's value (objectives.paired_acceptance)
        self._local = threading.local()  # n_jobs > 1: each thread rolls out its own policy copy and envs

    @property
    def _worker(self):
        if not hasattr(self._local, "policy"):
            self._local.policy = copy.deepcopy(self.policy)
            p = self.protocol
            self._local.evaluator = LockstepEvaluator(self.task, p.batch_size or default_batch_size(self.task, p.quick_episodes),
                                                      p.env_workers, max_episode_steps=p.max_episode_steps)
        return self._local

    def schedule_of(self, trial: optuna.Trial) -> Schedule:
        items = proposed_items(trial)
        if items is None:
            if self.encoding is None:
                raise RuntimeError("the sampler proposed no schedule and no encoding is configured")
            items = self.encoding.suggest(trial)
        return Schedule.from_items(items, self.n_layers, self.n_steps, k=self.k, solver=self.solver)

    def __call__(self, trial: optuna.Trial) -> float:
        try:  # Ctrl-C at any point of the trial marks it, so a resumed search evaluates its schedule again
            trial.set_user_attr(WORKER_KEY, this_process())
            # the lattice before the sampler records the positions: a trial killed in between is retried on resume
            trial.set_user_attr(LATTICE_KEY, lattice_attr(self.n_layers, self.n_steps, self.solver))
            schedule = self.schedule_of(trial)
            record_schedule(trial, schedule)
            return self._evaluate(trial, schedule)
        except KeyboardInterrupt:
            trial.set_user_attr(INTERRUPTED_KEY, True)
            raise

    def _evaluate(self, trial: optuna.Trial, schedule: Schedule) -> float:
        signature = schedule.signature()
        trial.set_user_attr("signature", signature)
        duplicate = _yields_to(trial, _rivals(trial, signature))  # before the rollouts: one already evaluated or earlier
        if duplicate is not None:
            trial.set_user_attr("duplicate_of", duplicate)
            raise optuna.TrialPruned(f"schedule already evaluated by trial {duplicate}")
        report = flops_report(self.policy.config, schedule)
        trial.set_user_attr("k", schedule.k)
        trial.set_user_attr("gflops", report["gflops_cached"])
        trial.set_user_attr("unit_counts", list(schedule.unit_counts().values()))
        for unit, count in schedule.unit_counts().items():  # single-valued: recorded as is, whatever the sampler
            trial.suggest_int(f"{REFRESHES_PARAM} {unit}", count, count)  # (the dashboard's params and importances)
        save_trial_note(trial, schedule, report["gflops_cached"])
        if self.fidelity is not None:
            error = self.fidelity.error(self._worker.policy, schedule)
            trial.set_user_attr(OPENLOOP_KEY, error)
            trial.report(error, ERROR_STEP)
            if trial.should_prune():
                raise optuna.TrialPruned(f"open-loop error {error:.3g}: clearly worse than the parents'")
        if self.screen is not None:  # acceptance=paired: the paired screen's retained estimate
            value = self.screen(trial, schedule)
        else:
            result = self.quick(schedule)
            trial.set_user_attr("episode_scores", [round(e["score"], 4) for e in result["per_episode"]])
            trial.set_user_attr("quick_wall_time_s", round(result["wall_time_s"], 2))
            value = result["mean_score"]
        duplicate = claimed_by_other(trial, signature)  # two workers that drew it at the same moment
        if duplicate is not None:
            trial.set_user_attr("duplicate_of", duplicate)
            raise optuna.TrialPruned(f"schedule also evaluated by trial {duplicate}")
        return value

    def play(self, schedule, seed_start: int, episodes: int, desc: str) -> list[float]:
        """Per-episode scores of ``schedule`` (None: this objective's policy uncached) on consecutive seeds."""
        result = self._run(schedule, episodes, seed_start, desc, evaluator=self._worker.evaluator)
        return [e["score"] for e in result["per_episode"]]


    def _run(self, schedule, episodes: int, seed_start: int, desc: str, groups: int = 1, evaluator=None, **kw) -> dict:
        desc = f"{desc} ({'uncached' if schedule is None else f'K={schedule.k}'})"  # the bar: a terminal only
        return evaluate(self._worker.policy, self.task, n_episodes=episodes, n_groups=groups, seed_start=seed_start,
                        schedule=schedule, noise_seed=self.protocol.noise_seed, evaluator=evaluator, desc=desc,
                        batch_size=self.protocol.batch_size, workers=self.protocol.env_workers,
                        max_episode_steps=self.protocol.max_episode_steps, noise=self.protocol.noise, **kw)

    def quick(self, schedule) -> dict:
        p = self.protocol
        return self._run(schedule, p.quick_episodes, p.quick_seed_start, "quick", evaluator=self._worker.evaluator)

    def confirm(self, schedule) -> dict:
        p = self.protocol
        return self._run(schedule, p.confirm_episodes, p.confirm_seed_start, "confirm", evaluator=self._worker.evaluator)

    def formal(self, schedule, study: optuna.Study | None = None) -> dict:
        """The formal seeds, in ``formal_chunks`` chunks; with ``study`` (and more than one chunk), each
        finished chunk is kept in it, so an interrupted formal evaluation goes on at its next chunk."""
        p = self.protocol
        chunks = p.formal_chunks
        return self._kept("formal_chunks", schedule, study if chunks > 1 else None, p.formal_episodes // chunks,
                          p.formal_seed_start, "formal", chunks)

    def final(self, schedule, study: optuna.Study | None = None) -> dict:
        """The final seed groups; with ``study``, each finished group is kept in it, so an interrupted
        final evaluation goes on at its next group (the groups are independent: same scores)."""
        p = self.protocol
        return self._kept("final_groups", schedule, study, p.final_episodes, None, "final", p.final_groups)

    def _kept(self, kind: str, schedule, study, episodes: int, seed_start, desc: str, groups: int) -> dict:
        key = self._kept_key(kind, schedule)
        kept = list(study.user_attrs.get(key, [])) if study is not None else []

        def keep(group):
            kept.append([e.record() for e in group])
            study.set_user_attr(key, kept)

        done = [[Episode(**e) for e in group] for group in kept]
        return self._run(schedule, episodes, seed_start, desc, groups=groups, done_groups=done,
                         on_group=keep if study is not None else None)

    def kept(self, kind: str, schedule, study: optuna.Study) -> int:
        """Seed groups (``kind`` final_groups) or chunks (formal_chunks) of ``schedule``'s evaluation already kept
        in ``study`` by an interrupted one."""
        return len(study.user_attrs.get(self._kept_key(kind, schedule), []))

    def kept_scores(self, kind: str, schedule, study: optuna.Study) -> list[float]:
        """The per-episode scores of ``schedule``'s kept groups or chunks, in seed order."""
        return [e["score"] for group in study.user_attrs.get(self._kept_key(kind, schedule), []) for e in group]

    def _kept_key(self, kind: str, schedule) -> str:
        return f"{kind}:{self.n_steps}:{uncached_name(self.solver) if schedule is None else schedule.signature()}"


def uncached_name(solver: str | None) -> str:
    """The policy sampled uncached, as kept episodes name it: by its solver where that is not the policy's own or DDIM
    (whose keys, without one, the committed stores hold), so two solvers at one step count keep their episodes apart."""
    return "uncached" if solver is None else f"uncached@{solver}"


def save_trial_note(trial: optuna.Trial, schedule, gflops: float) -> None:
    """The trial page's note: the schedule per unit, in the table format ``evaluate --schedule`` reads (.txt)."""
    from optuna_dashboard import save_note

    save_note(trial, f"### Schedule: K = {schedule.k}, {gflops:.3f} GFLOP per query\n\n"
                     "Per unit, its refreshes and the steps it refreshes at (a `.txt` schedule file for "
                     "`python -m evo_opt.evaluate --schedule`):\n\n"
                     "```\n" + "\n".join(f"{line}  # {count}" for line, count in
                                         zip(schedule.to_table().splitlines(), schedule.unit_counts().values())) + "\n```\n")


def claimed_by_other(trial: optuna.Trial, signature: str, poll_s: float = 0.05, wait_s: float = 120.0) -> int | None:
    """Which other trial's evaluation of ``signature`` counts instead of ``trial``'s, both evaluated.

    Each trial marks its claim and only then reads the others' (so of two trials the later reader sees the other's
    claim): it yields to a complete one and to a lower-numbered one, and waits for a claimed higher-numbered one that
    is still running to end (that one has decided already: it completes, or yields to this one)."""
    trial.set_user_attr(CLAIM_KEY, True)
    deadline = time.monotonic() + wait_s
    while True:
        rivals = _rivals(trial, signature)
        if (winner := _yields_to(trial, rivals)) is not None:
            return winner
        if not any(CLAIM_KEY in o.user_attrs for o in rivals) or time.monotonic() > deadline:
            return None  # (past the deadline: a claimed rival that died before its tell; its heartbeat fails it)
        time.sleep(poll_s)


def _rivals(trial: optuna.Trial, signature: str) -> list:
    """The other complete or running trials of ``signature``."""
    return [o for o in trial.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
            if o.number != trial.number and o.user_attrs.get("signature") == signature]


def _yields_to(trial: optuna.Trial, rivals: list) -> int | None:
    """The rival whose evaluation counts instead of ``trial``'s: a complete one, else a lower-numbered one."""
    return next((o.number for o in rivals if o.state == TrialState.COMPLETE or o.number < trial.number), None)
