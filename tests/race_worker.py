"""Workers for the race tests (tests/test_races.py), each a separate process on its own storage connection.

Every round, all workers pass a barrier together and then act on one study with short random delays in between,
so their reads and writes interleave differently from round to round. What they stand for is named per function."""

import random
import time

import optuna
from optuna.trial import TrialState

from evo_opt.objectives.rollout import claimed_by_other
from evo_opt.search.storage import open_storage


def claim_rounds(storage_url: str, study_name: str, rounds: int, barrier, seed: int) -> None:
    """Each round, every worker evaluates the same schedule (signature ``s{round}``), as workers that drew it at the
    same moment do; the delays stand for sampling and for the rollouts. Only ``claimed_by_other`` decides."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    rng = random.Random(seed)
    study = optuna.load_study(study_name=study_name, storage=open_storage(storage_url))
    for r in range(rounds):
        trial = study.ask()
        barrier.wait()
        time.sleep(rng.uniform(0, 0.03))
        trial.set_user_attr("signature", f"s{r}")
        time.sleep(rng.uniform(0, 0.03))
        duplicate = claimed_by_other(trial, f"s{r}", poll_s=0.005)
        if duplicate is None:
            study.tell(trial, 0.0)
        else:
            study.tell(trial, state=TrialState.PRUNED)


class StandInFormal:
    """Stands for the rollouts of a confirmation and a formal evaluation: a short random sleep each (the episodes'
    time), then a fixed score: worker 0's schedule holds the target, the others' do not. The formal evaluations start
    together (``barrier``), so every worker is deciding before any decision is recorded."""

    class protocol:
        quick_episodes, confirm_episodes, confirm_top = 2, 2, 1

    def __init__(self, holds: bool, rng: random.Random, barrier):
        self.holds, self.rng, self.barrier = holds, rng, barrier

    def confirm(self, schedule):
        time.sleep(self.rng.uniform(0, 0.02))
        return {"mean_score": 1.0}

    def formal(self, schedule, study=None):
        self.barrier.wait()
        time.sleep(self.rng.uniform(0.02, 0.05) if self.holds else self.rng.uniform(0, 0.02))  # the others' cap first
        return {"mean_score": 1.0 if self.holds else 0.0}


def decision_rounds(storage_url: str, study_name: str, rounds: int, barrier, seed: int) -> None:
    """Each round (its own study ``{study_name}-{round}``, q_base 0.5), every worker completes a trial whose quick
    score triggers, then at once draws a paired decision index, and its early-stopping callback (the project's, cap =
    the worker count) confirms and verifies it: worker 0's formal holds the target and ends last, after the others have
    reached the cap. Each worker's decision index is kept as the study attribute ``drawn:<trial>``."""
    from evo_opt.objectives.early_stopping import TargetEarlyStopping, decision_index
    from evo_opt.policy.schedule import Schedule
    from evo_opt.objectives.trial_schedule import record_schedule

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    rng = random.Random(seed)
    storage = open_storage(storage_url)
    for r in range(rounds):
        study = optuna.load_study(study_name=f"{study_name}-{r}", storage=storage)
        stopper = TargetEarlyStopping(StandInFormal(seed == 0, rng, barrier), delta_acc=0.0, max_evaluations=barrier.parties,
                                      log=lambda *_: None)
        trial = study.ask()
        record_schedule(trial, Schedule.together([0, seed + 1], n_layers=2, n_steps=10))
        trial.set_user_attr("signature", f"w{seed}")
        study.tell(trial, 1.0)
        barrier.wait()
        time.sleep(rng.uniform(0, 0.01))
        study.set_user_attr(f"drawn:{trial.number}", decision_index(study, trial.number, poll_s=0.005))
        stopper(study, study.trials[trial.number])


def retry_claim_rounds(storage_url: str, study_name: str, rounds: int, barrier, seed: int) -> None:
    """Each round every worker finds the same interrupted trial (number ``round``) at once and claims its retry, as the
    workers that recover one dead worker's trial do; each one's answer is kept as ``won:<round>:<worker>``."""
    from evo_opt.search.storage import _claim_retry

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    rng = random.Random(seed)
    study = optuna.load_study(study_name=study_name, storage=open_storage(storage_url))
    for r in range(rounds):
        barrier.wait()
        time.sleep(rng.uniform(0, 0.05))
        study.set_user_attr(f"won:{r}:{seed}", _claim_retry(study, r, settle_s=0.3))
