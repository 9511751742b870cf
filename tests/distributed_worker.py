"""A search worker for tests/test_distributed.py, run as a separate process.

Its objective is a cheap stand-in for rollouts (declared as such): the score of a k-of-n subset
is how many items of a hidden set it holds, after a short sleep standing in for episode time.

    python tests/distributed_worker.py STORAGE STUDY MODE   (MODE: search | fast-heartbeat | hang)
"""

import sys
import time
from pathlib import Path

import optuna

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evo_opt.search.storage import open_storage  # noqa: E402
from evo_opt.objectives.early_stopping import TargetEarlyStopping  # noqa: E402
from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler  # noqa: E402
from evo_opt.objectives.trial_schedule import SAMPLER_KEYS, proposed_items  # noqa: E402

N, K, REQUIRED, POPULATION, CAP = 60, 12, [0, 1, 2], 6, 30
GOOD = set(range(40, 49))


class NoFormal:
    """Stand-in for the formal evaluation: q_base is unreachable, so only the cap stops the search."""

    n_layers, n_steps = 1, N

    def formal(self, schedule, study=None):
        return {"mean_score": 1e9, "success_rate": 0.0, "n_episodes": 0, "seed_start": 0}

    def kept(self, kind, schedule, study):
        return 0


def stand_in_objective(trial) -> float:
    items = proposed_items(trial)
    trial.set_user_attr("signature", ",".join(map(str, items)))
    time.sleep(0.05)
    return float(len(GOOD & set(items)))


def main(storage_url: str, study_name: str, mode: str) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if mode in ("hang", "fast-heartbeat"):  # seconds, not minutes, so the test sees a dead worker quickly
        storage = optuna.storages.RDBStorage(
            storage_url, heartbeat_interval=1, grace_period=2,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1))
    else:
        storage = open_storage(storage_url)
    sampler = FixedCardinalityGASampler(n_items=N, k=K, required=REQUIRED, population_size=POPULATION, n_elites=2,
                                        **SAMPLER_KEYS)
    study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler)
    if mode == "hang":
        # takes its schedule, as the rollout objective does first, then is killed mid-trial by the test
        study.optimize(lambda t: proposed_items(t) and time.sleep(600) or 0.0, n_trials=1)
        return
    # NoFormal makes q_base unreachable, so the cap (a storage flag) is what stops every worker
    stopper = TargetEarlyStopping(NoFormal(), delta_acc=0.0, max_evaluations=CAP, log=lambda *_: None)
    study.optimize(stand_in_objective, callbacks=[stopper])  # no n_trials: only the stop flag ends it


if __name__ == "__main__":
    main(*sys.argv[1:4])
