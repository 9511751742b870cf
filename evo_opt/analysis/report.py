"""``python -m evo_opt.report``: the project's result tables and figures from its evaluations and searches.

* the method comparison at one budget (``--checkpoint``, ``--m``, ``--schedule NAME=FILE``: evo_opt.analysis.methods),
  or at a finished search's budget with its best schedule as EVO (``--run RUN_DIR``, read from its run.json),
  and its single-unit stress test (``--stress-episodes``, ``--stress-only``);
* the ablation of finished searches (``--study NAME=RUN_DIR``), the wall-clock table (``--latency NAME=JSON``)
  and the main table over tasks (``--summary TASK=JSON``), with ``--skip-methods`` to evaluate nothing;
* ``--redraw``: the figures of ``--out`` again from its JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from optuna.trial import TrialState

from evo_opt.common.arguments import MAX_EPISODE_STEPS_HELP, Parser, count, episodes, output_folder, positive_int, threads

from evo_opt.common.files import write_json, write_text
from evo_opt.search.figures import trajectories_figure, write_figure
from evo_opt.analysis.methods import FULL_PRECISION, add_stress, draw_schedules, draw_stress, method_schedules, run_comparison
from evo_opt.search.results import matching_evaluation
from evo_opt.search.run_folder import load_run_study
from evo_opt.policy.schedule import Schedule
from evo_opt.common.workers import use_threads


def redraw(folder: Path) -> list[str]:
    """Draw a folder's figures again from its JSON, no rollouts: a comparison (methods.json), an ablation
    (ablation.json), a frontier (frontier.json) and redundancy priors (``<task>_redundancy.json``)."""
    from evo_opt.analysis.frontier_outputs import figure as frontier_figure
    from evo_opt.search.redundancy import prior_figure

    methods, ablation, frontier = folder / "methods.json", folder / "ablation.json", folder / "frontier.json"
    priors = sorted(folder.glob("*_redundancy.json"))
    if not (methods.exists() or ablation.exists() or frontier.exists() or priors):
        raise ValueError(f"{folder} holds no methods.json, ablation.json, frontier.json or *_redundancy.json to draw from")
    written = []
    if methods.exists():
        result = json.loads(methods.read_text())
        written += draw_schedules({name: Schedule.from_dict(d) for name, d in result["schedules"].items()}, folder)
        if "stress" in result:
            written += draw_stress(result["stress"], folder)
    if ablation.exists():
        rows = json.loads(ablation.read_text())
        if all("best_so_far" in r for r in rows):
            written += write_figure(trajectories_figure(rows), folder / "trajectories")
        else:  # written before the rows carried their trajectories
            print(f"warning: {ablation} has no trajectories; rerun its --study report to draw them")
    if frontier.exists():
        written += write_figure(frontier_figure(json.loads(frontier.read_text())), folder / "frontier")
    for path in priors:
        prior = json.loads(path.read_text())
        written += write_figure(prior_figure(prior, prior["task"]), path.with_suffix(""))
    return written


# ---- ablations: finished searches side by side -------------------------------------------------


def ablation_rows(run_dirs: list[tuple[str, str]]) -> list[dict]:
    """One row per finished search, given as (name, run folder): from its ``summary.json``, evaluations to
    target (or best quick score at the cap), hours of its rollout evaluations (summed trial wall time x torch
    threads: CPU-hours when the search had its cores to itself) and its final 3 x 50 score. Searches may share
    a name (e.g. one method's search seeds): :func:`to_target_markdown` summarises them."""
    rows = []
    for name, run_dir in run_dirs:
        path = Path(run_dir) / "summary.json"
        if not path.is_file():
            raise ValueError(f"no finished search in {run_dir} (missing {path})")
        s = json.loads(path.read_text())
        stop = s.get("stop") or {}
        accepted = stop.get("reason") == "accepted"
        final, uncached = s.get("final"), s.get("final_uncached")
        threads = s.get("threads") or 1
        acceptance = next((v for v in s["verifications"] if v["accepted"]), None)
        study = load_run_study(run_dir)
        done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)
        rows.append({"name": name, "study": s["study"], "run_dir": str(run_dir), "accepted": accepted,
                     "seed": (study.user_attrs.get("settings") or {}).get("seed"),
                     "evaluations": s["evaluated_schedules"], "wall_s": s["search_wall_time_s"],
                     "steps_to_target": acceptance and acceptance["evaluations_before"],
                     "accepted_quick": acceptance and acceptance["quick"],
                     "formal_checks": len(s["verifications"]), "best_quick": s["best_quick"], "q_base": s["q_base"],
                     "eval_hours": s["search_wall_time_s"] * threads / 3600, "gflops": s["gflops_cached"],
                     "final": final and final["mean_score"], "final_std": final and final["std_across_groups"],
                     "retained": s.get("retained"), "final_uncached": uncached and uncached["mean_score"],
                     # best quick score after each evaluated schedule: the trajectory figure
                     "best_so_far": np.maximum.accumulate([t.value for t in done]).round(4).tolist()})
    return rows


