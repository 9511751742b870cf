"""Search throughput (evaluated schedules per hour) with 1, 2 and 3 workers on one PostgreSQL study, per
torch threads setting.

    python benchmarks/search_throughput.py --storage postgresql://postgres@127.0.0.1:5432/test --seconds 150 \
        --runs 1:auto 1:1 2:auto 2:2 3:auto 3:2 --json docs/results/search_throughput_threads.json

Each run ``N:T`` is N ``python -m evo_opt.run`` workers started with ``threads=T`` (``auto``, the default:
the cores divided by the evo_opt processes running) on a fresh study of the default preset, created once
(``init_only``) with q_base then set above any reachable score so that no formal evaluation interrupts the
timing; after ``--seconds`` the workers are killed and the completed trials counted.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
import uuid

import optuna


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--storage", default="postgresql://postgres@127.0.0.1:5432/test")
    parser.add_argument("--seconds", type=int, default=300)
    parser.add_argument("--runs", nargs="+", default=["1:auto", "2:auto", "3:auto"], metavar="WORKERS:THREADS")
    parser.add_argument("--json")
    args = parser.parse_args()
    env = dict(os.environ)
    rows = []
    for run in args.runs:
        workers, threads = run.split(":")
        n = int(workers)
        name = f"throughput-{n}-{uuid.uuid4().hex[:6]}"
        base = [sys.executable, "-m", "evo_opt.run", f"storage={args.storage}", f"study_name={name}",
                "final_eval=false", "progress=false", f"threads={threads}"]
        subprocess.run(base + ["init_only=true"], check=True, env=env, stdout=subprocess.DEVNULL)
        optuna.load_study(study_name=name, storage=args.storage).set_user_attr("q_base", 2.0)
        procs = [subprocess.Popen(base, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True) for _ in range(n)]
        start = time.time()
        time.sleep(args.seconds)
        for p in procs:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        elapsed = time.time() - start
        study = optuna.load_study(study_name=name, storage=args.storage)
        done = len(study.get_trials(states=(optuna.trial.TrialState.COMPLETE,)))
        rows.append({"workers": n, "threads": threads, "completed": done, "seconds": elapsed, "trials_per_hour": done * 3600 / elapsed})
        print(f"{n} worker(s), threads={threads}: {done} schedules in {elapsed:.0f} s -> {rows[-1]['trials_per_hour']:.0f} per hour",
              flush=True)
        optuna.delete_study(study_name=name, storage=args.storage)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
