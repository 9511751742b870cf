"""Several worker processes on one study in a real database server: PostgreSQL (127.0.0.1:5432)
and MySQL/MariaDB (127.0.0.1:3306), database ``test`` on each.

Each server's tests skip with a reason where it does not answer, unless EVO_REQUIRE_POSTGRES=1 /
EVO_REQUIRE_MYSQL=1 (both set by .ci/run), which turn the skip into a failure. The objective is a
declared stand-in (tests/distributed_worker.py).
"""

import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from evo_opt.objectives.early_stopping import stop_record
from evo_opt.objectives.trial_schedule import ITEMS_KEY
from conftest import SERVERS, SHORT_EPISODES, server_url

WORKER = str(Path(__file__).with_name("distributed_worker.py"))
GEN_KEY = "FixedCardinalityGASampler:generation"


@pytest.fixture(scope="module", params=sorted(SERVERS))
def db_url(request):
    return server_url(request.param)


@pytest.fixture
def study_name(db_url):
    name = f"test-{uuid.uuid4().hex[:10]}"
    optuna.create_study(study_name=name, storage=db_url, direction="maximize")  # created once, before workers
    yield name
    optuna.delete_study(study_name=name, storage=db_url)


def test_three_workers_share_one_study(db_url, study_name):
    procs = [subprocess.Popen([sys.executable, WORKER, db_url, study_name, "search"]) for _ in range(3)]
    assert [p.wait(timeout=600) for p in procs] == [0, 0, 0]  # every worker stopped by the storage flag
    study = optuna.load_study(study_name=study_name, storage=db_url)
    assert stop_record(study)["reason"] == "cap"
    done = study.get_trials(states=(TrialState.COMPLETE,))
    assert 30 <= len(done) <= 30 + 2  # at most the other workers' in-flight trials finish after the cap
    signatures = [t.user_attrs["signature"] for t in done]
    assert len(set(signatures)) == len(signatures)  # no schedule evaluated twice
    assert all(len(t.user_attrs[ITEMS_KEY]) == 12 for t in done)
    generations = [t.system_attrs[GEN_KEY] for t in done]
    last = max(generations)
    assert last >= 3
    assert all(generations.count(g) >= 6 for g in range(last))  # every finished generation has its population


