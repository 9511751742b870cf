"""Decisions that concurrent workers race to: several processes, each on its own connection, act on one study in
the same instant, many rounds over; each test checks what every round must end with, on SQLite and on the servers."""

import multiprocessing
import uuid
from collections import Counter

import optuna
import pytest
from optuna.trial import TrialState

from conftest import fresh_database
from race_worker import claim_rounds, decision_rounds, retry_claim_rounds

WORKERS, ROUNDS = 4, 16


@pytest.fixture(params=["sqlite", "postgresql", "mysql"])
def storage_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path}/study.db"
        return
    url, drop = fresh_database(request.param)
    yield url
    drop()


def race(target, storage_url: str, study_name: str) -> None:
    """Runs ``target(storage_url, study_name, ROUNDS, barrier, seed)`` in WORKERS processes started together."""
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(WORKERS)
    procs = [context.Process(target=target, args=(storage_url, study_name, ROUNDS, barrier, seed))
             for seed in range(WORKERS)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=300)
    assert [p.exitcode for p in procs] == [0] * WORKERS


def test_of_workers_that_evaluated_one_schedule_at_once_exactly_one_counts(storage_url):
    """Every round four workers evaluate one schedule at the same moment: exactly one trial of it completes, the
    others are pruned as its duplicates, and none waits for ever."""
    from evo_opt.search.storage import open_storage

    name = f"race-{uuid.uuid4().hex[:8]}"
    optuna.create_study(study_name=name, storage=open_storage(storage_url))
    race(claim_rounds, storage_url, name)
    trials = optuna.load_study(study_name=name, storage=open_storage(storage_url)).get_trials()
    assert len(trials) == WORKERS * ROUNDS
    complete = Counter(t.user_attrs["signature"] for t in trials if t.state == TrialState.COMPLETE)
    assert complete == Counter({f"s{r}": 1 for r in range(ROUNDS)})
    assert all(t.state == TrialState.PRUNED for t in trials if t.state != TrialState.COMPLETE)


def test_decisions_made_at_once_are_all_kept_and_an_acceptance_outlives_a_cap_stop(storage_url):
    """Every round four workers' triggers are confirmed and verified at the same moment, while the cap is reached:
    every confirmation and verification is kept, no worker fails reading its own back, each drew a distinct decision
    index (1 to 4), and the stop is worker 0's acceptance though the others wrote the cap stop before it."""
    from evo_opt.objectives.early_stopping import Q_BASE, confirmations, stop_record, verifications
    from evo_opt.search.storage import open_storage

    name, storage = f"race-{uuid.uuid4().hex[:8]}", open_storage(storage_url)
    for r in range(ROUNDS):
        optuna.create_study(study_name=f"{name}-{r}", storage=storage, direction="maximize").set_user_attr(Q_BASE, 0.5)
    race(decision_rounds, storage_url, name)
    for r in range(ROUNDS):
        study = optuna.load_study(study_name=f"{name}-{r}", storage=storage)
        assert sorted(v["signature"] for v in verifications(study)) == [f"w{i}" for i in range(WORKERS)]
        assert sorted(confirmations(study)) == [f"w{i}" for i in range(WORKERS)]
        assert sorted(v for k, v in study.user_attrs.items() if k.startswith("drawn:")) == list(range(1, WORKERS + 1))
        [accepting] = [t.number for t in study.trials if t.user_attrs["signature"] == "w0"]
        assert stop_record(study) == {"reason": "accepted", "trial": accepting, "formal": 1.0}


def test_of_workers_that_find_one_interrupted_trial_at_once_exactly_one_queues_its_retry(storage_url):
    """Every round four workers claim the retry of one interrupted trial at the same moment: exactly one wins."""
    from evo_opt.search.storage import open_storage

    name = f"race-{uuid.uuid4().hex[:8]}"
    optuna.create_study(study_name=name, storage=open_storage(storage_url))
    race(retry_claim_rounds, storage_url, name)
    attrs = optuna.load_study(study_name=name, storage=open_storage(storage_url)).user_attrs
    assert [sum(attrs[f"won:{r}:{w}"] for w in range(WORKERS)) for r in range(ROUNDS)] == [1] * ROUNDS
