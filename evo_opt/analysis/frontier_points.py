"""The points of a frontier: each evaluated once and kept in the storage (user attributes of the frontier study),
and those of an earlier ``frontier.json`` taken over, so a frontier goes on from another machine's results."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import optuna
from omegaconf import OmegaConf

from evo_opt.analysis.frontier_outputs import FORMAT, fmt


class Points:
    """The frontier's points, each evaluated once and kept in the storage (user attributes of the frontier study)."""

    def __init__(self, study: optuna.Study, target: float, command: str, log=print, report_only: bool = False):
        self.study, self.target, self.command, self.log, self.report_only = study, target, command, log, report_only

    def __contains__(self, key: str) -> bool:
        return self.study.user_attrs.get(_attr(key)) is not None  # None: reopened

    def reopen(self, key: str) -> None:
        """Forget the point ``key``, so that the next call makes it again (a capped rung whose search goes on under
        a raised cap). Optuna keeps user attributes for good, so it is set to None, which also keeps an earlier
        frontier's copy of the point from being adopted in its place."""
        self.study.set_user_attr(_attr(key), None)

    def amend(self, record: dict) -> dict:
        """Store ``record`` in place of its point (the same evaluation, more said about it)."""
        self.study.set_user_attr(_attr(record["key"]), record)
        return record

    def __call__(self, key: str, make) -> dict | None:
        """The stored point, else ``make()`` evaluated and stored (``None`` if only reporting)."""
        if key not in self and self.report_only:
            return None
        if key not in self:
            record = make()
            record.setdefault("accepted", record["formal"] is not None and record["formal"] >= self.target)
            record |= {"command": self.command, "date": datetime.date.today().isoformat()}  # who evaluated it, when
            self.amend(record)
            self.log(f"{key}: formal {fmt(record['formal'])} at {record['gflops']:.4f} GFLOP -> "
                     f"{'accepted' if record['accepted'] else 'not accepted'}")
        return self.study.user_attrs[_attr(key)]


def _attr(key: str) -> str:
    """The frontier study's user attribute that holds the point ``key``."""
    return f"point:{key}"


def earlier_frontier(path: str, cfg, weights_sha256: str) -> dict:
    """An earlier ``frontier.json`` (e.g. the committed ``docs/results/<policy>_frontier/frontier.json``)
    checked to be of the same weights, task, protocol and delta_acc; ValueError (one line) otherwise."""
    try:
        earlier = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"frontier.resume_from={path}: {error}") from None
    if not isinstance(earlier, dict) or earlier.get("format") != FORMAT:
        raise ValueError(f"frontier.resume_from={path}: not a {FORMAT} file")
    mine = {"weights_sha256": weights_sha256, "task": cfg.study.task,
            "protocol": OmegaConf.to_container(cfg.study.protocol), "delta_acc": cfg.study.delta_acc}
    theirs = {**earlier, "protocol": {"noise": "batch", **(earlier.get("protocol") or {})}}  # before 2026-12-24: batch noise
    other = [name for name, value in mine.items() if theirs.get(name) != value]
    if other:
        raise ValueError(f"frontier.resume_from={path} was made with other {', '.join(other)}; it cannot be continued here")
    return earlier


def adopt_frontier(study: optuna.Study, earlier: dict, path: str, log=print) -> None:
    """The points, q_base and uncached final of an earlier frontier, so it goes on from another machine's
    results without evaluating them again. A point already in the storage is kept; each adopted one keeps
    the command and date that evaluated it."""
    attrs, adopted = study.user_attrs, []
    for name, value in (("q_base", earlier["q_base"]), ("q_base_eval", earlier.get("q_base_eval")),
                        ("final_uncached", earlier["full"].get("final"))):
        if name not in attrs and value is not None:
            study.set_user_attr(name, value)
            adopted.append(name)
    for p in earlier["points"]:
        if _attr(p["key"]) not in attrs:
            study.set_user_attr(_attr(p["key"]), p | {"adopted_from": str(path)})
            adopted.append(p["key"])
    log(f"adopted from {path}: {', '.join(adopted) or 'nothing (all already here)'}")


SEARCHES_FILE = "searches.journal"  # beside frontier.json: the ladder's rung searches that can go on


def export_searches(storage, names: list[str], path: Path) -> list[str]:
    """Copy the rung searches ``names`` (their trials and attributes; unfinished, or stopped at their cap) into the
    journal file ``path`` (written afresh; removed when there are none), so ``resume_from`` on another machine goes on
    with them instead of starting again (a capped one under a raised cap). A trial still running here is copied as
    interrupted, so the resumed search evaluates it again."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.trial import TrialState

    # imported here: frontier_points loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import INTERRUPTED_KEY

    path.unlink(missing_ok=True)
    if not names:
        return []
    journal = JournalStorage(JournalFileBackend(str(path)))
    for name in names:
        optuna.copy_study(from_study_name=name, from_storage=storage, to_storage=journal)
        for t in optuna.load_study(study_name=name, storage=journal).get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            journal.set_trial_user_attr(t._trial_id, INTERRUPTED_KEY, True)
            journal.set_trial_state_values(t._trial_id, TrialState.FAIL)
    return names


def adopt_searches(storage, resume_from: str, log=print) -> None:
    """The rung searches exported beside an earlier ``frontier.json``, each copied into ``storage`` unless a study
    of its name is already there."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    path = Path(resume_from).with_name(SEARCHES_FILE)
    if not path.is_file():
        return
    journal = JournalStorage(JournalFileBackend(str(path)))
    here = set(optuna.get_all_study_names(storage))
    for name in optuna.get_all_study_names(journal):
        if name not in here:
            optuna.copy_study(from_study_name=name, from_storage=journal, to_storage=storage)
            n = len(optuna.load_study(study_name=name, storage=storage).trials)
            log(f"adopted from {path}: the search {name} ({n} trials), to go on with")
