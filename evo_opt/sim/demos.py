"""Deterministic scripted-expert demonstrations (Push-T, and the robosuite tasks Lift, Can, Square).

    python -m evo_opt.demos --task pusht --episodes 150 --seed 0 --out data/pusht_demos.npz
    python -m evo_opt.demos --task pusht --eval-only --episodes 100 --seed 1
    python -m evo_opt.demos --task can --eval-only --episodes 100 --seed 1

Episode ``i`` resets the env with seed ``seed * 100000 + i`` and drives the expert with
``np.random.default_rng([seed, i])``, so a run is reproducible from ``--seed``. (Note:
``--seed 1`` lands on the test seeds 100000.., ``--seed 0`` does not.) Only successful
episodes are kept. The npz holds

* ``obs`` float32 (N, obs_dim): the task's flat observation the action was taken in,
* ``action`` float32 (N, action_dim): the expert's action (Push-T: absolute agent target;
  robosuite: OSC delta action),
* ``episode_ends`` int64 (E,): cumulative end indices (Diffusion Policy replay-buffer style),
* ``seeds`` int64 (E,): env reset seed of each kept episode,
* ``meta``: a JSON string (task, args, expert success rate, counts, per-episode stats).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed
from tqdm import tqdm

from evo_opt.common.files import write_atomically
from evo_opt.sim.tasks import get_expert, get_task

SEED_STRIDE = 100000
NOISE_CORRELATION = 0.9  # per control step (10 Hz): offsets persist for about a second


def episode_seed(seed: int, i: int) -> int:
    return int(seed) * SEED_STRIDE + int(i)


def save_demos(path, episodes, meta: dict) -> Path:
    """Write episodes (dicts with ``obs`` (T,18), ``action`` (T,2), ``seed``) to an npz."""
    obs = [np.asarray(e["obs"], dtype=np.float32) for e in episodes]
    act = [np.asarray(e["action"], dtype=np.float32) for e in episodes]
    lengths = np.array([len(o) for o in obs], dtype=np.int64)
    for o, a in zip(obs, act):
        if len(o) != len(a):
            raise ValueError("obs and action lengths differ within an episode")
    obs_dim = obs[0].shape[1] if obs else 18
    act_dim = act[0].shape[1] if act else 2
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    arrays = dict(
        obs=np.concatenate(obs, axis=0) if obs else np.zeros((0, obs_dim), np.float32),
        action=np.concatenate(act, axis=0) if act else np.zeros((0, act_dim), np.float32),
        episode_ends=np.cumsum(lengths).astype(np.int64),
        seeds=np.array([int(e["seed"]) for e in episodes], dtype=np.int64),
        meta=np.array(json.dumps(meta, default=str)),  # (paths among the arguments as text)
    )
    return write_atomically(path, lambda p: np.savez_compressed(p, **arrays))


def load_demos(path) -> dict:
    """Read an npz written by ``save_demos``; ``meta`` comes back as a dict."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in ("obs", "action", "episode_ends", "seeds")}
        out["meta"] = json.loads(str(z["meta"]))
    return out


