"""Where studies live, and what a storage holds beyond one study: opening it (schema-creation races, one-line
errors), trials left by dead workers (failed and their schedules enqueued again), evaluations of the uncached
policy shared by the studies of one storage, and the settings a study may be resumed with."""

from __future__ import annotations

import datetime
import random
import re
import time

import optuna
from optuna.trial import TrialState

from evo_opt.common.workers import this_process, worker_alive
from evo_opt.objectives.trial_schedule import ORIGIN_KEY, VERIFY_KEY, schedule_of, seed_attrs


def open_storage(url: str) -> optuna.storages.BaseStorage:
    """An RDB storage with heartbeats (a worker that dies mid-trial has its trial re-queued once),
    ``journal:<file>``: Optuna's journal file, for many processes on one machine (no heartbeat), or
    ``grpc://<host>:<port>``: Optuna's gRPC storage proxy in front of one (no heartbeat either; docs/search.md)."""
    import sqlalchemy.exc

    if url.startswith("grpc://"):
        return _grpc_proxy(url)
    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        try:
            return optuna.storages.JournalStorage(JournalFileBackend(url[len("journal:"):]))
        except OSError as exc:
            raise ValueError(f"cannot open storage {url!r}: {exc.strerror}") from None
    storage_class = SQLiteStorage if url.startswith("sqlite") else optuna.storages.RDBStorage
    for attempt in range(_SCHEMA_RACE_ATTEMPTS):
        try:
            return storage_class(
                url, heartbeat_interval=60, grace_period=180,
                heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1))
        except (sqlalchemy.exc.SQLAlchemyError, ImportError, ValueError) as exc:
            detail = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
            if attempt + 1 < _SCHEMA_RACE_ATTEMPTS and _SCHEMA_RACE.search(detail):
                time.sleep(random.uniform(0.1, 0.5))  # another process is creating the tables: they are there next time
                continue
            extra = _DRIVER_EXTRAS.get(url.split(":", 1)[0])
            if isinstance(exc, ImportError) and extra:
                detail += f" (the {extra} extra installs its driver: pip install 'evo_opt[{extra}]')"
            raise ValueError(f"cannot open storage {url!r}: {detail}") from None


def _grpc_proxy(url: str) -> optuna.storages.BaseStorage:
    host, _, port = url[len("grpc://"):].rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"cannot open storage {url!r}: expected grpc://<host>:<port>")
    try:
        proxy = optuna.storages.GrpcStorageProxy(host=host, port=int(port))
    except ImportError:
        raise ValueError(f"cannot open storage {url!r}: no grpcio here (the grpc extra installs it: "
                         "pip install 'evo_opt[grpc]')") from None
    try:
        proxy.wait_server_ready(timeout=30)
    except ConnectionError:
        raise ValueError(f"cannot open storage {url!r}: no gRPC storage proxy answers there in 30 s") from None
    return proxy


class SQLiteStorage(optuna.storages.RDBStorage):
    """Optuna's RDB storage on SQLite, where a waiting (enqueued) trial is claimed by one process only.

    SQLite reads outside a transaction, so two processes can both see a trial WAITING and both run it, and
    the second to finish fails with "Cannot tell a COMPLETE trial" (optuna/optuna#4002). Claims go through a
    lock file beside the database (SQLite's processes share one machine)."""

    def set_trial_state_values(self, trial_id, state, values=None) -> bool:
        from filelock import FileLock
        from sqlalchemy.engine import make_url

        database = make_url(self.url).database if state == TrialState.RUNNING else None
        if database in (None, "", ":memory:"):
            return super().set_trial_state_values(trial_id, state, values)
        with FileLock(f"{database}.claim.lock"):
            return super().set_trial_state_values(trial_id, state, values)


# what a database says when two processes create Optuna's tables at the same moment (SQLite, PostgreSQL, MySQL)
_SCHEMA_RACE = re.compile(r"already exists|unique constraint|duplicate (entry|key)", re.IGNORECASE)
_SCHEMA_RACE_ATTEMPTS = 20
# URL scheme -> the extra that installs its driver
_DRIVER_EXTRAS = {"postgresql": "postgres", "postgresql+psycopg": "postgres", "mysql+pymysql": "mysql"}


# a worker claims its trial (the objective's first step) within a sampler's draw of Optuna's ask; a trial unclaimed
# for longer was asked by a process that failed in its sampler or died first, and has no heartbeat to go stale
UNCLAIMED_AFTER_S = 120.0


