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
from pathlib import Path

import numpy as np
from optuna.trial import TrialState

from evo_opt.analysis.frontier_outputs import figure as frontier_figure
from evo_opt.analysis.methods import FULL_PRECISION, draw_schedules, draw_stress
from evo_opt.policy.schedule import Schedule
from evo_opt.search.figures import trajectories_figure, write_figure
from evo_opt.search.run_folder import load_run_study


def redraw(folder: Path) -> list[str]:
    """Draw a folder's figures again from its JSON, no rollouts: a comparison (methods.json), an ablation
    (ablation.json), a frontier (frontier.json) and redundancy priors (``<task>_redundancy.json``)."""
    # imported here: report loads without torch, so the commands importing it start fast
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
