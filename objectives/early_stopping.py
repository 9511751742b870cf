"""Target-conditioned early stopping (paper Eqs. 8-9) as an Optuna study callback.

``q_base`` is the formal score of the uncached policy, computed once per study and stored in
it. When a completed trial's quick score reaches ``q_base``, its schedule gets a formal
evaluation on independent seeds; it is accepted when ``formal >= q_base - delta_acc``. Every
verification is recorded in the study's user attributes (not as a trial, so the GA population
is untouched) and only once it has finished, so a crash mid-verification never counts as an
acceptance; :meth:`TargetEarlyStopping.verify_pending` redoes unfinished ones on resume. A stop
is a function of the records in storage that every worker checks, not only ``study.stop()`` of one process.

Decisions are atomic records: each verification, confirmation and decision ticket is its own study attribute
(``verification:<trial>``, ``confirmation:<signature>``, ``decision_ticket:<trial>``), so workers deciding at the
same moment never overwrite one another's (storages write one attribute at a time; distinct keys never conflict),
and the stop is derived from them (:func:`stop_record`): an acceptance wins over a cap stop written before or after it.
Studies written before these records (one list, one dict, one stop attribute) read the same.

Honest selection (``protocol.confirm_episodes`` > 0): the best of many noisy quick scores overstates
its schedule, so a quick score that reaches ``q_base`` is first confirmed on fresh episodes and
triggers the formal evaluation only if the mean over its quick and confirmation episodes still does;
a search that accepts nothing reports the best of its top ``confirm_top`` quick scores so confirmed.
Confirmations are kept in the study (by signature), so none is played twice.
"""

from __future__ import annotations

import time

import optuna
from optuna.trial import FrozenTrial, TrialState

from evo_opt.objectives.trial_schedule import VERIFY_KEY, schedule_of

Q_BASE = "q_base"
VERIFICATION = "verification:"  # + trial number: its finished verification
CONFIRMATION = "confirmation:"  # + schedule signature: its confirmation on fresh episodes
TICKET = "decision_ticket:"  # + trial number: its place among the study's paired decisions (decision_index)
CAP_STOP = "cap_stop"  # the cap's stop, or None once a raised cap reopened the search
# before the records: one attribute each for every verification, every confirmation and the stop (read, not written)
VERIFICATIONS, CONFIRMATIONS, STOP = "verifications", "confirmations", "stop"


def verifications(study: optuna.Study) -> list[dict]:
    """The study's finished verifications in the order they were decided (decision index, then trial)."""
    return _verifications(study.user_attrs)


def _verifications(attrs: dict) -> list[dict]:
    records = list(attrs.get(VERIFICATIONS, [])) + [v for k, v in attrs.items() if k.startswith(VERIFICATION)]
    return sorted(records, key=lambda v: (v.get("decision_index") or 0, v["trial"]))


def confirmations(study: optuna.Study) -> dict[str, dict]:
    """The study's confirmations by schedule signature."""
    attrs = study.user_attrs
    return {**attrs.get(CONFIRMATIONS, {}), **{k[len(CONFIRMATION):]: v for k, v in attrs.items() if k.startswith(CONFIRMATION)}}


def stop_record(study: optuna.Study) -> dict | None:
    """Why the search stopped (None: it goes on): its first accepted verification, else its cap."""
    attrs = study.user_attrs  # (one read of the storage)
    accepted = [v for v in _verifications(attrs) if v["accepted"]]
    if accepted:
        v = accepted[0]
        record = {"reason": "accepted", "trial": v["trial"], "formal": v["formal"]}
        if "decision" in v:  # a paired certificate: its bounds too
            record.update({k: v["decision"][k] for k in ("retained", "lo", "hi", "episodes")})
        return record
    legacy = attrs.get(STOP)
    return attrs.get(CAP_STOP) or (legacy if legacy and legacy["reason"] == "cap" else None)


def record_verification(study: optuna.Study, record: dict) -> None:
    study.set_user_attr(f"{VERIFICATION}{record['trial']}", record)


def decision_index(study: optuna.Study, trial_number: int, poll_s: float = 0.05, wait_s: float = 60.0) -> int:
    """The trial's place (1, 2, ...) among the study's paired decisions, distinct for every trial however many workers
    decide at once, and the same when the trial's decision is redone: Lamport's bakery over one ticket attribute per
    trial (no storage offers an atomic counter). A trial draws a ticket above every ticket it sees, then waits until no
    other trial is still drawing; the order (ticket, trial) is then fixed for every ticket below its own."""
    key, prefix = f"{TICKET}{trial_number}", len(TICKET)
    mine = study.user_attrs.get(key, {}).get("ticket")
    if mine is None:
        study.set_user_attr(key, {"choosing": True})
        drawn = [v["ticket"] for k, v in study.user_attrs.items() if k.startswith(TICKET) and "ticket" in v]
        mine = 1 + max(drawn, default=0)
        study.set_user_attr(key, {"ticket": mine})
    deadline = time.monotonic() + wait_s
    while True:
        attrs = study.user_attrs
        others = {int(k[prefix:]): v for k, v in attrs.items() if k.startswith(TICKET) and k != key}
        if not any(v.get("choosing") for v in others.values()) or time.monotonic() > deadline:
            break  # (past the deadline: a worker that died while drawing; its ticket never comes)
        time.sleep(poll_s)
    before = sum((v["ticket"], n) < (mine, trial_number) for n, v in others.items() if "ticket" in v)
    return len(attrs.get(VERIFICATIONS, [])) + before + 1  # (a study decided before the tickets: after its decisions)


