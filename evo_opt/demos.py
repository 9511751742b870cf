"""Deterministic scripted-expert demonstrations for Push-T.

    python -m evo_opt.demos --task pusht --episodes 150 --seed 0 --out data/pusht_demos.npz
    python -m evo_opt.demos --task pusht --eval-only --episodes 100 --seed 1

Episode ``i`` resets the env with seed ``seed * 100000 + i`` and drives the expert with
``np.random.default_rng([seed, i])``, so a run is reproducible from ``--seed``. (Note:
``--seed 1`` lands on Diffusion Policy's test seeds 100000.., ``--seed 0`` does not.)
Only successful episodes (max coverage >= 0.95) are kept. The npz holds

* ``obs`` float32 (N, 18): ``flatten_obs`` of the observation the action was taken in,
* ``action`` float32 (N, 2): the expert's absolute agent target,
* ``episode_ends`` int64 (E,): cumulative end indices (Diffusion Policy replay-buffer style),
* ``seeds`` int64 (E,): env reset seed of each kept episode,
* ``meta``: a JSON string (task, args, expert success rate, counts, per-episode stats).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from tqdm import tqdm

SEED_STRIDE = 100000


def episode_seed(seed: int, i: int) -> int:
    return int(seed) * SEED_STRIDE + int(i)


def save_demos(path, episodes, meta: dict) -> None:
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
    np.savez_compressed(
        path,
        obs=np.concatenate(obs, axis=0) if obs else np.zeros((0, obs_dim), np.float32),
        action=np.concatenate(act, axis=0) if act else np.zeros((0, act_dim), np.float32),
        episode_ends=np.cumsum(lengths).astype(np.int64),
        seeds=np.array([int(e["seed"]) for e in episodes], dtype=np.int64),
        meta=np.array(json.dumps(meta)),
    )


def load_demos(path) -> dict:
    """Read an npz written by ``save_demos``; ``meta`` comes back as a dict."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in ("obs", "action", "episode_ends", "seeds")}
        out["meta"] = json.loads(str(z["meta"]))
    return out


def run_expert_episode(env, expert, reset_seed: int, max_steps: int = 300, extra_steps: int = 0):
    """Roll out the expert once. Returns a dict with obs/action arrays and stats."""
    from evo_opt.tasks.pusht import SUCCESS_COVERAGE, flatten_obs

    obs, _ = env.reset(seed=int(reset_seed))
    expert.reset(env)
    obs_l, act_l, rewards = [], [], []
    max_cov = 0.0
    success_step = None
    for t in range(max_steps):
        a = expert.act(env)
        obs_l.append(flatten_obs(obs))
        act_l.append(np.asarray(a, dtype=np.float32))
        obs, r, terminated, truncated, info = env.step(a)
        rewards.append(float(r))
        max_cov = max(max_cov, float(info.get("coverage", 0.0)))
        if success_step is None and max_cov >= SUCCESS_COVERAGE:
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
        "max_coverage": max_cov,
        "score": max(rewards) if rewards else 0.0,
    }


def _make_task(task: str):
    if task != "pusht":
        raise ValueError(f"unknown task {task!r}")
    from evo_opt.tasks.pusht import make_env
    from evo_opt.tasks.pusht_expert import PushTExpert

    return make_env, PushTExpert


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="pusht", choices=["pusht"])
    ap.add_argument("--episodes", type=int, default=150, help="episodes to attempt")
    ap.add_argument("--seed", type=int, default=0, help="master seed")
    ap.add_argument("--out", default="data/pusht_demos.npz")
    ap.add_argument("--eval-only", action="store_true", help="only report the expert success rate")
    ap.add_argument("--noise", type=float, default=1.0, help="expert randomization scale")
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--extra-steps", type=int, default=0,
                    help="steps recorded after the first success (0 = stop at success)")
    args = ap.parse_args(argv)

    make_env, Expert = _make_task(args.task)
    env = make_env()
    t0 = time.time()
    kept, stats = [], []
    bar = tqdm(range(args.episodes), desc=f"{args.task} expert", dynamic_ncols=True)
    for i in bar:
        rs = episode_seed(args.seed, i)
        expert = Expert(np.random.default_rng([args.seed, i]), noise=args.noise)
        ep = run_expert_episode(env, expert, rs, args.max_steps, args.extra_steps)
        stats.append({"seed": rs, "success": ep["success"], "steps": ep["steps"],
                      "max_coverage": round(ep["max_coverage"], 4)})
        if ep["success"] and not args.eval_only:
            kept.append(ep)
        n_succ = sum(s["success"] for s in stats)
        bar.set_postfix(succ=f"{n_succ}/{len(stats)}")
    env.close()
    wall = time.time() - t0
    n_att = len(stats)
    n_succ = sum(s["success"] for s in stats)
    succ_steps = [s["steps"] for s in stats if s["success"]]
    mean_steps = float(np.mean(succ_steps)) if succ_steps else float("nan")
    rate = n_succ / max(n_att, 1)
    summary = (f"[{args.task}] attempted {n_att}, successes {n_succ}, success rate {rate:.3f}, "
               f"mean steps to success {mean_steps:.1f}, wall {wall:.1f}s ({wall / max(n_att, 1):.2f}s/episode)")
    if args.eval_only:
        fails = [s["seed"] for s in stats if not s["success"]]
        if fails:
            print(f"failed reset seeds: {fails}")
        print(summary)
        return 0
    meta = {
        "task": args.task,
        "command": "python -m evo_opt.demos " + " ".join(sys.argv[1:] if argv is None else argv),
        "args": vars(args),
        "seed_rule": "reset seed = seed*100000 + i; expert rng = np.random.default_rng([seed, i])",
        "expert_success_rate": rate,
        "n_attempted": n_att,
        "n_kept": len(kept),
        "mean_steps": mean_steps,
        "n_transitions": int(sum(len(e["action"]) for e in kept)),
        "wall_s": round(wall, 1),
        "episodes": stats,
    }
    save_demos(args.out, kept, meta)
    print(summary + f"; kept {len(kept)} episodes, {meta['n_transitions']} steps -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