def recover_trials(study: optuna.Study, log=print, unclaimed_after_s: float = UNCLAIMED_AFTER_S) -> None:
    """Fail every trial left RUNNING by a dead process of this host (killed, out of memory) or unclaimed by any
    worker for ``unclaimed_after_s``, then enqueue once more
    the schedule of every trial so failed or stopped by Ctrl-C that no later trial retries yet, so a resumed search
    loses no schedule and none stays RUNNING. (Another host's dead worker: Optuna's heartbeat fails its trial after
    the storage's grace period and enqueues it again.)"""
    # imported here: storage loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import INTERRUPTED_KEY, RETRY_OF_KEY, WORKER_KEY

    storage, now = study._storage, datetime.datetime.now()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = t.user_attrs.get(WORKER_KEY)
        try:  # another worker may fail it first: then it is done
            if worker is not None and worker_alive(worker) is False:
                storage.set_trial_user_attr(t._trial_id, INTERRUPTED_KEY, True)
                storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
                log(f"trial {t.number} was left running by a process that has ended ({worker})")
            elif worker is None and (now - t.datetime_start).total_seconds() > unclaimed_after_s:
                storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
                log(f"trial {t.number} was never evaluated (asked {t.datetime_start:%H:%M:%S}, never claimed by a worker)")
        except optuna.exceptions.UpdateFinishedTrialError:
            pass
    trials = study.get_trials(deepcopy=False)
    retried = {t.user_attrs.get(RETRY_OF_KEY) for t in trials}
    for t in trials:
        if t.state == TrialState.FAIL and t.user_attrs.get(INTERRUPTED_KEY) and t.number not in retried:
            schedule = schedule_of(t)
            if schedule is None:  # stopped before its schedule was drawn: nothing to evaluate again
                continue
            if not _claim_retry(study, t.number):
                continue  # another worker found it at the same moment and queues it
            origin = t.user_attrs.get(ORIGIN_KEY, f"trial {t.number}, interrupted")  # a seed stays a seed
            verify = {VERIFY_KEY: True} if t.user_attrs.get(VERIFY_KEY) else {}  # and one verified at once stays so
            study.enqueue_trial({}, user_attrs=seed_attrs(schedule, origin, **{RETRY_OF_KEY: t.number}, **verify))
            log(f"trial {t.number} was interrupted: its schedule is evaluated again")


RETRY_SETTLE_S = 1.0  # how long a claim to queue a retry waits for a rival claim written at the same moment


def _claim_retry(study: optuna.Study, number: int, settle_s: float = RETRY_SETTLE_S) -> bool:
    """Whether this process queues the retry of interrupted trial ``number``: of the workers that find it at the same
    moment (32 workers: up to 13 queued it, 2026-12-24), the one whose claim stands after ``settle_s``. A storage
    offers no compare-and-set, but the last claim written wins and every claim written within ``settle_s`` of another
    is read by it; a claim whose process has ended is taken over."""
    key, me = f"retry_claim:{number}", this_process()
    held = study.user_attrs.get(key)
    if held is not None and held != me and worker_alive(held) is not False:
        return False
    study.set_user_attr(key, me)
    time.sleep(settle_s)
    return study.user_attrs.get(key) == me


def wait_for_running(study: optuna.Study, log=print, poll_s: float = 5.0, unclaimed_after_s: float = UNCLAIMED_AFTER_S) -> None:
    """Before the report: wait while other workers still evaluate trials of the study (this host's: while their
    process lives; another host's: until the trial ends or its heartbeat goes stale), failing dead ones."""
    # imported here: storage loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import WORKER_KEY

    said = False
    while True:
        recover_trials(study, log, unclaimed_after_s)
        if isinstance(study._storage, optuna.storages.RDBStorage):
            optuna.storages.fail_stale_trials(study)
        running = [t for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
                   if t.user_attrs.get(WORKER_KEY) != this_process()]
        if not running:
            return
        if not said:
            log(f"waiting for {len(running)} trial(s) other workers are evaluating (trial(s) "
                f"{', '.join(str(t.number) for t in running)}) before the report ...")
            said = True
        time.sleep(poll_s)


# what a study computes of the uncached policy alone, keyed by what it depends on (paths in the settings):
# q_base and the uncached final are the policy as trained (its own sampler), the prior is of the lattice
UNCACHED_SETTINGS = (("weights_sha256",), ("study", "task"), ("study", "protocol"), ("acceptance",))
_PRIOR = (("weights_sha256",), ("study", "task"), ("study", "ddim_steps"), ("study", "lattice_solver"), ("study", "prior"))
SHARED_EVALUATIONS = {"q_base": UNCACHED_SETTINGS, "q_base_eval": UNCACHED_SETTINGS, "final_uncached": UNCACHED_SETTINGS, "prior": _PRIOR}