class TargetEarlyStopping:
    """A trial marked ``VERIFY_KEY`` (a seed enqueued so, ``evo_opt.search.runner.enqueue_seeds``) is verified whatever its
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
        if signature not in confirmations(study):
            p = self.objective.protocol
            confirm = self.objective.confirm(schedule_of(trial))["mean_score"]
            pooled = confirmed_score(trial.value, confirm, p)
            record = {"trial": trial.number, "quick": trial.value, "confirm": confirm, "pooled": pooled}
            study.set_user_attr(f"{CONFIRMATION}{signature}", record)
            self.log(f"trial {trial.number}: quick {trial.value:.3f}, on {p.confirm_episodes} fresh episodes "
                     f"{confirm:.3f} -> {pooled:.3f} over both")
        return confirmations(study)[signature]["pooled"]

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
        """A trigger is decided unless an acceptance has stopped the search (a cap stop bounds the evaluations, not
        the decisions on schedules evaluated: one that ended as the cap was reached may be the one that holds)."""
        if not _accepted(study) and trial.state == TrialState.COMPLETE and self._triggers(study, trial, self.q_base(study)):
            self._verify(study, trial)
        if stop_record(study) is None and self.max_evaluations is not None:
            evaluated = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
            if evaluated >= self.max_evaluations:
                study.set_user_attr(CAP_STOP, {"reason": "cap", "evaluations": evaluated})
        if stop_record(study) is not None:
            _stop_this_worker(study)

    def reopen_if_cap_raised(self, study: optuna.Study) -> None:
        """A study stopped at its cap continues when it is resumed with a higher one."""
        stop = stop_record(study)
        if stop and stop["reason"] == "cap" and (self.max_evaluations is None or self.max_evaluations > stop["evaluations"]):
            self.log(f"cap raised from {stop['evaluations']} to {self.max_evaluations} evaluations: the search goes on")
            study.set_user_attr(CAP_STOP, None)  # user attributes cannot be deleted; None reads as "not stopped"
            if study.user_attrs.get(STOP) is not None:
                study.set_user_attr(STOP, None)

    def verify_pending(self, study: optuna.Study) -> None:
        """Verify completed triggers that have no finished verification (e.g. after a crash)."""
        q_base = self.q_base(study)
        done = {v["trial"] for v in verifications(study)}
        for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if _accepted(study):
                return
            if self._triggers(study, trial, q_base) and trial.number not in done:
                self._verify(study, trial)

    def _verify(self, study: optuna.Study, trial: FrozenTrial) -> None:
        q_base = study.user_attrs[Q_BASE]
        if any(v["signature"] == trial.user_attrs.get("signature") for v in verifications(study)):
            return
        why = f">= q_base {q_base:.3f}" if trial.value >= q_base else "(a seed schedule)"
        self.log(f"trial {trial.number}: quick {trial.value:.3f} {why} -> formal evaluation")
        schedule = schedule_of(trial)
        result = self.objective.formal(schedule, study)
        accepted = result["mean_score"] >= q_base - self.delta_acc
        confirmation = confirmations(study).get(trial.user_attrs["signature"])
        record = {"trial": trial.number, "signature": trial.user_attrs["signature"], "quick": trial.value,
                  **({"confirmed": confirmation["pooled"]} if confirmation else {}),
                  "formal": result["mean_score"], "q_base": q_base, "delta_acc": self.delta_acc, "accepted": accepted,
                  "evaluations_before": len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))}
        record_verification(study, record)  # an acceptance: __call__ then stops this worker, the others at their next trial
        self.log(f"trial {trial.number}: formal {result['mean_score']:.3f} vs target {q_base - self.delta_acc:.3f} -> "
                 f"{'ACCEPTED' if accepted else 'rejected'}")


def confirmed_score(quick, confirm, protocol):
    """The mean score over a schedule's quick and confirmation episodes (numbers or arrays)."""
    return (quick * protocol.quick_episodes + confirm * protocol.confirm_episodes) / (protocol.quick_episodes + protocol.confirm_episodes)


def best_confirmed(study: optuna.Study) -> FrozenTrial | None:
    """The trial whose schedule has the best confirmed score (None if none was confirmed)."""
    kept = confirmations(study)
    return study.trials[max(kept.values(), key=lambda c: c["pooled"])["trial"]] if kept else None


def _accepted(study: optuna.Study) -> bool:
    return (stop_record(study) or {}).get("reason") == "accepted"


def _stop_this_worker(study: optuna.Study) -> None:
    try:
        study.stop()
    except RuntimeError:  # called outside optimize() (e.g. directly): nothing to stop
        pass
