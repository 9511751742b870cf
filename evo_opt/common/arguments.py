"""What every command line of evo_opt checks before any work: argparse types for counts, thread settings and output
files, each failure one line naming the option and the value (exit 2). How results are written: evo_opt.common.files."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from evo_opt.common.typed import MAX_EPISODES  # the one bound on episode counts, the Hydra settings' too

# --max-episode-steps of the commands that play episodes (evaluate, report)
MAX_EPISODE_STEPS_HELP = "end each episode after this many steps (default: the task's limit, e.g. 300 on Push-T)"


def _integer_at_least(text: str, low: int, expected: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _integer_at_least(text, 1, "a positive integer")


def count(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _integer_at_least(text, 0, "an integer >= 0")


def episodes(text: str) -> int:
    """argparse type of an episode count: 1 to MAX_EPISODES."""
    value = positive_int(text)
    if value > MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_EPISODES} episodes, got {value}")
    return value


def threads(text: str):
    """argparse type of ``--threads``: a positive integer or ``auto`` (evo_opt.common.workers.use_threads)."""
    return "auto" if text == "auto" else positive_int(text)


def device(text: str) -> str:
    """argparse type of ``--device``: a torch device this machine has (``cpu``, ``cuda``, ``cuda:1``, ``mps``)."""
    import torch

    try:
        parsed = torch.device(text)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"expected a torch device such as cpu or cuda, got {text!r}") from None
    if parsed.type == "cuda" and (not torch.cuda.is_available() or (parsed.index or 0) >= torch.cuda.device_count()):
        raise argparse.ArgumentTypeError(f"{text}: no such CUDA device here ({torch.cuda.device_count()} visible to torch)")
    if parsed.type == "mps" and not torch.backends.mps.is_available():
        raise argparse.ArgumentTypeError(f"{text}: MPS is not available here")
    return text


def output_file(text: str) -> Path:
    """argparse type: a file that can be written, checked before any work (its folder exists and is writable)."""
    path = Path(text)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"folder {folder} does not exist")
    return _writable_file(path, folder)


def output_file_in_new_folder(text: str) -> Path:
    """argparse type: a file that can be written, its folder made when it is (the nearest existing one writable)."""
    path = Path(text)
    return _writable_file(path, _nearest_folder(path.absolute().parents))


def folder_to_make(text: str) -> Path:
    """argparse type: a folder to write into, made with its parents where missing (the nearest existing one must be a
    writable folder), checked before any work."""
    path = Path(text)
    existing = _nearest_folder((path.absolute(), *path.absolute().parents))
    _check_writable(existing, existing)
    return path


def _nearest_folder(candidates) -> Path:
    """The first of ``candidates`` (a path and its parents) that exists, which must be a folder."""
    existing = next((p for p in candidates if p.exists()), Path("/"))
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"{existing} is a file, not a folder")
    return existing


def _writable_file(path: Path, folder: Path) -> Path:
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder, not a file")
    if path.exists() and not path.is_file():
        raise argparse.ArgumentTypeError(f"{path} is not a regular file")  # e.g. /dev/full: it would be replaced
    _check_writable(folder, path, *([path] if path.exists() else []))
    return path


def _check_writable(folder: Path, shown: Path, *existing: Path) -> None:
    """``folder`` (and the ``existing`` files) writable, else one line naming ``shown`` and why: os.access also says
    no for a read-only filesystem, root or not."""
    if not all(os.access(p, os.W_OK) for p in (folder, *existing)):
        why = "read-only filesystem" if os.statvfs(folder).f_flag & os.ST_RDONLY else "permission denied"
        raise argparse.ArgumentTypeError(f"{shown} cannot be written ({why})")


def output_folder(text: str) -> Path:
    """argparse type: a folder to write into (made if missing), checked before any work (its parent exists, writable)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    existing = path if path.is_dir() else path.parent if str(path.parent) else Path(".")
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"folder {existing} does not exist")
    if not os.access(existing, os.W_OK):
        raise argparse.ArgumentTypeError(f"{existing} cannot be written (permission denied)")
    return path


class Parser(argparse.ArgumentParser):
    """argparse, with a bad option said in one line (``error: argument --episodes: ...``, exit 2), no usage dump."""

    def error(self, message: str):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)
