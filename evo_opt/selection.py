"""``python -m evo_opt.selection --openloop FILE --json FILE``: the winner's curse of a search, measured on an open-loop
probe's schedules (:mod:`evo_opt.analysis.selection`): the quick rule against the top few confirmed."""

from __future__ import annotations

import json
import sys

from evo_opt.analysis.selection import winners_curse
from evo_opt.common.arguments import Parser, count, output_file, positive_int, threads
from evo_opt.common.files import write_json
from evo_opt.common.workers import use_threads


def main(argv=None) -> int:
    parser = Parser(description="How much the best quick score overstates its formal score, with and without confirmation")
    parser.add_argument("--openloop", required=True, help="a python -m evo_opt.openloop JSON whose rows hold their schedules' items")
    parser.add_argument("--top", type=positive_int, default=20, help="best quick scores evaluated formally and confirmed")
    parser.add_argument("--formal-episodes", type=positive_int, default=50)
    parser.add_argument("--confirm-episodes", type=positive_int, default=20)
    parser.add_argument("--confirm-top", type=positive_int, default=3)
    parser.add_argument("--pool", type=positive_int, default=100, help="schedules in each sub-pool")
    parser.add_argument("--draws", type=count, default=2000)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--json", type=output_file, required=True)
    args = parser.parse_args(argv)
    # imported once the options are parsed: --help and a bad option answer before torch loads
    from evo_opt.policy.checkpoint import CheckpointError, load_policy
    use_threads(args.threads)
    try:
        run = json.loads(open(args.openloop).read())
        rows = run["rows"]
        if not rows or "items" not in rows[0]:
            raise ValueError(f"--openloop {args.openloop}: its rows hold no schedules (rerun python -m evo_opt.openloop)")
        if "quick" not in run:
            raise ValueError(f"--openloop {args.openloop}: its rows are searches' schedules (--from-study); use a probe's file")
        if args.top < args.confirm_top or args.pool > len(rows):
            raise ValueError(f"need --confirm-top <= --top and --pool <= {len(rows)} schedules")
        policy = load_policy(run["checkpoint"])
    except (OSError, ValueError, KeyError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = winners_curse(policy, run, args.openloop, top=args.top, formal_episodes=args.formal_episodes,
                           confirm_episodes=args.confirm_episodes, confirm_top=args.confirm_top, pool=args.pool, draws=args.draws)
    write_json(args.json, result)
    whole, summary = result["whole_pool"], result["sub_pools"]
    print(f"| rule | best of {result['schedules']}: picked score | its formal (± s.e.) | overstatement | "
          f"sub-pools of {args.pool} ({result['draws_counted']} draws): median overstatement [p10, p90] |\n|---|---|---|---|---|")
    for rule, name in (("quick_rule", "quick score alone"), ("confirmed_rule", f"top {args.confirm_top} confirmed")):
        w, s = whole[rule], summary.get(rule)
        spread = f"{s['median']:+.3f} [{s['p10']:+.3f}, {s['p90']:+.3f}]" if s else "-"
        print(f"| {name} | {w['score']:.3f} | {w['formal']:.3f} ± {w['formal_se']:.3f} | {w['overstatement']:+.3f} | {spread} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
