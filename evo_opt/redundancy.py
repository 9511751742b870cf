"""``python -m evo_opt.redundancy --checkpoint DIR --out FILE [--figure STEM]``: the redundancy prior of a policy
(paper Eq. 7, :mod:`evo_opt.search.redundancy`) as JSON, and its heatmap."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from evo_opt.common.arguments import Parser, episodes, output_file, positive_int, threads
from evo_opt.common.files import write_json
from evo_opt.common.workers import use_threads
from evo_opt.policy.checkpoint import CheckpointError, load_policy
from evo_opt.search.figures import write_figure
from evo_opt.search.redundancy import prior_figure, redundancy_prior
from evo_opt.sim.tasks import check_policy_fits, get_task


def main(argv=None) -> int:
    parser = Parser(description="Redundancy prior of a policy (paper Eq. 7) and its heatmap.")
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--task", default=None, help="task name (default: the checkpoint's)")
    parser.add_argument("--episodes", type=episodes, default=2)
    parser.add_argument("--max-queries", type=positive_int, default=16)
    parser.add_argument("--threads", type=threads, default="auto", help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    parser.add_argument("--out", required=True, type=output_file, help="JSON with the normalised prior per metric")
    parser.add_argument("--figure", metavar="STEM", type=output_file, help="draw the cosine heatmap (paper Fig. 1) as STEM.html and STEM.png")
    args = parser.parse_args(argv)
    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint)
        task = args.task or policy.source.task or "pusht"
        check_policy_fits(get_task(task), policy.config)
    except (CheckpointError, ValueError) as exc:  # ValueError: an unknown task, or one the policy does not fit
        print(f"error: {exc}", file=sys.stderr)
        return 2
    prior = redundancy_prior(policy, task, n_episodes=args.episodes, max_queries=args.max_queries)
    out = write_json(args.out, {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in prior.items()}
                     | {"task": task, "checkpoint": args.checkpoint}, indent=None)
    print(f"prior from {prior['n_queries']} action queries written to {out}")
    if args.figure:
        print("\n".join(write_figure(prior_figure(prior, task), Path(args.figure))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
