"""``python -m evo_opt.certify --checkpoint DIR --schedule SPEC | --frontier FILE``: a schedule's retained fraction of
full precision certified on fresh paired episodes (:mod:`evo_opt.analysis.certify`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from evo_opt.analysis.certify import DECISION_SEED_START, TABLE_BEGIN, TABLE_END, run, write_table
from evo_opt.common.arguments import Parser, count, output_file, positive_int, threads
from evo_opt.common.files import write_json
from evo_opt.common.paired import percent_bounds
from evo_opt.common.workers import use_threads
from evo_opt.policy.schedule import ScheduleError
from evo_opt.policy.schedule_formats import SPEC_HELP
from evo_opt.search.figures import certified_figure, write_figure


def main(argv=None) -> int:
    parser = Parser(description="Certify that schedules keep full precision's score: paired, sequential, anytime-valid.")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--schedule", help=SPEC_HELP + " (with --checkpoint)")
    what.add_argument("--frontier", type=Path, help="a frontier.json: certify each method's cheapest accepted points")
    what.add_argument("--table", type=Path, nargs="+", metavar="CERTIFIED_JSON",
                      help="write the table of these certified.json files into --document and draw each one's figure "
                           "beside it (plays nothing)")
    parser.add_argument("--document", type=Path, default=Path("docs/RESULTS.md"),
                        help=f"with --table: the file whose {TABLE_BEGIN} ... {TABLE_END} block it replaces")
    parser.add_argument("--checkpoint", help="policy folder (with --schedule)")
    parser.add_argument("--task", default=None, help="task name (default: the checkpoint's)")
    parser.add_argument("--ddim-steps", type=positive_int, default=None, help="a generated schedule's lattice is DDIM's of this many steps (a file or frontier point carries its own)")
    parser.add_argument("--methods", type=lambda s: s.split(","), default=None, help="frontier methods, comma-separated (default: all)")
    parser.add_argument("--tries", type=positive_int, default=2, help="frontier points per method at most, cheapest first")
    parser.add_argument("--margin", type=float, default=0.03, help="relative margin: keeps >= 1 - margin (default 0.03)")
    parser.add_argument("--confidence", type=float, default=0.9, help="across all planned decisions (default 0.9)")
    parser.add_argument("--chunk", type=positive_int, default=25, help="paired episodes per look")
    parser.add_argument("--cap", type=positive_int, default=600, help="paired episodes per decision at most")
    parser.add_argument("--seed-start", type=count, default=DECISION_SEED_START,
                        help=f"first seed of the decisions (default {DECISION_SEED_START}: seeds no protocol selects on)")
    parser.add_argument("--held-out", type=count, default=150, help="paired episodes of each certified point's held-out check (0: none)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="envs in lockstep (default: the task's)")
    parser.add_argument("--workers", type=count, default=0, help="env worker processes")
    parser.add_argument("--max-episode-steps", type=positive_int, default=None)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--store", type=output_file, default=None, help="per-episode scores (JSON; default runs/certify/<task>-<weights>.json)")
    parser.add_argument("--out", type=output_file, help="write the decisions here (JSON)")
    args = parser.parse_args(argv)
    # imported once the options are parsed: --help and a bad option answer before torch loads
    from evo_opt.policy.checkpoint import CheckpointError
    if args.schedule and not args.checkpoint:
        parser.error("--schedule needs --checkpoint")
    if args.table:
        try:
            write_table(args.table, args.document)
            for path in args.table:  # and each file's figure beside it, drawn again from its JSON
                write_figure(certified_figure(json.loads(Path(path).read_text())), Path(path).with_suffix(""))
        except (OSError, ValueError, KeyError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote the table of {len(args.table)} file(s) into {args.document}")
        return 0
    use_threads(args.threads)
    try:
        result = run(args)
    except (CheckpointError, ScheduleError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for r in result["decisions"]:
        d = r["decision"]
        print(f"{r['key']}: {d['verdict']} — retained {percent_bounds(d['retained'], d['lo'], d['hi'])} "
              f"after {d['episodes']} paired episodes")
    if args.out:
        write_json(args.out, result)
        write_figure(certified_figure(result), args.out.with_suffix(""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
