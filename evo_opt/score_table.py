"""``python -m evo_opt.score_table --checkpoint DIR... --schedule SPEC...``: the scores of several schedules on one or
more policies under one protocol, as a Markdown table and JSON (:mod:`evo_opt.analysis.score_table`)."""

from __future__ import annotations

import sys

from joblib import Parallel, delayed

from evo_opt.analysis.score_table import markdown, schedule_for, score
from evo_opt.common.arguments import Parser, count, episodes, output_file, positive_int
from evo_opt.common.files import write_json
from evo_opt.policy.schedule import ScheduleError


def main(argv=None) -> int:
    parser = Parser(description="The scores of several schedules on one or more policies under one protocol, as a "
                    "Markdown table (a row per schedule, a column per policy) and JSON. One seed group each (noise seed 0).")
    parser.add_argument("--checkpoint", action="append", required=True, help="policy folder; repeatable (a column each)")
    parser.add_argument("--schedule", action="append", required=True,
                        help="full, uniform:M, steps:t1,t2,..., random:K[:seed] or a schedule file; repeatable (a row each)")
    parser.add_argument("--episodes", type=episodes, default=50)
    parser.add_argument("--seed-start", type=count, default=200000, help="first reset seed (default: the formal seeds)")
    parser.add_argument("--jobs", type=positive_int, default=1, help="evaluations at a time (joblib processes; 1: one after another in this process)")
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads per evaluation")
    parser.add_argument("--out", type=output_file, help="write the scores here as JSON")
    args = parser.parse_args(argv)
    # imported once the options are parsed: --help and a bad option answer before torch loads
    from evo_opt.policy.checkpoint import CheckpointError, load_policy
    try:  # every policy and schedule checked before any evaluation
        for checkpoint in args.checkpoint:
            config = load_policy(checkpoint).config
            for spec in args.schedule:
                schedule_for(spec, config)
    except (CheckpointError, ScheduleError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cells = [(c, s) for s in args.schedule for c in args.checkpoint]
    rows = []  # --jobs evaluations at a time, in the order given
    results = Parallel(n_jobs=args.jobs, return_as="generator")(
        delayed(score)(c, s, args.episodes, args.seed_start, args.threads) for c, s in cells)
    for (c, s), row in zip(cells, results):
        rows.append(row)
        print(f"{s} on {c}: {row['mean_score']:.3f} ({row['wall_time_s']:.0f} s)", file=sys.stderr, flush=True)
    print(markdown(rows, args.checkpoint, args.schedule, args.episodes, args.seed_start), end="")
    if args.out:
        write_json(args.out, {"episodes": args.episodes, "seed_start": args.seed_start, "noise_seed": 0, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