def adopt_shared_evaluations(study: optuna.Study, storage, settings: dict, log=print) -> None:
    """Copy q_base, the prior and the uncached final evaluation from another study in the same storage
    that computed them for the same weights, task and protocol (the prior: the same lattice and prior
    settings), so comparing samplers or descending a frontier ladder pays for them once."""
    # imported here: storage loads without torch, so the commands importing it start fast
    from evo_opt.search.redundancy import PRIOR_ATTR

    def stored(study_id: int, name: str):  # the prior is a system attribute, the rest user attributes
        if name == "prior":
            return storage.get_study_system_attrs(study_id).get(PRIOR_ATTR)
        return storage.get_study_user_attrs(study_id).get(name)

    missing = [name for name in SHARED_EVALUATIONS if stored(study._study_id, name) is None]
    if not missing:
        return
    for other in optuna.get_all_study_summaries(storage, include_best_trial=False):
        theirs = other.user_attrs.get("settings")
        if other.study_name == study.study_name or theirs is None:
            continue
        for name in list(missing):
            paths = SHARED_EVALUATIONS[name]
            value = stored(other._study_id, name)
            if value is not None and settings_key(settings_as_now(theirs), paths) == settings_key(settings, paths):
                if name == "prior":
                    storage.set_study_system_attr(study._study_id, PRIOR_ATTR, value)
                else:
                    study.set_user_attr(name, value)
                missing.remove(name)
                if name != "q_base_eval":
                    log(f"{name} taken from study {other.study_name} (same weights and protocol)")


def settings_key(settings: dict, paths) -> list:
    """The values of a study's settings at ``paths`` (tuples of keys; None where one is missing)."""
    values = []
    for path in paths:
        d = settings
        for part in path:
            d = d.get(part) if isinstance(d, dict) else None
        values.append(d)
    return values


def settings_as_now(stored: dict) -> dict:
    """Stored settings as this version names them: before the step-aligned operators became ``evo``'s default
    (2026-12-22), ``sampler=evo`` meant the paper's operators alone, today's ``evo_paper``; before 2026-12-24 there
    was one acceptance, today's ``acceptance=paper``, and a stock sampler named its Optuna class in ``algorithm``
    (today its ``build`` block, which no study stores)."""
    if "acceptance" not in stored:  # before 2026-12-24 every study used the paper's acceptance and its noise
        stored = {**stored, "acceptance": {"name": "paper"}}
        study = stored.get("study")
        if isinstance(study, dict) and isinstance(study.get("protocol"), dict) and "noise" not in study["protocol"]:
            stored["study"] = {**study, "protocol": {**study["protocol"], "noise": "batch"}}
    sampler = stored.get("sampler")
    if isinstance(sampler, dict) and "algorithm" in sampler:  # before 2026-12-24 the stock sampler's name; now its build
        stored = {**stored, "sampler": (sampler := {k: v for k, v in sampler.items() if k != "algorithm"})}
    if isinstance(sampler, dict) and sampler.get("name") == "evo" and "aligned_rate" not in sampler:
        stored = {**stored, "sampler": {**sampler, "name": "evo_paper", "aligned_rate": 0.0, "aligned_fraction": 0.0}}
    return stored


def _differences(then, now, prefix: str = "") -> list[str]:
    """The dotted keys at which two settings differ, each with its two values."""
    if isinstance(then, dict) and isinstance(now, dict):
        return [d for key in dict.fromkeys([*then, *now])
                for d in _differences(then.get(key, _ABSENT), now.get(key, _ABSENT), f"{prefix}{key}.")]
    return [] if then == now else [f"{prefix[:-1]}: {_short(then)} then, {_short(now)} now"]


def _short(value, width: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


class _Absent:
    def __repr__(self) -> str:
        return "absent"


_ABSENT = _Absent()


def check_resumable(stored: dict, settings: dict, where: str, checkpoint: str) -> None:
    """A resumed study must run with the settings and the policy weights it was created with; only its
    cap may change. ValueError (one line, naming up to three differences) otherwise."""
    stored = {"weights_sha256": settings["weights_sha256"], **settings_as_now(stored)}  # studies made before the digest was recorded
    settings = settings_as_now(settings)

    def without(d: dict, *keys: str) -> dict:
        return {**{k: v for k, v in d.items() if k not in keys},
                "study": {k: v for k, v in d["study"].items() if k != "max_evaluations"}}

    if without(stored) == without(settings):
        return
    if without(stored, "weights_sha256") == without(settings, "weights_sha256"):
        raise ValueError(f"{where} was created with other weights in {checkpoint} (SHA-256 {stored['weights_sha256'][:12]}..., "
                         f"now {settings['weights_sha256'][:12]}...); use another study_name")
    differences = _differences(without(stored, "weights_sha256"), without(settings, "weights_sha256"))
    shown = "; ".join(differences[:3]) + ("; ..." if len(differences) > 3 else "")
    raise ValueError(f"{where} was created with other settings ({shown}); use another study_name or the original options")