def load_many(paths) -> dict:
    """Several demo files as one dataset (episodes in file order); ``meta`` from the first file."""
    parts = [load_demos(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    if len(parts) == 1:
        return parts[0]
    offsets = np.cumsum([0] + [len(p["obs"]) for p in parts[:-1]])
    return {"obs": np.concatenate([p["obs"] for p in parts]), "action": np.concatenate([p["action"] for p in parts]),
            "episode_ends": np.concatenate([p["episode_ends"] + o for p, o in zip(parts, offsets)]),
            "seeds": np.concatenate([p["seeds"] for p in parts]), "meta": parts[0]["meta"]}


def run_expert_episode(env, expert, reset_seed: int, max_steps: int = 300, extra_steps: int = 0,
                       action_noise: float = 0.0, noise_rng: np.random.Generator | None = None, task=None):
    """Roll out the expert once. Returns a dict with obs/action arrays and stats.

    ``action_noise`` > 0 injects noise in the DART manner (Laskey et al. 2017): the env executes
    the expert's action plus a slowly varying offset (an AR(1) process with std
    ``action_noise``, in action units, e.g. px for Push-T, and correlation ``NOISE_CORRELATION``
    per step), while the dataset records the expert's clean action. The policy thus sees states
    off the expert's own path, labelled with how the expert recovers from them.
    """
    task = task or get_task("pusht")
    obs, _ = env.reset(seed=int(reset_seed))
    expert.reset(env)
    obs_l, act_l, rewards, infos = [], [], [], []
    max_progress = 0.0
    success_step = None
    offset = None
    rho = NOISE_CORRELATION
    low, high = env.action_space.low, env.action_space.high
    for t in range(max_steps):
        a = expert.act(env)
        obs_l.append(obs)
        act_l.append(np.asarray(a, dtype=np.float32))
        if action_noise > 0:
            noise = action_noise * noise_rng.standard_normal(np.shape(a))
            offset = noise * np.sqrt(1 - rho**2) if offset is None else rho * offset + np.sqrt(1 - rho**2) * noise
            a = np.clip(a + offset, low, high).astype(np.float32)
        obs, r, terminated, truncated, info = env.step(a)
        rewards.append(float(r))
        infos.append(info)
        max_progress = max(max_progress, task.progress(info))
        if success_step is None and max_progress >= task.success_progress:
            success_step = t + 1
        if success_step is not None and t + 1 >= success_step + extra_steps:
            break
        if truncated or (terminated and success_step is None):
            break
    return {
        "obs": np.stack(obs_l).astype(np.float32),
        "action": np.stack(act_l).astype(np.float32),
        "seed": int(reset_seed),
        "success": success_step is not None,
        "steps": success_step if success_step is not None else len(act_l),
        "max_progress": max_progress,
        "score": max(rewards) if rewards else 0.0,
    } | ({"values": task.episode_values(infos)} if hasattr(task, "episode_values") else {})


def _make_task(name: str):
    """(task, expert class) for a task that has a scripted expert."""
    return get_task(name), get_expert(name)


_worker_envs = {}  # one env per task in this process (a pool worker's, or main's), built at its first episode


def _episode_job(job):
    """One expert episode ``i`` of a ``main`` run; its randomness depends only on (seed, i)."""
    args, i = job
    task, Expert = _make_task(args.task)
    if args.task not in _worker_envs:
        _worker_envs[args.task] = task.make_env()
    noise_rng = np.random.default_rng([args.seed, i, 1])
    noisy = args.action_noise > 0 and noise_rng.random() < args.noisy_fraction
    expert = Expert(np.random.default_rng([args.seed, i]), noise=args.noise)
    ep = run_expert_episode(_worker_envs[args.task], expert, episode_seed(args.seed, i), args.max_steps or task.max_steps,
                            args.extra_steps, action_noise=args.action_noise if noisy else 0.0, noise_rng=noise_rng,
                            task=task)
    return ep | {"noisy": bool(noisy)}


def expert_episodes(args) -> tuple[list[dict], list[dict]]:
    """The ``args.episodes`` expert episodes of a ``python -m evo_opt.demos`` run, in ``args.workers`` processes: the
    successful ones (none with ``args.eval_only``) and every episode's record, in episode order whatever the workers."""
    kept, stats = [], []
    jobs = [(args, i) for i in range(args.episodes)]
    # joblib's loky processes (each keeps its env between episodes); one worker plays in this process
    results = Parallel(n_jobs=args.workers, return_as="generator")(delayed(_episode_job)(job) for job in jobs)
    bar = tqdm(results, total=args.episodes, desc=f"{args.task} expert", dynamic_ncols=True)
    for ep in bar:  # in episode order whatever the number of workers: the file is reproducible
        stats.append({"seed": ep["seed"], "success": ep["success"], "steps": ep["steps"],
                      "max_progress": round(ep["max_progress"], 4), "noisy": ep["noisy"]}
                     | ({"values": ep["values"]} if "values" in ep else {}))
        if ep["success"] and not args.eval_only:
            kept.append(ep)
        bar.set_postfix(succ=f"{sum(s['success'] for s in stats)}/{len(stats)}")
    return kept, stats
