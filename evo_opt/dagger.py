"""``python -m evo_opt.dagger --checkpoint DIR --out FILE``: a policy drives, the scripted expert takes over and labels
(:mod:`evo_opt.sim.dagger`); the takeovers are demonstrations for ``python -m evo_opt.train``."""

from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm

from evo_opt.common.arguments import Parser, count, episodes, output_file_in_new_folder, positive_int, threads
from evo_opt.common.workers import use_threads
from evo_opt.policy.checkpoint import load_policy
from evo_opt.sim.dagger import run_batch
from evo_opt.sim.demos import save_demos
from evo_opt.sim.tasks import get_expert, get_task


def main(argv=None) -> int:
    ap = Parser(description="States a policy visits, labelled by the scripted expert (DAgger, Ross et al. 2011).")
    ap.add_argument("--checkpoint", default="checkpoints/pusht", help="policy folder that drives the episodes")
    ap.add_argument("--task", default=None, help="task (default: the checkpoint's, else pusht)")
    ap.add_argument("--episodes", type=episodes, default=150)
    ap.add_argument("--seed", type=count, default=7, help="master seed (reset seeds seed*100000 + i)")
    ap.add_argument("--label-every", type=positive_int, default=1, help="label every n-th action chunk")
    ap.add_argument("--label-steps", type=positive_int, default=20, help="expert steps per takeover")
    ap.add_argument("--batch-size", type=positive_int, default=None,
                    help="episodes in lockstep (part of the protocol: one noise stream per batch; default: the task's "
                         "evaluation batch, 10 for robosuite, else 20)")
    ap.add_argument("--out", type=output_file_in_new_folder, default="data/pusht_dagger.npz")
    ap.add_argument("--threads", type=threads, default="auto", help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    args = ap.parse_args(argv)


    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint).eval()
        trained_on = policy.source.task
        if args.task and trained_on and args.task != trained_on:
            raise ValueError(f"{args.checkpoint} is a {trained_on} policy, not a {args.task} one")
        task = get_task(args.task or trained_on or "pusht")
        Expert = get_expert(task.name)  # fails here, before any episode, for a task without a scripted expert
        args.batch_size = args.batch_size or task.default_batch_size or 20
        if policy.config.obs_dim != task.obs_dim:
            raise ValueError(f"{args.checkpoint} takes {policy.config.obs_dim}-dim observations; {task.name} gives {task.obs_dim}")
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.time()
    takeovers, stats = [], []
    bar = tqdm(total=args.episodes, desc=f"{task.name} dagger", unit="episode", dynamic_ncols=True)
    for first in range(0, args.episodes, args.batch_size):
        batch_takeovers, batch_stats = run_batch(policy, task, Expert, args, first, min(args.batch_size, args.episodes - first))
        takeovers += batch_takeovers
        stats += batch_stats
        bar.update(len(batch_stats))
        bar.set_postfix(policy_score=f"{np.mean([s['score'] for s in stats]):.3f}", labels=len(takeovers))
    bar.close()
    meta = {
        "task": task.name,
        "command": "python -m evo_opt.dagger " + " ".join(sys.argv[1:] if argv is None else argv),
        "args": vars(args),
        "policy_mean_score": float(np.mean([s["score"] for s in stats])),
        "n_takeovers": len(takeovers),
        "n_transitions": int(sum(len(t["action"]) for t in takeovers)),
        "wall_s": round(time.time() - t0, 1),
        "episodes": stats,
    }
    out = save_demos(args.out, takeovers, meta)
    print(f"[{task.name} dagger] {args.episodes} policy episodes (mean score {meta['policy_mean_score']:.3f}), "
          f"{len(takeovers)} expert takeovers, {meta['n_transitions']} steps, {meta['wall_s']:.0f}s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