def until(condition, what: str, timeout: float = 60.0, poll_s: float = 0.1) -> None:
    """Wait, polling, until ``condition()`` holds; fail naming ``what`` after ``timeout`` s (no fixed sleeps)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"no {what} in {timeout:.0f} s"
        time.sleep(poll_s)


def has_beaten(storage: optuna.storages.RDBStorage, trial_id: int) -> bool:
    from optuna.storages._rdb import models

    with storage.scoped_session() as session:
        return session.query(models.TrialHeartbeatModel).filter_by(trial_id=trial_id).count() > 0


def test_killed_worker_trial_is_retried(db_url, study_name):
    hung = subprocess.Popen([sys.executable, WORKER, db_url, study_name, "hang"])
    deadline = time.time() + 120
    polled = optuna.storages.RDBStorage(db_url)  # one for every poll: each new one holds a connection until collected
    while time.time() < deadline:
        running = optuna.load_study(study_name=study_name, storage=polled).get_trials(states=(TrialState.RUNNING,))
        if running and ITEMS_KEY in running[0].user_attrs:  # the sampler has written its schedule
            break
        time.sleep(0.2)
    assert running, "the worker never started its trial"
    victim = running[0]
    beating = optuna.storages.RDBStorage(db_url, heartbeat_interval=1, grace_period=2)  # the worker's own settings
    until(lambda: beating.get_trial(victim._trial_id).state == TrialState.RUNNING and has_beaten(beating, victim._trial_id),
          "the worker's first heartbeat")
    hung.send_signal(signal.SIGKILL)
    hung.wait()
    study_id = beating.get_study_id_from_name(study_name)
    until(lambda: victim._trial_id in beating._get_stale_trial_ids(study_id), "its trial going stale")
    survivor = subprocess.run([sys.executable, WORKER, db_url, study_name, "fast-heartbeat"], timeout=600)
    assert survivor.returncode == 0
    study = optuna.load_study(study_name=study_name, storage=db_url)
    trials = study.get_trials()
    victim = trials[victim.number]
    assert victim.state == TrialState.FAIL
    retried = [t for t in trials if t.system_attrs.get("failed_trial") == victim.number]
    assert len(retried) == 1 and retried[0].state == TrialState.COMPLETE
    assert retried[0].user_attrs[ITEMS_KEY] == victim.user_attrs[ITEMS_KEY]  # the same schedule, evaluated once
    done = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(done) >= 30 and len({t.user_attrs["signature"] for t in done}) == len(done)


@pytest.mark.parametrize("storage_kind", ["sqlite", "journal", "postgresql", "mysql"])
def test_four_workers_started_together_on_a_new_study(tmp_path, tiny_checkpoint, storage_kind):
    """Four `python -m evo_opt.run` started in the same second on a study nobody created (for the servers, in a
    new database without Optuna's tables): all four join it and evaluate trials, no schedule twice."""
    from conftest import fresh_database

    from evo_opt.search.storage import open_storage

    drop = lambda: None  # noqa: E731
    if storage_kind == "sqlite":
        storage = f"sqlite:///{tmp_path}/study.db"
    elif storage_kind == "journal":
        storage = f"journal:{tmp_path}/study.log"
    else:
        storage, drop = fresh_database(storage_kind)
    args = [sys.executable, "-m", "evo_opt.run", "study=pusht_m8", "sampler=random", "acceptance=paper", f"runs_dir={tmp_path}",
            f"study.checkpoint={tiny_checkpoint}", f"storage={storage}", "study.refreshes_per_unit=2",
            "study.max_evaluations=40", "study.protocol.quick_episodes=2", "study.protocol.formal_episodes=1",
            "study.delta_acc=-1", "final_eval=false", "threads=1", SHORT_EPISODES]
    try:
        procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(4)]
        outputs = [p.communicate(timeout=600)[0] for p in procs]
        assert [p.returncode for p in procs] == [0] * 4, "\n".join(o[-1500:] for o in outputs)
        study = optuna.load_study(study_name="pusht_m8-random", storage=open_storage(storage))
        done = study.get_trials(states=(TrialState.COMPLETE,))
        assert len({t.user_attrs["signature"] for t in done}) == len(done) >= 40  # no schedule evaluated twice
        workers = {t.user_attrs["worker"] for t in done}
        assert len(workers) == 4  # each of the four evaluated trials
        assert not study.get_trials(states=(TrialState.RUNNING,))
    finally:
        drop()


def test_a_waiting_trial_on_sqlite_is_claimed_by_one_worker_only(tmp_path, monkeypatch):
    """Two workers (each its own connection) pop the same enqueued trial at once: without the claim lock both
    read it WAITING and both run it (optuna/optuna#4002); the read is slowed so that their reads overlap."""
    import threading

    from optuna.storages._rdb import models

    from evo_opt.search.storage import open_storage

    url = f"sqlite:///{tmp_path}/study.db"
    study = optuna.create_study(storage=open_storage(url))
    study.enqueue_trial({"x": 1.0})
    [waiting] = study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
    read = models.TrialModel.find_or_raise_by_id
    monkeypatch.setattr(models.TrialModel, "find_or_raise_by_id",
                        staticmethod(lambda *a, **k: (read(*a, **k), time.sleep(0.5))[0]))
    workers = [open_storage(url) for _ in range(2)]
    claimed = []
    threads = [threading.Thread(target=lambda s=s: claimed.append(s.set_trial_state_values(waiting._trial_id, TrialState.RUNNING)))
               for s in workers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(claimed) == [False, True]
