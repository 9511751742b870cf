"""Many workers on one study: storage throughput, connections and latency, with workers SIGKILLed mid-trial.

    python scripts/bench_workers.py --workers 32 --trials 10 --kill 3                  # PostgreSQL, direct
    python scripts/bench_workers.py --workers 32 --trials 10 --kill 3 --proxy          # through Optuna's gRPC proxy

Each worker is its own process running the project's search machinery on one study in a new PostgreSQL database
(127.0.0.1:5432 by default): the GA sampler (its population read from storage), the trial records (worker, schedule,
signature), the duplicate claim (`claimed_by_other`) and the dead-worker recovery after every trial
(`recover_trials`). The objective is a stand-in for rollouts (a sleep of --work-s): the storage is what is measured.
``--proxy`` puts one `optuna.storages.run_grpc_proxy_server` process in front of the database, and every worker
talks to it through `GrpcStorageProxy`. At a third of the trials, --kill workers are SIGKILLed while their trial runs;
the others find their trials dead and evaluate those schedules again (a retry queued after every survivor had
run its --trials is taken by one more worker, started when they end, as the next worker of a search would).

Printed (and written with --json): trials per second (completed trials over the wall time from the first trial's
start to the last one's end), the most connections the database held, the p50/p95 of one storage call and of all
storage calls of one trial (measured in each surviving worker), and the fault counts: trials left running, schedules
completed twice, killed trials whose schedule no later trial completed.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import signal
import statistics
import sys
import tempfile
import time
import uuid
import warnings
from pathlib import Path

N_ITEMS, K, POPULATION = 240, 72, 32  # 8 layers (24 units) x 10 steps, M = 3 (step 0 of each unit required)


def timed(storage, calls: list):
    """``storage`` with every public method timed: (method, seconds) appended to ``calls``."""
    for name in dir(storage):
        method = getattr(storage, name)
        if name.startswith("_") or not callable(method):
            continue

        def wrapper(*args, _method=method, _name=name, **kwargs):
            start = time.perf_counter()
            try:
                return _method(*args, **kwargs)
            finally:
                calls.append((_name, time.perf_counter() - start))
        setattr(storage, name, wrapper)
    return storage


def worker(url: str, proxy: tuple | None, study_name: str, trials: int, work_s: float, out: str, barrier) -> None:
    import optuna

    from evo_opt.objectives.rollout import WORKER_KEY, claimed_by_other
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.search.storage import open_storage, recover_trials
    from evo_opt.objectives.trial_schedule import LATTICE_KEY, SAMPLER_KEYS, lattice_attr, proposed_items
    from evo_opt.common.workers import this_process

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    calls: list = []
    storage = open_storage(url if proxy is None else f"grpc://{proxy[0]}:{proxy[1]}")
    sampler = FixedCardinalityGASampler(n_items=N_ITEMS, k=K, required=list(range(0, N_ITEMS, 10)),
                                        population_size=POPULATION, n_elites=4, seed=os.getpid(), **SAMPLER_KEYS)
    study = optuna.load_study(study_name=study_name, storage=timed(storage, calls), sampler=sampler)
    per_trial = []

    def objective(trial):
        trial.set_user_attr(WORKER_KEY, this_process())
        trial.set_user_attr(LATTICE_KEY, lattice_attr(8, 10, None))  # (the schedule a dead worker's retry evaluates)
        items = proposed_items(trial)
        signature = ",".join(map(str, items))
        trial.set_user_attr("signature", signature)
        time.sleep(work_s)  # the rollouts
        duplicate = claimed_by_other(trial, signature)
        if duplicate is not None:
            trial.set_user_attr("duplicate_of", duplicate)
            raise optuna.TrialPruned()
        return float(sum(items))

    def after(study, trial):
        recover_trials(study, log=lambda *_: None)
        per_trial.append(sum(s for _, s in calls[after.seen:]))
        after.seen = len(calls)
    after.seen = 0
    barrier.wait()
    study.optimize(objective, n_trials=trials, callbacks=[after])
    Path(out).write_text(json.dumps({"calls": [s for _, s in calls], "per_trial": per_trial}))


def kill_mid_trial(study, procs, n: int) -> list[int]:
    """SIGKILL up to ``n`` of ``procs`` while their trial runs: each is frozen first (SIGSTOP) and killed only if its
    trial is still running in storage then (else let go on); returns the killed workers' trial numbers."""
    from optuna.trial import TrialState

    from evo_opt.objectives.rollout import WORKER_KEY

    killed = []
    for p in random.Random(0).sample(procs, k=len(procs)):
        if len(killed) == n:
            break
        os.kill(p.pid, signal.SIGSTOP)
        time.sleep(0.2)  # a write already sent lands
        mine = [t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
                if t.user_attrs.get(WORKER_KEY, "::").split(":")[1] == str(p.pid)]
        if mine:
            os.kill(p.pid, signal.SIGKILL)
            p.join()  # reaped, as a shell reaps its killed job: a zombie would still count as running
            killed += mine
        else:
            os.kill(p.pid, signal.SIGCONT)
    return killed


def connections(admin_url: str, database: str) -> int:
    import sqlalchemy

    with sqlalchemy.create_engine(admin_url).connect() as c:
        return c.execute(sqlalchemy.text("SELECT count(*) FROM pg_stat_activity WHERE datname = :d"), {"d": database}).scalar()


def serve(url: str, port: int) -> None:
    from concurrent.futures import ThreadPoolExecutor

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    optuna.storages.run_grpc_proxy_server(optuna.storages.get_storage(url), host="localhost", port=port,
                                          thread_pool=ThreadPoolExecutor(max_workers=16))


