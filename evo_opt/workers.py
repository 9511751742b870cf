"""Which process evaluates a trial, and whether it still runs: how a rerun or another worker tells a trial
left RUNNING by a killed process from one that is being evaluated."""

from __future__ import annotations

import os
import socket
from pathlib import Path


def this_process() -> str:
    """``host:pid:start``: who evaluates a trial (its ``worker`` attribute); the start time tells a reused pid apart."""
    return f"{socket.gethostname()}:{os.getpid()}:{_started(os.getpid())}"


def _started(pid: int) -> str | None:
    try:  # Linux: the process's start time in clock ticks since boot, field 22 of /proc/<pid>/stat
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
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
