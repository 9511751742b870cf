"""A search's run folder (``runs/<study>/``): its ``run.json`` says where the study lives (storage URL, study name),
which preset and weights it searches, so every reader opens the study from it instead of guessing."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import optuna

from evo_opt.cli import write_json

RUN_RECORD = "run.json"


def default_storage(folder: str | Path) -> str:
    """The storage URL of a folder's study when none is given: a SQLite file in the folder."""
    return f"sqlite:///{Path(folder) / 'study.db'}"


def write_run_record(run_dir: Path, *, study: str, storage: str, preset: str, sampler: str, checkpoint: str,
                     weights_sha256: str, command: str) -> Path:
    return write_json(Path(run_dir) / RUN_RECORD, {"study": study, "storage": storage, "preset": preset, "sampler": sampler,
                                                   "checkpoint": checkpoint, "weights_sha256": weights_sha256,
                                                   "command": command})


def this_command() -> str:
    """This process's command line as typed (``python -m evo_opt.run ...`` for a module run with -m)."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    return shlex.join(["python", "-m", spec.name, *sys.argv[1:]] if spec else sys.argv)


def run_record(run_dir: str | Path) -> dict:
    """The folder's run.json; for a folder written before run.json existed, its default SQLite study (named after
    ``summary.json``'s study, else the folder)."""
    run_dir = Path(run_dir)
    path = run_dir / RUN_RECORD
    if path.is_file():
        return json.loads(path.read_text())
    summary = run_dir / "summary.json"
    name = json.loads(summary.read_text())["study"] if summary.is_file() else run_dir.name
    if not (run_dir / "study.db").is_file():
        raise ValueError(f"{run_dir} is not a run folder of python -m evo_opt.run (no {RUN_RECORD}, no study.db)")
    return {"study": name, "storage": default_storage(run_dir)}


def load_run_study(run_dir: str | Path, **kwargs) -> optuna.Study:
    record = run_record(run_dir)
    return optuna.load_study(study_name=record["study"], storage=record["storage"], **kwargs)
