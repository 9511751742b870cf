"""``python -m evo_opt.demos --task NAME --episodes N --out FILE``: deterministic scripted-expert demonstrations
(:mod:`evo_opt.sim.demos`), the successful episodes kept in one file whatever the number of expert processes."""

from __future__ import annotations

import sys
import time

import numpy as np

from evo_opt.common.arguments import Parser, count, episodes, output_file_in_new_folder
from evo_opt.sim.demos import expert_episodes, save_demos
from evo_opt.sim.tasks import EXPERTS, TASKS


def main(argv=None) -> int:
    ap = Parser(description="Deterministic scripted-expert demonstrations (Push-T, the robosuite tasks Lift, Can, Square, "
                            "Block Push).")
    ap.add_argument("--task", default="pusht", choices=[n for n in TASKS if n.removesuffix("_image") in EXPERTS])
    ap.add_argument("--episodes", type=episodes, default=150, help="episodes to attempt")
    ap.add_argument("--seed", type=count, default=0, help="master seed")
    ap.add_argument("--out", type=output_file_in_new_folder, default="data/pusht_demos.npz")
    ap.add_argument("--eval-only", action="store_true", help="only report the expert success rate")
    ap.add_argument("--noise", type=float, default=1.0, help="expert randomization scale")
    ap.add_argument("--max-steps", type=count, default=0, help="episode limit (0: the task's, 300 Push-T, 400 robosuite)")
    ap.add_argument("--extra-steps", type=count, default=0,
                    help="steps recorded after the first success (0 = stop at success)")
    ap.add_argument("--action-noise", type=float, default=0.0,
                    help="std of the DART offset added to executed actions (action units: px for Push-T); labels stay clean")
    ap.add_argument("--noisy-fraction", type=float, default=1.0,
                    help="fraction of episodes driven with --action-noise (the rest clean)")
    ap.add_argument("--workers", type=count, default=1, help="expert processes (the output does not depend on it)")
    args = ap.parse_args(argv)

    t0 = time.time()
    kept, stats = expert_episodes(args)
    wall = time.time() - t0
    n_att = len(stats)
    n_succ = sum(s["success"] for s in stats)
    succ_steps = [s["steps"] for s in stats if s["success"]]
    mean_steps = float(np.mean(succ_steps)) if succ_steps else float("nan")
    rate = n_succ / max(n_att, 1)
    summary = (f"[{args.task}] attempted {n_att}, successes {n_succ}, success rate {rate:.3f}, "
               f"mean steps to success {mean_steps:.1f}, wall {wall:.1f}s ({wall / max(n_att, 1):.2f}s/episode)")
    if stats and "values" in stats[0]:  # a multi-stage task's own metrics (p1, p2, ..), their means over the episodes
        summary += "; " + ", ".join(f"{k} {np.mean([s['values'][k] for s in stats]):.3f}" for k in stats[0]["values"])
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
    out = save_demos(args.out, kept, meta)
    print(summary + f"; kept {len(kept)} episodes, {meta['n_transitions']} steps -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