def recorded_rows(files: list[str], rows: list[dict]) -> list[dict]:
    """Rows of searches reported before (``ablation.json`` of an earlier report, e.g. searches whose run folders
    went with another machine), then ``rows``; a search given twice is refused."""
    missing = [file for file in files if not Path(file).is_file()]
    if missing:
        raise ValueError(f"--rows: no such file {', '.join(missing)}")
    recorded = [row for file in files for row in json.loads(Path(file).read_text())]
    studies = [r["study"] for r in recorded + rows]
    if twice := sorted({s for s in studies if studies.count(s) > 1}):
        raise ValueError(f"search {', '.join(twice)} given more than once (--rows and --study)")
    return recorded + rows


def ablation_markdown(rows: list[dict]) -> str:
    """The ablation table; when the searches evaluated different numbers of schedules, a column
    compares their best quick scores at the smallest of those budgets."""
    budgets = {len(r.get("best_so_far", ())) for r in rows}  # rows written before trajectories have none
    budget = min(budgets) if len(budgets) > 1 and min(budgets) else None
    at_budget = [f"best quick in the first {budget}"] if budget else []
    header = ["search", "search steps to target", "evaluated schedules", "formal checks", "best quick", *at_budget,
              "evaluation hours", "final score (3 × 50)", "% of full"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        target = r["steps_to_target"] if r["accepted"] else f"not reached (cap {r['evaluations']})"
        final = "-" if r["final"] is None else f"{r['final']:.3f} ± {r['final_std']:.3f}"
        kept = "-" if r["retained"] is None else f"{100 * r['retained']:.1f}%"
        early = [f"{r['best_so_far'][budget - 1]:.3f}"] if budget else []
        cells = [r["name"], target, r["evaluations"], r["formal_checks"], f"{r['best_quick']:.3f}", *early,
                 f"{r['eval_hours']:.2f}", final, kept]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines) + "\n"


