"""The env worker processes of the lockstep evaluator (``WorkerEnvGroup``: a few processes, each hosting a share of
the batch's envs) against Gymnasium's ``AsyncVectorEnv`` over the same per-env wrappers (``policy_env``: one process
per env), on one task: median wall time of a lockstep round (every env executes one action chunk) and the memory the
env processes hold (summed resident set, read from /proc). Both step the same envs from the same reset seeds with the
same random chunks.

    python benchmarks/env_workers.py --task lift --envs 10 --workers 2 --rounds 20
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from evo_opt.sim.env_groups import WorkerEnvGroup
from evo_opt.sim.tasks import get_task
from evo_opt.sim.tasks.wrappers import policy_env

N_OBS, N_ACTION = 2, 8  # the DP-T policies' observation history and action chunk


def resident_mb(pids) -> float:
    """Summed VmRSS of the processes ``pids``, in MB."""
    total = 0
    for pid in pids:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                total += int(line.split()[1])
    return total / 1024


def chunks(rng, space: gym.spaces.Box, n: int) -> list[np.ndarray]:
    return [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(n)]


def worker_groups(task, n_envs: int, n_workers: int, rounds: int, seeds: list[int]) -> dict:
    context = multiprocessing.get_context("spawn")
    shares = np.array_split(np.arange(n_envs), n_workers)
    groups = [WorkerEnvGroup(task.name, len(share), context) for share in shares]
    space = policy_env(task.make_env(), N_OBS, N_ACTION).action_space
    rng, times = np.random.default_rng(0), []
    try:
        for group, share in zip(groups, shares):
            group.reset({i: seeds[j] for i, j in enumerate(share)}, (N_OBS, N_ACTION))
        for _ in range(rounds):
            actions = chunks(rng, space, n_envs)
            start = time.perf_counter()
            for group, share in zip(groups, shares):  # all groups step at once, as the evaluator pipelines them
                group.send({i: actions[j] for i, j in enumerate(share)})
            for group in groups:
                group.receive()
            times.append(time.perf_counter() - start)
        memory = resident_mb([g.process.pid for g in groups])
    finally:
        for group in groups:
            group.close()
    return {"processes": n_workers, "round_s_median": statistics.median(times), "resident_mb": memory}


def async_vector(task, n_envs: int, rounds: int, seeds: list[int]) -> dict:
    envs = gym.vector.AsyncVectorEnv([lambda: policy_env(task.make_env(), N_OBS, N_ACTION)] * n_envs, context="spawn")
    rng, times = np.random.default_rng(0), []
    try:
        envs.reset(seed=seeds)
        space = envs.single_action_space
        for _ in range(rounds):
            actions = np.stack(chunks(rng, space, n_envs))
            start = time.perf_counter()
            envs.step(actions)
            times.append(time.perf_counter() - start)
        memory = resident_mb([p.pid for p in envs.processes])
    finally:
        envs.close()
    return {"processes": n_envs, "round_s_median": statistics.median(times), "resident_mb": memory}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="lift")
    parser.add_argument("--envs", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    task = get_task(args.task)
    seeds = list(range(100000, 100000 + args.envs))
    result = {"task": task.name, "envs": args.envs, "rounds": args.rounds, "chunk": N_ACTION,
              "worker_groups": worker_groups(task, args.envs, args.workers, args.rounds, seeds),
              "async_vector_env": async_vector(task, args.envs, args.rounds, seeds)}
    w, a = result["worker_groups"], result["async_vector_env"]
    result["round_time_ratio_async_over_workers"] = a["round_s_median"] / w["round_s_median"]
    result["memory_ratio_async_over_workers"] = a["resident_mb"] / w["resident_mb"]
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
