"""Search throughput (evaluated schedules per hour) with 1, 2 and 3 workers on one PostgreSQL study.

    python benchmarks/search_throughput.py --storage postgresql://postgres@127.0.0.1:5432/test --seconds 300

For each worker count: a fresh study of the Push-T M=8 preset is created once (``init_only``),
its q_base is then set above any reachable score so that no formal evaluation interrupts the
timing, N ``python -m evo_opt.run`` workers run for ``--seconds``, and the completed trials are
counted. Every worker is single-threaded; this machine has 2 cores.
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
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--json")
    args = parser.parse_args()
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    rows = []
    for n in args.workers:
        name = f"throughput-{n}-{uuid.uuid4().hex[:6]}"
        base = [sys.executable, "-m", "evo_opt.run", f"storage={args.storage}", f"study_name={name}",
                "final_eval=false", "progress=false"]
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
        rows.append({"workers": n, "completed": done, "seconds": elapsed, "trials_per_hour": done * 3600 / elapsed})
        print(f"{n} worker(s): {done} schedules in {elapsed:.0f} s -> {rows[-1]['trials_per_hour']:.0f} per hour", flush=True)
        optuna.delete_study(study_name=name, storage=args.storage)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