def percentile(values: list, q: float) -> float:
    return statistics.quantiles(values, n=100)[q - 1] if len(values) >= 2 else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--server", default="postgresql://postgres@127.0.0.1:5432/postgres", help="admin URL of the server")
    ap.add_argument("--workers", type=int, default=32)
    ap.add_argument("--trials", type=int, default=10, help="trials per worker")
    ap.add_argument("--work-s", type=float, default=0.05, help="the stand-in objective's sleep")
    ap.add_argument("--kill", type=int, default=3, help="workers SIGKILLed mid-trial at a third of the trials")
    ap.add_argument("--proxy", action="store_true", help="through Optuna's gRPC storage proxy")
    ap.add_argument("--port", type=int, default=13013)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)

    import optuna
    import sqlalchemy
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from evo_opt.objectives.rollout import INTERRUPTED_KEY, RETRY_OF_KEY
    from evo_opt.search.storage import open_storage
    from evo_opt.objectives.trial_schedule import schedule_of

    admin = sqlalchemy.engine.make_url(args.server)
    database = f"evo_bench_{uuid.uuid4().hex[:8]}"
    engine = sqlalchemy.create_engine(admin, isolation_level="AUTOCOMMIT")
    with engine.connect() as c:
        c.execute(sqlalchemy.text(f"CREATE DATABASE {database}"))
    url = admin.set(database=database).render_as_string(hide_password=False)
    context = multiprocessing.get_context("spawn")
    server = None
    try:
        name = "bench"
        optuna.create_study(study_name=name, storage=open_storage(url), direction="maximize")
        if args.proxy:
            server = context.Process(target=serve, args=(url, args.port), daemon=True)
            server.start()
        out = Path(tempfile.mkdtemp(prefix="bench_workers_"))
        barrier = context.Barrier(args.workers + 1)
        procs = [context.Process(target=worker, args=(url, ("localhost", args.port) if args.proxy else None, name,
                                                       args.trials, args.work_s, str(out / f"w{i}.json"), barrier))
                 for i in range(args.workers)]
        for p in procs:
            p.start()
        barrier.wait(timeout=600)  # every worker has loaded the study
        print(f"{args.workers} workers started; {'gRPC proxy' if args.proxy else 'direct'} on {database}", flush=True)
        study = optuna.load_study(study_name=name, storage=open_storage(url))
        most, killed, target = 0, [], args.workers * args.trials // 3
        while any(p.is_alive() for p in procs):
            most = max(most, connections(str(args.server), database))
            if len(killed) < args.kill and len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) >= target:
                new = kill_mid_trial(study, [p for p in procs if p.is_alive()], args.kill - len(killed))
                killed += new
                if new:
                    print(f"SIGKILLed {len(killed)} of {args.kill} workers mid-trial (trials {killed})", flush=True)
            time.sleep(0.5)
        # retries queued after every survivor had run its trials: the next worker takes them, as it would in a search
        queued = len(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))
        if queued:
            drain = context.Process(target=worker, args=(url, ("localhost", args.port) if args.proxy else None, name, queued,
                                                         args.work_s, str(out / "drain.json"), context.Barrier(1)))
            drain.start()
            drain.join()
        trials = study.get_trials(deepcopy=False)
        complete = [t for t in trials if t.state == TrialState.COMPLETE]
        signatures = [t.user_attrs["signature"] for t in complete]
        done = {schedule_of(t).signature() for t in complete}
        start = min(t.datetime_start for t in trials if t.datetime_start)
        end = max(t.datetime_complete for t in complete)
        samples = [json.loads(f.read_text()) for f in out.glob("w*.json")]  # (the drain worker's not among them)
        calls = [s for w in samples for s in w["calls"]]
        per_trial = [s for w in samples for s in w["per_trial"]]
        result = {
            "mode": "grpc-proxy" if args.proxy else "direct", "workers": args.workers, "trials_per_worker": args.trials,
            "work_s": args.work_s, "complete": len(complete), "wall_s": round((end - start).total_seconds(), 1),
            "trials_per_s": round(len(complete) / (end - start).total_seconds(), 2), "max_connections": most,
            "call_p50_ms": round(1e3 * percentile(calls, 50), 2), "call_p95_ms": round(1e3 * percentile(calls, 95), 2),
            "trial_storage_p50_ms": round(1e3 * percentile(per_trial, 50), 1),
            "trial_storage_p95_ms": round(1e3 * percentile(per_trial, 95), 1), "killed": len(killed),
            "left_running": sum(t.state == TrialState.RUNNING for t in trials),
            "completed_twice": len(signatures) - len(set(signatures)),
            # a worker killed after it took its trial but before the trial held a schedule leaves nothing to redo
            "killed_before_its_schedule": sum(1 for k in killed if schedule_of(trials[k]) is None),
            # lost: a killed trial's schedule that no trial completed (a retry, or a retry of the retry it was)
            "killed_not_redone": sum(1 for k in killed if schedule_of(trials[k]) is not None
                                     and schedule_of(trials[k]).signature() not in done),
            "retries": {k: [(t.number, t.state.name, t.user_attrs.get("duplicate_of")) for t in trials
                            if t.user_attrs.get(RETRY_OF_KEY) == k] for k in killed},
            "failed_interrupted": sum(1 for t in trials if t.state == TrialState.FAIL and t.user_attrs.get(INTERRUPTED_KEY)),
            "queued_after_the_workers": queued, "surviving_workers_measured": len(samples), "date": time.strftime("%Y-%m-%d"),
        }
        print(json.dumps(result, indent=1))
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
        return 0
    finally:
        if server is not None:
            server.kill()
        sqlalchemy.create_engine(url).dispose()
        with engine.connect() as c:
            c.execute(sqlalchemy.text(f"DROP DATABASE {database} WITH (FORCE)"))


if __name__ == "__main__":
    sys.exit(main())