def to_target_markdown(rows: list[dict]) -> str | None:
    """Evaluations to an accepted schedule per search name, over its searches (a search that stopped at its cap
    counts as the cap): median and range, each search's count and its quick evaluations' wall time. None when
    no name has more than one search."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["name"], []).append(r)
    if all(len(g) == 1 for g in groups.values()):
        return None
    header = ["search", "searches", "accepted", "evaluations to target: median [min, max]", "each search (seed: evaluations)",
              "quick evaluations' wall time, min: median [min, max]"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, group in groups.items():
        counts = [r["steps_to_target"] if r["accepted"] else r["evaluations"] for r in group]
        minutes = [r["wall_s"] / 60 for r in group]
        each = ", ".join(f"{r['seed']}: {n}" + ("" if r["accepted"] else " (cap)") for r, n in zip(group, counts))
        cells = [name, len(group), sum(r["accepted"] for r in group),
                 f"{np.median(counts):g} [{min(counts)}, {max(counts)}]", each,
                 f"{np.median(minutes):.1f} [{min(minutes):.1f}, {max(minutes):.1f}]"]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines) + "\n"


def latency_markdown(files: dict[str, str]) -> str:
    """The paper's wall-clock table from ``python -m evo_opt.latency --json`` files: per method,
    full vs cached (or DDIM) ms and Hz at batch 1, and the measured speed-up."""
    lines = ["| method | GFLOP / query | full: mean ms (Hz) | method: mean ms (Hz) | median ms full / method | speed-up (mean) |",
             "|---|---|---|---|---|---|"]
    results = {name: json.loads(Path(path).read_text()) for name, path in files.items()}
    for name, r in results.items():
        u, c = r["uncached"], r["cached"]
        lines.append(f"| {name} | {r['gflops_cached']:.3f} | {u['mean_ms']:.1f} ({u['hz']:.1f}) | {c['mean_ms']:.1f} ({c['hz']:.1f}) | "
                     f"{u['median_ms']:.1f} / {c['median_ms']:.1f} | {r['speedup_mean']:.2f}× |")
    first = next(iter(results.values()))
    return "\n".join(lines) + (f"\n\nBatch {first['batch']}, {first['warmup']} warm-up + {first['iters']} timed calls × "
                               f"{first['processes']} fresh processes, {first['threads']} torch thread(s), {first['device']}.\n")


def summary_markdown(files: dict[str, str]) -> str:
    """The paper's main table from several tasks' ``methods.json``: per method, each task's score
    (mean ± std over the seed groups), the average score and share of full precision over the
    tasks it ran on, and its mean GFLOP per query and FLOPs speed-up."""
    results = {task: json.loads(Path(path).read_text()) for task, path in files.items()}
    tasks = list(results)
    by_method: dict[str, dict[str, dict]] = {}
    for task, result in results.items():
        for row in result["rows"]:
            by_method.setdefault(row["method"], {})[task] = row
    full = by_method.get(FULL_PRECISION, {})
    lines = ["| method | " + " | ".join(tasks) + " | AVG | AVG % of full | GFLOP / query | FLOPs speed-up |",
             "|---|" + "---|" * (len(tasks) + 4)]
    for method, rows in by_method.items():
        cells = [f"{rows[t]['mean_score']:.3f} ± {rows[t]['std_across_groups']:.3f}" if t in rows else "-" for t in tasks]
        ran = [t for t in tasks if t in rows]
        kept = [rows[t]["mean_score"] / full[t]["mean_score"] for t in ran if t in full and full[t]["mean_score"] > 0]
        avg_kept = f"{100 * np.mean(kept):.1f}%" if len(kept) == len(ran) else "-"
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {np.mean([rows[t]['mean_score'] for t in ran]):.3f} | {avg_kept} | "
                     f"{np.mean([rows[t]['gflops'] for t in ran]):.3f} | {np.mean([rows[t]['flops_speedup'] for t in ran]):.2f}× |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from evo_opt.policy.checkpoint import checkpoint_task, load_policy
    from evo_opt.sim.env_groups import check_episode_steps
    from evo_opt.sim.tasks import get_task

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
    args = parser.parse_args(argv)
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
    try:
        named, latency = _pairs(args.schedule), _pairs(args.latency)
        ablation = recorded_rows(args.rows, ablation_rows(_pair_list(args.study)))
        latency_table = latency_markdown(latency) if latency else None
        summary_table = summary_markdown(_pairs(args.summary)) if args.summary else None
    except (ValueError, KeyError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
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
    if args.skip_methods:
        return 0
    try:
        policy = load_policy(args.checkpoint)
        args.task = args.task or checkpoint_task(args.checkpoint) or "pusht"
        check_episode_steps(get_task(args.task), args.max_episode_steps)
        done = {FULL_PRECISION: matching_evaluation(args.full_result, args.checkpoint, args.task, args.episodes, args.groups,
                                                    args.workers, max_episode_steps=args.max_episode_steps)} if args.full_result else {}
        methods, similarity = method_schedules(policy, args.task, args.m, named, args.bubble_units)
    except ValueError as exc:  # includes ScheduleError, CheckpointError and bad JSON
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run_comparison(policy, args.checkpoint, args.task, args.m, methods, similarity, out, command, args.episodes,
                   args.groups, args.workers, done, args.stress_episodes, args.max_episode_steps)
    if args.time_latency:
        from evo_opt.analysis.methods import time_methods

        table = latency_markdown(time_methods(out, args.checkpoint))
        write_text(out / "latency.md", table)
        print(table)
    return 0


def _take_run(args) -> None:
    """Fill --checkpoint, --task, --m and the EVO schedule from a finished search's run folder (refusing a search
    on another lattice than the policy's own, or an explicit option that disagrees with the run's)."""
    from evo_opt.search.run_folder import run_record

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
