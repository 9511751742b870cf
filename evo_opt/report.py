"""``python -m evo_opt.report --out DIR ...``: the project's result tables and figures from its evaluations and searches
(:mod:`evo_opt.analysis.report`): the method comparison at one budget, the ablation of finished searches, the
wall-clock and summary tables, and the figures again from their JSON (``--redraw``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from evo_opt.analysis.methods import FULL_PRECISION, add_stress, method_schedules, run_comparison, time_methods
from evo_opt.analysis.report import ablation_markdown, ablation_rows, latency_markdown, recorded_rows, redraw, summary_markdown, to_target_markdown
from evo_opt.common.arguments import MAX_EPISODE_STEPS_HELP, Parser, count, episodes, output_folder, positive_int, threads
from evo_opt.common.files import write_json, write_text
from evo_opt.common.workers import use_threads
from evo_opt.objectives.protocol import Protocol
from evo_opt.policy.checkpoint import checkpoint_task, load_policy
from evo_opt.search.figures import trajectories_figure, write_figure
from evo_opt.search.results import matching_evaluation
from evo_opt.search.run_folder import load_run_study, run_record
from evo_opt.sim.env_groups import check_episode_steps
from evo_opt.sim.tasks import get_task


def parser() -> Parser:
    """The options of ``python -m evo_opt.report``."""
    parser = Parser(description="Compare cache-schedule methods at one budget: tables and figures.")
    parser.add_argument("--checkpoint", default=None, help="policy folder (default: --run's, else checkpoints/pusht)")
    parser.add_argument("--task", default=None, help="task name (default: the checkpoint's)")
    parser.add_argument("--m", type=positive_int, default=None, help="refreshes per unit (K = M x 24; default: --run's, else 8)")
    parser.add_argument("--run", metavar="RUN_DIR",
                        help="a finished search (python -m evo_opt.run): compare at its budget, on its checkpoint, "
                             "with its best schedule as EVO")
    parser.add_argument("--schedule", action="append", default=[], metavar="NAME=FILE",
                        help="a searched schedule to compare (e.g. 'EVO=runs/pusht_m8-evo/best_schedule.json'); repeatable")
    parser.add_argument("--episodes", type=episodes, default=50)
    parser.add_argument("--groups", type=episodes, default=3)
    parser.add_argument("--max-episode-steps", type=positive_int, default=None, help=MAX_EPISODE_STEPS_HELP)
    parser.add_argument("--bubble-units", type=positive_int, default=3)
    parser.add_argument("--stress-episodes", type=count, default=0, help="run the single-unit stress test with this many episodes")
    parser.add_argument("--workers", type=count, default=None,
                        help="env worker processes per evaluation (default: 2 for robosuite, whose stepping dominates, else 0)")
    parser.add_argument("--time-latency", action="store_true",
                        help="then run the latency protocol (1 torch thread) for every cached method and DDIM: latency.md")
    parser.add_argument("--threads", type=threads, default="auto", help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    parser.add_argument("--full-result", metavar="JSON",
                        help="use this full-precision evaluation (python -m evo_opt.evaluate --out) of the same checkpoint "
                             "and protocol instead of evaluating full precision again")
    parser.add_argument("--study", action="append", default=[], metavar="NAME=RUN_DIR",
                        help="a finished search's run folder for the ablation table and trajectories; repeatable, and "
                             "searches of one NAME (e.g. search seeds) get a table of evaluations to target (to_target.md)")
    parser.add_argument("--rows", action="append", default=[], metavar="JSON",
                        help="an earlier report's ablation.json: its searches' rows join --study's (their run folders "
                             "may be gone); repeatable")
    parser.add_argument("--latency", action="append", default=[], metavar="NAME=JSON",
                        help="a python -m evo_opt.latency --json file for the wall-clock table; repeatable")
    parser.add_argument("--summary", action="append", default=[], metavar="TASK=JSON",
                        help="a task's methods.json, for the table of all tasks (summary.md in --out)")
    parser.add_argument("--skip-methods", action="store_true", help="only the tables of --study, --latency and --summary (no evaluations)")
    parser.add_argument("--stress-only", action="store_true",
                        help="only run the stress test (--stress-episodes) and add it to --out's methods.json")
    parser.add_argument("--redraw", action="store_true", help="only draw the figures of --out again from its JSON files")
    parser.add_argument("--out", required=True, type=output_folder, help="folder for the JSON, Markdown and figures")
    return parser


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    # imported once the options are parsed: --help and a bad option answer before torch loads
    try:
        if args.run:
            _take_run(args)
    except (ValueError, KeyError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.checkpoint, args.m = args.checkpoint or "checkpoints/pusht", args.m or 8
    use_threads(args.threads)
    if args.workers is None:
        args.workers = 0 if (args.task or checkpoint_task(args.checkpoint) or "pusht") == "pusht" else 2
    if args.redraw:
        try:
            print("\n".join(redraw(Path(args.out))))
        except (ValueError, KeyError, json.JSONDecodeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    out = Path(args.out)
    command = "python -m evo_opt.report " + " ".join(argv or sys.argv[1:])
    if args.stress_only:
        try:
            if args.stress_episodes <= 0:
                raise ValueError("--stress-only needs --stress-episodes N (N > 0)")
            add_stress(out, args.checkpoint, args.stress_episodes, args.workers, command)
        except (ValueError, KeyError, json.JSONDecodeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    named = _tables(args, out)
    if named is None:
        return 2
    if args.skip_methods:
        return 0
    try:
        policy = load_policy(args.checkpoint)
        args.task = args.task or policy.source.task or "pusht"
        check_episode_steps(get_task(args.task), args.max_episode_steps)
        played = Protocol(final_episodes=args.episodes, final_groups=args.groups, env_workers=args.workers,
                          max_episode_steps=args.max_episode_steps)  # as run_comparison plays full precision
        done = {FULL_PRECISION: matching_evaluation(args.full_result, policy.source, args.task, played)} if args.full_result else {}
        methods, similarity = method_schedules(policy, args.task, args.m, named, args.bubble_units)
    except ValueError as exc:  # includes ScheduleError, CheckpointError and bad JSON
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run_comparison(policy, args.checkpoint, args.task, args.m, methods, similarity, out, command, args.episodes,
                   args.groups, args.workers, done, args.stress_episodes, args.max_episode_steps)
    if args.time_latency:
        table = latency_markdown(time_methods(out, args.checkpoint))
        write_text(out / "latency.md", table)
        print(table)
    return 0


def _tables(args, out: Path) -> dict[str, str] | None:
    """The tables of --study, --rows, --latency and --summary written into ``out`` and shown; the named schedules
    (--schedule), or None after a one-line error."""
    try:
        named, latency = _pairs(args.schedule), _pairs(args.latency)
        ablation = recorded_rows(args.rows, ablation_rows(_pair_list(args.study)))
        latency_table = latency_markdown(latency) if latency else None
        summary_table = summary_markdown(_pairs(args.summary)) if args.summary else None
    except (ValueError, KeyError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
    tables = {"latency.md": latency_table, "summary.md": summary_table}
    if ablation:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "ablation.json", ablation)
        write_figure(trajectories_figure(ablation), out / "trajectories")
        tables = {"ablation.md": ablation_markdown(ablation), "to_target.md": to_target_markdown(ablation)} | tables
    for name, table in tables.items():
        if table:
            out.mkdir(parents=True, exist_ok=True)
            write_text(out / name, table)
            print(table)
    return named


def _take_run(args) -> None:
    """Fill --checkpoint, --task, --m and the EVO schedule from a finished search's run folder (refusing a search
    on another lattice than the policy's own, or an explicit option that disagrees with the run's)."""
    run = Path(args.run)
    record, settings = run_record(run), load_run_study(run).user_attrs.get("settings")
    best = run / "best_schedule.json"
    if settings is None or not best.is_file():
        raise ValueError(f"{run}: the search has not finished (no settings in its study, or no best_schedule.json)")
    if settings["study"].get("ddim_steps") is not None:
        raise ValueError(f"{run}: its search ran on a DDIM lattice; the comparison runs on the policy's own steps")
    m = settings["study"]["refreshes_per_unit"]
    for option, value in (("checkpoint", record["checkpoint"]), ("task", settings["study"]["task"]), ("m", m)):
        if getattr(args, option) not in (None, value):
            raise ValueError(f"--{option} {getattr(args, option)} differs from the run's {value} ({run / 'run.json'})")
        setattr(args, option, value)
    args.schedule = [f"EVO={best}", *args.schedule]


def _pair_list(items: list[str]) -> list[tuple[str, str]]:
    """NAME=PATH arguments (the name may contain '='; the path is after the last one), paths checked."""
    pairs = []
    for item in items:
        name, sep, path = item.rpartition("=")
        if not sep or not name:
            raise ValueError(f"expected NAME=PATH, got {item!r}")
        if not Path(path).exists():
            raise ValueError(f"{name}: no such file or folder {path!r}")
        pairs.append((name, path))
    return pairs


def _pairs(items: list[str]) -> dict[str, str]:
    """As :func:`_pair_list`, one path per name (the last given)."""
    return dict(_pair_list(items))


if __name__ == "__main__":
    raise SystemExit(main())
