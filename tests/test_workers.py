"""Worker bookkeeping: who evaluates a trial and whether it lives, the threads default, results written safely."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from evo_opt.cli import write_json
from evo_opt.workers import cores, sharing_processes, this_process, use_threads, worker_alive


def test_a_worker_is_alive_while_its_process_runs():
    assert worker_alive(this_process()) is True
    proc = subprocess.run([sys.executable, "-c", "from evo_opt.workers import this_process; print(this_process())"],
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

    from evo_opt.storage import open_storage

    real = builtins.__import__

    def no_psycopg(name, *args, **kwargs):
        if name.split(".")[0] == "psycopg":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_psycopg)
    with pytest.raises(ValueError, match=r"pip install 'evo_opt\[postgres\]'\)$"):
        open_storage("postgresql://postgres@127.0.0.1:1/none")
