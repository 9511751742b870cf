"""``python -m evo_opt.score_table``: the scores of several schedules on one or more policies under one protocol, as a
Markdown table (a row per schedule, a column per policy) and JSON. One seed group each (noise seed 0).

    python -m evo_opt.score_table --checkpoint checkpoints/pusht_v --schedule full --schedule uniform:8 --episodes 20 --seed-start 300000
    python -m evo_opt.score_table --checkpoint checkpoints/pusht --checkpoint checkpoints/pusht_v \\
        --schedule uniform:2 --schedule random:192:0 --episodes 20 --seed-start 300000 --jobs 2 --out probe.json
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor

from evo_opt.common.arguments import Parser, count, episodes, output_file, positive_int

from evo_opt.common.files import write_json


def schedule_for(spec: str, config):
    """The schedule ``spec`` (on the policy's lattice, or the one it names), checked; None for ``full`` (the uncached
    policy)."""
    from evo_opt.policy.schedule import Schedule

    if spec == "full":
        return None
    schedule = Schedule.from_spec(spec, config.n_layer, config.num_inference_steps)
    schedule.solver_on(config.n_layer, config.num_inference_steps)
    return schedule


def score(checkpoint: str, spec: str, episodes: int, seed_start: int, threads) -> dict:
    """One seed group of ``checkpoint`` under the schedule ``spec`` (``full``: uncached), as ``evaluate`` makes it."""
    from evo_opt.policy.checkpoint import checkpoint_task, load_policy
    from evo_opt.sim.evaluate import evaluate
    from evo_opt.common.workers import use_threads

    use_threads(threads)
    policy = load_policy(checkpoint)
    schedule = schedule_for(spec, policy.config)
    result = evaluate(policy, checkpoint_task(checkpoint) or "pusht", episodes, 1, seed_start, schedule, progress=False)
    return {"checkpoint": checkpoint, "schedule": spec, "k": result["schedule_k"], "mean_score": result["mean_score"],
            "success_rate": result["success_rate"], "wall_time_s": result["wall_time_s"]}


def markdown(rows: list[dict], checkpoints: list[str], schedules: list[str], episodes: int, seed_start: int) -> str:
    by = {(r["checkpoint"], r["schedule"]): r["mean_score"] for r in rows}
    lines = [f"| schedule ({episodes} episodes from seed {seed_start}) | " + " | ".join(f"`{c}`" for c in checkpoints) + " |",
             "|---|" + "---|" * len(checkpoints)]
    lines += [f"| {s} | " + " | ".join(f"{by[c, s]:.3f}" for c in checkpoints) + " |" for s in schedules]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from evo_opt.policy.checkpoint import CheckpointError, load_policy
    from evo_opt.policy.schedule import ScheduleError

    parser = Parser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", action="append", required=True, help="policy folder; repeatable (a column each)")
    parser.add_argument("--schedule", action="append", required=True,
                        help="full, uniform:M, steps:t1,t2,..., random:K[:seed] or a schedule file; repeatable (a row each)")
    parser.add_argument("--episodes", type=episodes, default=50)
    parser.add_argument("--seed-start", type=count, default=200000, help="first reset seed (default: the formal seeds)")
    parser.add_argument("--jobs", type=positive_int, default=1, help="evaluations at a time, each its own process")
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads per evaluation")
    parser.add_argument("--out", type=output_file, help="write the scores here as JSON")
    args = parser.parse_args(argv)
    try:  # every policy and schedule checked before any evaluation
        for checkpoint in args.checkpoint:
            config = load_policy(checkpoint).config
            for spec in args.schedule:
                schedule_for(spec, config)
    except (CheckpointError, ScheduleError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cells = [(c, s) for s in args.schedule for c in args.checkpoint]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(score, c, s, args.episodes, args.seed_start, args.threads) for c, s in cells]
        rows = []
        for (c, s), future in zip(cells, futures):
            rows.append(future.result())
            print(f"{s} on {c}: {rows[-1]['mean_score']:.3f} ({rows[-1]['wall_time_s']:.0f} s)", file=sys.stderr, flush=True)
    print(markdown(rows, args.checkpoint, args.schedule, args.episodes, args.seed_start), end="")
    if args.out:
        write_json(args.out, {"episodes": args.episodes, "seed_start": args.seed_start, "noise_seed": 0, "rows": rows})
    return 0
