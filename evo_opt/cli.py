"""What every command line of evo_opt checks before any work, and how it writes its results: argparse types
for counts, thread settings and output files (each failure one line naming the option and the value, exit 2),
and JSON written strictly (no NaN) and atomically, to a fallback file if the requested one cannot be written."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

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


def threads(text: str):
    """argparse type of ``--threads``: a positive integer or ``auto`` (evo_opt.workers.use_threads)."""
    return "auto" if text == "auto" else positive_int(text)


def output_file(text: str) -> Path:
    """argparse type: a file that can be written, checked before any work (its folder exists and is writable)."""
    path = Path(text)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise argparse.ArgumentTypeError(f"{text} cannot be written (permission denied)")
    return path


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


def strict(value):
    """``value`` with every non-finite float replaced by None: JSON that strict parsers read."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    return value


def write_json(path: Path, data, indent: int = 1) -> Path:
    """Write ``data`` as strict JSON to ``path`` atomically (a reader never sees half a file). If that fails, write
    it to a file in the temporary folder instead, say so in one line on stderr, and return where it went."""
    text = json.dumps(strict(data), indent=indent, allow_nan=False) + "\n"
    path = Path(path)
    try:
        with tempfile.NamedTemporaryFile("w", dir=path.parent or ".", prefix=f".{path.name}.", delete=False) as tmp:
            tmp.write(text)
        os.replace(tmp.name, path)
        return path
    except OSError as exc:
        fallback = Path(tempfile.gettempdir()) / f"{path.stem}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}{path.suffix or '.json'}"
        fallback.write_text(text)
        print(f"warning: cannot write {path} ({exc.strerror or exc}); the result is in {fallback}", file=sys.stderr)
        return fallback


class Parser(argparse.ArgumentParser):
    """argparse, with a bad option said in one line (``error: argument --episodes: ...``, exit 2), no usage dump."""

    def error(self, message: str):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)
