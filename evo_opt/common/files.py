"""How evo_opt writes its results: every output atomically (a reader never sees half a file), JSON strictly (no NaN),
to a fallback file in the temporary folder if the requested one cannot be written (a finished result is never lost)."""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path


def strict(value):
    """``value`` with every non-finite float replaced by None: JSON that strict parsers read."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    return value


def write_atomically(path: str | Path, write, fallback: bool = True) -> Path:
    """Write one output file through ``write(a path)``: into a temporary file beside ``path`` (with its suffix, which
    numpy, PIL and plotly read the format from), then moved into place, so a reader never sees half a file. If that
    fails (a full disk, a folder gone), write it to the temporary folder instead, say so in one line on stderr, and
    return where it went: a finished result is never lost (``fallback=False``: raise instead, for a file that is
    one of a set, such as a policy folder's)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
        return path
    except OSError as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        if not fallback:
            raise
        elsewhere = Path(tempfile.gettempdir()) / f"{path.stem}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}{path.suffix}"
        write(elsewhere)
        print(f"warning: cannot write {path} ({exc.strerror or exc}); the result is in {elsewhere}", file=sys.stderr)
        return elsewhere


def write_text(path: str | Path, text: str) -> Path:
    """``text`` written as by :func:`write_atomically`."""
    return write_atomically(path, lambda p: Path(p).write_text(text))


def write_json(path: str | Path, data, indent: int = 1) -> Path:
    """``data`` as strict JSON (no NaN), written as by :func:`write_atomically`."""
    return write_text(path, json.dumps(strict(data), indent=indent, allow_nan=False) + "\n")
