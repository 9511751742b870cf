"""Target-conditioned early stopping (paper Eqs. 8-9) as an Optuna study callback.

``q_base`` is the formal score of the uncached policy, computed once per study and stored in
it. When a completed trial's quick score reaches ``q_base``, its schedule gets a formal
evaluation on independent seeds; it is accepted when ``formal >= q_base - delta_acc``. Every
verification is recorded in the study's user attributes (not as a trial, so the GA population
is untouched) and only once it has finished, so a crash mid-verification never counts as an
acceptance; :meth:`TargetEarlyStopping.verify_pending` redoes unfinished ones on resume. A stop
is a flag in storage that every worker checks, not only ``study.stop()`` of one process.
"""

from __future__ import annotations

import optuna
from optuna.trial import FrozenTrial, TrialState

from evo_opt.objectives.rollout import RETRY_OF_KEY
from evo_opt.trial_schedule import ORIGIN_KEY, schedule_of

Q_BASE = "q_base"
VERIFICATIONS = "verifications"
STOP = "stop"


def stop_record(study: optuna.Study) -> dict | None:
    return study.user_attrs.get(STOP)


class TargetEarlyStopping:
    """``verify_seeds``: also verify the first ``verify_seeds`` seed schedules (the study's first trials)
    whatever their quick score (a frontier rung's first seed is the schedule accepted one rung up, cut
    down: one formal evaluation tells whether it still holds)."""

    def __init__(self, objective, delta_acc: float = 0.02, max_evaluations: int | None = None, log=print,
                 verify_seeds: int = 0):
        self.objective, self.delta_acc, self.max_evaluations, self.log = objective, delta_acc, max_evaluations, log
        self.verify_seeds = verify_seeds

    def _triggers(self, trial: FrozenTrial, q_base: float) -> bool:
        """Paper Eq. 8 (quick >= q_base), or one of the first ``verify_seeds`` seed schedules."""
        number = trial.user_attrs.get(RETRY_OF_KEY, trial.number)  # a retried seed is still that seed
        seeded = number < self.verify_seeds and str(trial.user_attrs.get(ORIGIN_KEY, "")).startswith("seed")
        return trial.value >= q_base or seeded

    def q_base(self, study: optuna.Study) -> float:
        if Q_BASE not in study.user_attrs:
            kept = self.objective.kept("formal_chunks", None, study)
            self.log("computing q_base: formal evaluation of the uncached policy"
                     + (f" ({kept} of {self.objective.protocol.formal_chunks} chunks kept from an interrupted run)" if kept else "") + " ...")
            result = self.objective.formal(None, study)
            study.set_user_attr(Q_BASE, result["mean_score"])
            study.set_user_attr("q_base_eval", {k: result[k] for k in ("mean_score", "success_rate", "n_episodes", "seed_start")})
        return study.user_attrs[Q_BASE]

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if stop_record(study) is not None:
            _stop_this_worker(study)
            return
        if trial.state == TrialState.COMPLETE and self._triggers(trial, self.q_base(study)):
            self._verify(study, trial)
        if stop_record(study) is None and self.max_evaluations is not None:
            evaluated = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
            if evaluated >= self.max_evaluations:
                self._stop(study, {"reason": "cap", "evaluations": evaluated})
        if stop_record(study) is not None:
            _stop_this_worker(study)

    def reopen_if_cap_raised(self, study: optuna.Study) -> None:
        """A study stopped at its cap continues when it is resumed with a higher one."""
        stop = stop_record(study)
        if stop and stop["reason"] == "cap" and (self.max_evaluations is None or self.max_evaluations > stop["evaluations"]):
            self.log(f"cap raised from {stop['evaluations']} to {self.max_evaluations} evaluations: the search goes on")
            study.set_user_attr(STOP, None)  # user attributes cannot be deleted; None reads as "not stopped"

    def verify_pending(self, study: optuna.Study) -> None:
        """Verify completed triggers that have no finished verification (e.g. after a crash)."""
        q_base = self.q_base(study)
        done = {v["trial"] for v in study.user_attrs.get(VERIFICATIONS, [])}
        for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if stop_record(study) is not None:
                return
            if self._triggers(trial, q_base) and trial.number not in done:
                self._verify(study, trial)

    def _verify(self, study: optuna.Study, trial: FrozenTrial) -> None:
        q_base = study.user_attrs[Q_BASE]
        verified = study.user_attrs.get(VERIFICATIONS, [])
        if any(v["signature"] == trial.user_attrs.get("signature") for v in verified):
            return
        why = f">= q_base {q_base:.3f}" if trial.value >= q_base else "(a seed schedule)"
        self.log(f"trial {trial.number}: quick {trial.value:.3f} {why} -> formal evaluation")
        schedule = schedule_of(trial)
        result = self.objective.formal(schedule, study)
        accepted = result["mean_score"] >= q_base - self.delta_acc
        record = {"trial": trial.number, "signature": trial.user_attrs["signature"], "quick": trial.value,
                  "formal": result["mean_score"], "q_base": q_base, "delta_acc": self.delta_acc, "accepted": accepted,
                  "evaluations_before": len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))}
        # re-read just before writing: another worker may have appended meanwhile
        study.set_user_attr(VERIFICATIONS, study.user_attrs.get(VERIFICATIONS, []) + [record])
        self.log(f"trial {trial.number}: formal {result['mean_score']:.3f} vs target {q_base - self.delta_acc:.3f} -> "
                 f"{'ACCEPTED' if accepted else 'rejected'}")
        if accepted:
            self._stop(study, {"reason": "accepted", "trial": trial.number, "formal": result["mean_score"]})

    @staticmethod
    def _stop(study: optuna.Study, record: dict) -> None:
        if stop_record(study) is None:
            study.set_user_attr(STOP, record)  # __call__ then stops this worker; the others at their next trial


def _stop_this_worker(study: optuna.Study) -> None:
    try:
        study.stop()
    except RuntimeError:  # called outside optimize() (e.g. directly): nothing to stop
        pass
