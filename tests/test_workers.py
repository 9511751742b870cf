"""Worker bookkeeping: who evaluates a trial and whether it lives, the threads default, results written safely."""

import json
import os
import signal
import subprocess
import sys
import time

import optuna
import pytest

from evo_opt.common.files import write_json
from evo_opt.common.workers import cores, sharing_processes, this_process, use_threads, worker_alive


def test_a_worker_is_alive_while_its_process_runs():
    assert worker_alive(this_process()) is True
    proc = subprocess.run([sys.executable, "-c", "from evo_opt.common.workers import this_process; print(this_process())"],
                          capture_output=True, text=True, check=True)
    assert worker_alive(proc.stdout.strip()) is False  # that process has ended (its pid may be reused: the start time differs)
    host, pid, started = this_process().rsplit(":", 2)
    assert worker_alive(f"{host}:{pid}:{int(started) + 1}") is False  # same pid, another process
    assert worker_alive(f"elsewhere.example:{pid}:{started}") is None  # another host's: its heartbeat tells


def eventually(condition, seconds: float = 5.0) -> bool:
    """``condition()`` within ``seconds`` (a signal's effect on a process state is not instantaneous)."""
    deadline = time.time() + seconds
    while not condition():
        if time.time() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_auto_threads_divide_the_cores_among_the_evo_opt_processes():
    import torch

    # stand-ins for two workers: processes whose command line runs an evo_opt module, as the CLIs' do
    sleepers = [subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "-m", "evo_opt.run"]) for _ in range(2)]
    mine = [p.pid for p in sleepers] + [os.getpid()]  # (this pytest process is not an evo_opt one)
    try:
        assert eventually(lambda: sharing_processes(mine) == 2)
        sleepers[1].send_signal(signal.SIGSTOP)  # a paused worker uses no core
        assert eventually(lambda: sharing_processes(mine) == 1)
        sleepers[1].send_signal(signal.SIGCONT)
        assert eventually(lambda: sharing_processes(mine) == 2)
        before = sharing_processes()
        previous = torch.get_num_threads()
        assert use_threads("auto") in {max(1, cores() // n) for n in (before - 1, before, before + 1) if n} \
            and use_threads("auto") == torch.get_num_threads()  # (other evo_opt processes may start or end meanwhile)
        assert use_threads(3) == 3 == torch.get_num_threads()
        torch.set_num_threads(previous)
    finally:
        for p in sleepers:
            p.kill()
            p.wait()


def test_results_are_strict_json_and_never_lost(tmp_path, capsys):
    path = write_json(tmp_path / "r.json", {"mean": float("nan"), "scores": [1.0, float("inf")]})
    assert path == tmp_path / "r.json" and json.loads(path.read_text()) == {"mean": None, "scores": [1.0, None]}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # written through a temporary file, none left
    (tmp_path / "gone").mkdir()
    target = tmp_path / "gone" / "r.json"
    (tmp_path / "gone").rmdir()  # the folder vanished during the evaluation
    fallback = write_json(target, {"mean": 0.5})
    assert fallback != target and json.loads(fallback.read_text()) == {"mean": 0.5}
    assert capsys.readouterr().err.strip() == f"warning: cannot write {target} (No such file or directory); the result is in {fallback}"
    fallback.unlink()


def test_a_storage_whose_driver_is_missing_names_the_extra(monkeypatch):
    """Stands in for a machine without the postgres extra: SQLAlchemy's import of psycopg fails."""
    import builtins

    from evo_opt.search.storage import open_storage

    real = builtins.__import__

    def no_psycopg(name, *args, **kwargs):
        if name.split(".")[0] == "psycopg":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_psycopg)
    with pytest.raises(ValueError, match=r"pip install 'evo_opt\[postgres\]'\)$"):
        open_storage("postgresql://postgres@127.0.0.1:1/none")


def test_shared_evaluations_are_taken_only_from_a_study_of_the_same_weights_task_protocol_and_acceptance(tmp_path):
    """q_base, its evaluation and the uncached final come from another study of the storage only where all four
    match; the prior only where the weights, task, lattice and prior settings do. A study of other weights, another
    task, protocol or acceptance keeps its own (None: computed), never a silently wrong target."""
    import copy

    from evo_opt.search.redundancy import PRIOR_ATTR
    from evo_opt.search.storage import adopt_shared_evaluations, open_storage

    storage = open_storage(f"sqlite:///{tmp_path}/s.db")
    settings = {"weights_sha256": "a" * 64, "acceptance": {"name": "paired", "margin": 0.03},
                "study": {"task": "pusht", "ddim_steps": None, "lattice_solver": "ddim",
                          "protocol": {"quick_episodes": 20, "formal_episodes": 50, "noise": "episode"},
                          "prior": {"metric": "cosine", "episodes": 2}}}
    donor = optuna.create_study(study_name="donor", storage=storage)
    donor.set_user_attr("settings", settings)
    for name, value in (("q_base", 0.7), ("q_base_eval", {"mean_score": 0.7}), ("final_uncached", {"mean_score": 0.69})):
        donor.set_user_attr(name, value)
    storage.set_study_system_attr(donor._study_id, PRIOR_ATTR, {"metric": "cosine", "weights": [[1.0]]})

    def adopted(change) -> dict:
        mine = copy.deepcopy(settings)
        change(mine)
        study = optuna.create_study(study_name=f"s{len(optuna.get_all_study_names(storage))}", storage=storage)
        study.set_user_attr("settings", mine)
        adopt_shared_evaluations(study, storage, mine, log=lambda *_: None)
        attrs = storage.get_study_user_attrs(study._study_id)
        return {"q_base": attrs.get("q_base"), "q_base_eval": attrs.get("q_base_eval"), "final_uncached": attrs.get("final_uncached"),
                "prior": storage.get_study_system_attrs(study._study_id).get(PRIOR_ATTR)}

    shared = {"q_base": 0.7, "q_base_eval": {"mean_score": 0.7}, "final_uncached": {"mean_score": 0.69},
              "prior": {"metric": "cosine", "weights": [[1.0]]}}
    assert adopted(lambda s: None) == shared
    nothing = dict.fromkeys(shared)
    assert adopted(lambda s: s.update(weights_sha256="b" * 64)) == nothing
    assert adopted(lambda s: s["study"].update(task="lift")) == nothing
    assert adopted(lambda s: s["study"]["protocol"].update(quick_episodes=30)) == {**nothing, "prior": shared["prior"]}
    assert adopted(lambda s: s["acceptance"].update(margin=0.05)) == {**nothing, "prior": shared["prior"]}
    assert adopted(lambda s: s["study"]["prior"].update(metric="mse")) == {**shared, "prior": None}
    assert adopted(lambda s: s["study"].update(ddim_steps=8)) == {**shared, "prior": None}


def test_two_workers_recovering_one_dead_trial_at_once_both_go_on_and_queue_it_once(tmp_path, monkeypatch):
    """Every worker looks for dead workers' trials after each of its own: of two that find the same one, the later
    one's write meets a finished trial. It must go on (32 workers on PostgreSQL: it was an UpdateFinishedTrialError
    that killed the worker, 2026-12-24, scripts/bench_workers.py) and the schedule be queued once. The interleaving
    is forced: worker B recovers the trial while worker A is checking that its process has ended."""
    import evo_opt.search.storage
    from evo_opt.objectives.rollout import INTERRUPTED_KEY, RETRY_OF_KEY, WORKER_KEY
    from evo_opt.policy.schedule import Schedule
    from evo_opt.search.storage import open_storage, recover_trials
    from evo_opt.objectives.trial_schedule import record_schedule

    url = f"sqlite:///{tmp_path}/s.db"
    a = optuna.create_study(study_name="s", storage=open_storage(url))
    b = optuna.load_study(study_name="s", storage=open_storage(url))
    dead = a.ask()
    record_schedule(dead, Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2))
    dead.set_user_attr(WORKER_KEY, "host:1:0")
    first = []

    def ended(worker):  # A's check; B recovers the trial in between, once
        if not first:
            first.append(worker)
            recover_trials(b, log=lambda *_: None)
        return False
    monkeypatch.setattr(evo_opt.search.storage, "worker_alive", ended)
    recover_trials(a, log=lambda *_: None)
    trials = a.get_trials()
    assert trials[0].state == optuna.trial.TrialState.FAIL and trials[0].user_attrs[INTERRUPTED_KEY]
    assert [t.user_attrs.get(RETRY_OF_KEY) for t in trials[1:]] == [0]  # one retry queued
