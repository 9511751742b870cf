"""Which process evaluates a trial, and whether it still runs: how a rerun or another worker tells a trial
left RUNNING by a killed process from one that is being evaluated."""

from __future__ import annotations

import os
import socket
from pathlib import Path


def this_process() -> str:
    """``host:pid:start``: who evaluates a trial (its ``worker`` attribute); the start time tells a reused pid apart."""
    return f"{socket.gethostname()}:{os.getpid()}:{_started(os.getpid())}"


def _stat(proc: Path) -> list[str]:
    """The fields of ``/proc/<pid>/stat`` after the command name (field 3, the state, first); OSError if gone."""
    return (proc / "stat").read_text().rsplit(")", 1)[1].split()


def _started(pid: int) -> str | None:
    try:  # Linux: the process's start time in clock ticks since boot, field 22 of /proc/<pid>/stat
        return _stat(Path(f"/proc/{pid}"))[19]
    except (OSError, IndexError):
        return None


def worker_alive(worker: str) -> bool | None:
    """Whether the process named by ``this_process()`` still runs; None for another host's (its heartbeat tells)."""
    host, pid, started = worker.rsplit(":", 2)
    if host != socket.gethostname():
        return None
    if Path("/proc").is_dir():
        return _started(int(pid)) == started
    try:
        os.kill(int(pid), 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def sharing_processes(pids=None) -> int:
    """How many ``python -m evo_opt.<entry point>`` processes run on this machine (among ``pids``, default all),
    this one included (at least 1; stopped and zombie processes use no core and are not counted)."""
    count = 0
    for proc in Path("/proc").glob("[0-9]*") if pids is None else (Path(f"/proc/{pid}") for pid in pids):
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            state = _stat(proc)[0]
        except (OSError, IndexError):  # ended meanwhile
            continue
        count += state not in ("T", "t", "Z") and any(a == b"-m" and b.startswith(b"evo_opt.") for a, b in zip(argv, argv[1:]))
    return max(count, 1)


def cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def use_threads(setting) -> int:
    """Set torch's intra-op threads: ``setting`` threads, or for ``"auto"`` this machine's cores divided by the
    evo_opt processes sharing them (torch's default, one thread per core in every process, oversubscribes the
    cores as soon as two run: each then runs several times slower). Returns the number set."""
    import torch

    n = max(1, cores() // sharing_processes()) if setting == "auto" else setting
    if n != torch.get_num_threads():
        torch.set_num_threads(n)
    return n


def threads_setting(value, option: str = "threads"):
    """``value`` as a threads setting, ``"auto"`` or a positive integer; ValueError (one line) otherwise."""
    if value == "auto" or (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
        return value
    raise ValueError(f"{option}={value!r}: expected a positive integer or auto")
