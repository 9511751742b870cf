"""Target-conditioned early stopping (paper Eqs. 8-9) as an Optuna study callback.

``q_base`` is the formal score of the uncached policy, computed once per study and stored in
it. When a completed trial's quick score reaches ``q_base``, its schedule gets a formal
evaluation on independent seeds; it is accepted when ``formal >= q_base - delta_acc``. Every
verification is recorded in the study's user attributes (not as a trial, so the GA population
is untouched) and only once it has finished, so a crash mid-verification never counts as an
acceptance; :meth:`TargetEarlyStopping.verify_pending` redoes unfinished ones on resume. A stop
is a flag in storage that every worker checks, not only ``study.stop()`` of one process.

Honest selection (``protocol.confirm_episodes`` > 0): the best of many noisy quick scores overstates
its schedule, so a quick score that reaches ``q_base`` is first confirmed on fresh episodes and
triggers the formal evaluation only if the mean over its quick and confirmation episodes still does;
a search that accepts nothing reports the best of its top ``confirm_top`` quick scores so confirmed.
Confirmations are kept in the study (by signature), so none is played twice.
"""

from __future__ import annotations

import optuna
from optuna.trial import FrozenTrial, TrialState

from evo_opt.trial_schedule import VERIFY_KEY, schedule_of

Q_BASE = "q_base"
VERIFICATIONS = "verifications"
CONFIRMATIONS = "confirmations"
STOP = "stop"


def stop_record(study: optuna.Study) -> dict | None:
    return study.user_attrs.get(STOP)


class TargetEarlyStopping:
    """A trial marked ``VERIFY_KEY`` (a seed enqueued so, ``evo_opt.run.enqueue_seeds``) is verified whatever its
    quick score: a frontier rung's first seed is the schedule accepted one rung up, cut down, and one formal
    evaluation tells whether it still holds."""

    def __init__(self, objective, delta_acc: float = 0.02, max_evaluations: int | None = None, log=print):
        self.objective, self.delta_acc, self.max_evaluations, self.log = objective, delta_acc, max_evaluations, log

    def _triggers(self, study: optuna.Study, trial: FrozenTrial, q_base: float) -> bool:
        """Paper Eq. 8 (quick >= q_base, confirmed if the protocol says so), or a seed marked to be verified."""
        if trial.user_attrs.get(VERIFY_KEY):
            return True
        if trial.value < q_base:
            return False
        return self.objective.protocol.confirm_episodes == 0 or self.confirmed(study, trial) >= q_base

    def confirmed(self, study: optuna.Study, trial: FrozenTrial) -> float:
        """The trial's score over its quick and its fresh confirmation episodes (played once per schedule)."""
        signature = trial.user_attrs["signature"]
        if signature not in study.user_attrs.get(CONFIRMATIONS, {}):
            p = self.objective.protocol
            confirm = self.objective.confirm(schedule_of(trial))["mean_score"]
            pooled = confirmed_score(trial.value, confirm, p)
            record = {"trial": trial.number, "quick": trial.value, "confirm": confirm, "pooled": pooled}
            # re-read just before writing: another worker may have added one meanwhile
            study.set_user_attr(CONFIRMATIONS, {**study.user_attrs.get(CONFIRMATIONS, {}), signature: record})
            self.log(f"trial {trial.number}: quick {trial.value:.3f}, on {p.confirm_episodes} fresh episodes "
                     f"{confirm:.3f} -> {pooled:.3f} over both")
        return study.user_attrs[CONFIRMATIONS][signature]["pooled"]

    def honest_best(self, study: optuna.Study) -> FrozenTrial:
        """The search's best when nothing was accepted: with confirmation on, the best confirmed of the
        top ``confirm_top`` quick scores (and of any confirmed before), else the best quick score."""
        if self.objective.protocol.confirm_episodes == 0:
            return study.best_trial
        done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: -t.value)
        for trial in done[:self.objective.protocol.confirm_top]:
            self.confirmed(study, trial)
        return best_confirmed(study)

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
        if trial.state == TrialState.COMPLETE and self._triggers(study, trial, self.q_base(study)):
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
            if self._triggers(study, trial, q_base) and trial.number not in done:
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
        confirmation = study.user_attrs.get(CONFIRMATIONS, {}).get(trial.user_attrs["signature"])
        record = {"trial": trial.number, "signature": trial.user_attrs["signature"], "quick": trial.value,
                  **({"confirmed": confirmation["pooled"]} if confirmation else {}),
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


def confirmed_score(quick, confirm, protocol):
    """The mean score over a schedule's quick and confirmation episodes (numbers or arrays)."""
    return (quick * protocol.quick_episodes + confirm * protocol.confirm_episodes) / (protocol.quick_episodes + protocol.confirm_episodes)


def best_confirmed(study: optuna.Study) -> FrozenTrial | None:
    """The trial whose schedule has the best confirmed score (None if none was confirmed)."""
    kept = study.user_attrs.get(CONFIRMATIONS, {})
    return study.trials[max(kept.values(), key=lambda c: c["pooled"])["trial"]] if kept else None


def _stop_this_worker(study: optuna.Study) -> None:
    try:
        study.stop()
    except RuntimeError:  # called outside optimize() (e.g. directly): nothing to stop
        pass
