"""A search's run folder (``runs/<study>/``): its ``run.json`` says where the study lives (storage URL, study name),
which preset and weights it searches, so every reader opens the study from it instead of guessing; its
``artifacts/`` holds the files uploaded as the study's artifacts; its open-loop bank, where a search prunes by it."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import optuna

from evo_opt.common.files import write_json
from evo_opt.search.storage import open_storage

RUN_RECORD = "run.json"


def default_storage(folder: str | Path) -> str:
    """The storage URL of a folder's study when none is given: a SQLite file in the folder, its path quoted (a ``?`` or
    ``#`` of a folder's name is part of the path, not the URL's query).

    >>> default_storage("runs/a?b")
    'sqlite:///runs/a%3Fb/study.db'
    """
    from sqlalchemy.engine import URL

    return URL.create("sqlite", database=str(Path(folder) / "study.db")).render_as_string()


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
    return optuna.load_study(study_name=record["study"], storage=open_storage(record["storage"]), **kwargs)


def upload_once(study: optuna.Study, folder: str | Path, paths) -> None:
    """Upload each file of ``paths`` as an artifact of ``study`` into ``folder/artifacts`` (``optuna-dashboard ...
    --artifact-dir <folder>/artifacts`` lists them), once per file name: a rerun rewrites the files, not the artifacts."""
    from optuna.artifacts import FileSystemArtifactStore, get_all_artifact_meta, upload_artifact

    (Path(folder) / "artifacts").mkdir(parents=True, exist_ok=True)
    store = FileSystemArtifactStore(str(Path(folder) / "artifacts"))
    uploaded = {meta.filename for meta in get_all_artifact_meta(study)}
    for path in paths:
        if Path(path).name not in uploaded:
            upload_artifact(artifact_store=store, file_path=str(path), study_or_trial=study)


def study_bank(policy, task, n_episodes: int, run_dir, study, log=print):
    """A search's open-loop bank (:class:`~evo_opt.search.fidelity.ObservationBank`): recorded once (``n_episodes``
    uncached rollouts from :data:`~evo_opt.search.fidelity.BANK_SEED_START`), kept in the run folder and uploaded as an
    artifact of the study; a resumed search reads it back."""
    # imported here: run_folder loads without torch, so the commands importing it start fast
    from evo_opt.search.fidelity import BANK_SEED_START, ObservationBank

    path = Path(run_dir) / f"openloop_bank_{n_episodes}.npz"
    if path.exists():
        return ObservationBank.from_npz(path)
    log(f"recording the open-loop bank: {n_episodes} uncached rollouts ...")
    bank = ObservationBank.record(policy, task, n_episodes, BANK_SEED_START)
    bank.to_npz(path)
    upload_once(study, run_dir, [path])
    return bank
