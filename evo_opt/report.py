"""End-of-search products: best schedule, final evaluation, summary and plots (also as Optuna artifacts).

Files in the run folder: ``best_schedule.json`` (and ``.txt`` table), ``summary.json``,
``summary.md``, ``schedule.html``, ``redundancy.html``, ``trajectory.html``; the HTML plots are
also uploaded as artifacts of the study so ``optuna-dashboard`` shows them
(``--artifact-dir runs/<study>/artifacts``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import optuna
import plotly.graph_objects as go
import torch
from optuna.artifacts import FileSystemArtifactStore, get_all_artifact_meta, upload_artifact
from optuna.trial import TrialState

from evo_opt.cli import Parser, count, output_folder, positive_int, threads, write_json
from evo_opt.flops import flops_report
from evo_opt.redundancy import heatmap
from evo_opt.schedule import Schedule
from evo_opt.workers import use_threads
from objectives.early_stopping import Q_BASE, VERIFICATIONS, stop_record
from samplers.fixed_cardinality import ITEMS_KEY


def schedule_heatmap(schedule: Schedule, title: str) -> go.Figure:
    fig = heatmap(schedule.mask().astype(float), title)
    fig.update_traces(colorscale=[[0, "#f4f4f4"], [1, "#1f3b73"]], showscale=False)
    return fig


def trajectory_figure(study: optuna.Study) -> go.Figure:
    """Best quick score per evaluated trial, formal evaluations and the stop point (paper Fig. A.6)."""
    done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)
    xs = list(range(1, len(done) + 1))
    best = np.maximum.accumulate([t.value for t in done]) if done else []
    position = {t.number: i + 1 for i, t in enumerate(done)}
    fig = go.Figure()
    fig.add_scatter(x=xs, y=[t.value for t in done], mode="markers", name="quick score", marker=dict(size=4, color="#9aa"))
    fig.add_scatter(x=xs, y=list(best), mode="lines", name="best quick score")
    ver = study.user_attrs.get(VERIFICATIONS, [])
    if ver:
        fig.add_scatter(x=[position.get(v["trial"]) for v in ver], y=[v["formal"] for v in ver], mode="markers",
                        name="formal evaluation", marker=dict(size=10, symbol=["star" if v["accepted"] else "x" for v in ver]))
    if Q_BASE in study.user_attrs:
        fig.add_hline(y=study.user_attrs[Q_BASE], line_dash="dash", annotation_text="q_base")
    stop = stop_record(study)
    if stop and stop.get("trial") in position:
        fig.add_vline(x=position[stop["trial"]], line_dash="dot", annotation_text="accepted")
    fig.update_layout(title=f"Search trajectory: {study.study_name}", xaxis_title="evaluated schedules", yaxis_title="score")
    return fig


def publish_files(study: optuna.Study, run_dir: Path, files: dict) -> None:
    """Write ``files`` ({file name: plotly figure (HTML) or data (JSON)}) into ``run_dir`` and upload each once as an
    artifact of the study (``optuna-dashboard ... --artifact-dir <run_dir>/artifacts`` lists them)."""
    store = FileSystemArtifactStore(str(run_dir / "artifacts"))
    (run_dir / "artifacts").mkdir(parents=True, exist_ok=True)
    uploaded = {meta.filename for meta in get_all_artifact_meta(study)}
    for name, content in files.items():
        if isinstance(content, go.Figure):
            content.write_html(run_dir / name, include_plotlyjs="cdn")
        else:
            write_json(run_dir / name, content, indent=None)
        if name not in uploaded:  # a rerun rewrites the files, not the artifacts
            upload_artifact(artifact_store=store, file_path=str(run_dir / name), study_or_trial=study)


def best_trial(study: optuna.Study):
    stop = stop_record(study)
    if stop and stop.get("reason") == "accepted":
        return study.trials[stop["trial"]]
    return study.best_trial


def write_study_report(study: optuna.Study, objective, run_dir: Path, final_eval: bool = True, log=print,
                       full_result: dict | None = None) -> dict:
    """``full_result``: the uncached policy's final evaluation made earlier (see :func:`matching_evaluation`)."""
    run_dir = Path(run_dir)
    trial = best_trial(study)
    schedule = Schedule.from_items(trial.user_attrs[ITEMS_KEY], objective.n_layers, objective.n_steps)
    schedule.save(run_dir / "best_schedule.json")
    (run_dir / "best_schedule.txt").write_text(schedule.to_table() + "\n")
    evaluated = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    summary = {
        "study": study.study_name, "task": objective.task, "k": schedule.k, "stop": stop_record(study),
        "q_base": study.user_attrs.get(Q_BASE), "verifications": study.user_attrs.get(VERIFICATIONS, []),
        "evaluated_schedules": len(evaluated), "best_trial": trial.number, "best_quick": trial.value,
        "search_wall_time_s": sum((t.duration.total_seconds() for t in evaluated if t.duration), 0.0),
        "threads": torch.get_num_threads(),
        **{k: v for k, v in flops_report(objective.policy.config, schedule).items() if k != "k"},
    }
    if final_eval:
        size = f"{objective.protocol.final_groups} x {objective.protocol.final_episodes}"
        if "final_uncached" not in study.user_attrs:
            if full_result is None:
                log(f"final evaluation of the uncached policy ({size}{_kept(objective, None, study)}) ...")
            study.set_user_attr("final_uncached", _brief(full_result or objective.final(None, study)))
        stored = study.user_attrs.get("final")
        if stored is None or stored.get("signature") != schedule.signature():  # a rerun does not evaluate it again
            log(f"final evaluation of trial {trial.number}'s schedule ({size}{_kept(objective, schedule, study)}) ...")
            stored = {"signature": schedule.signature(), "trial": trial.number, **_brief(objective.final(schedule, study))}
            study.set_user_attr("final", stored)
        summary["final"] = {k: v for k, v in stored.items() if k not in ("signature", "trial")}
        summary["final_uncached"] = study.user_attrs["final_uncached"]
        summary["retained"] = summary["final"]["mean_score"] / max(summary["final_uncached"]["mean_score"], 1e-9)
    write_json(run_dir / "summary.json", summary)
    (run_dir / "summary.md").write_text(_markdown(summary))
    publish_files(study, run_dir, {
        "schedule.html": schedule_heatmap(schedule, f"Best schedule (trial {trial.number}, K={schedule.k})"),
        "trajectory.html": trajectory_figure(study)})
    log(f"wrote {run_dir / 'summary.md'}")
    log(_markdown(summary))
    return summary


def _brief(result: dict) -> dict:
    keys = ("mean_score", "std_across_groups", "success_rate", "group_mean_scores", "ci95", "n_episodes", "wall_time_s")
    return {k: result[k] for k in keys}


def _kept(objective, schedule, study) -> str:
    n = objective.kept("final_groups", schedule, study)
    return f"; {n} seed group(s) kept from an interrupted run" if n else ""


def _markdown(s: dict) -> str:
    lines = [f"# {s['study']}", "",
             f"- stop: {s['stop']}", f"- evaluated schedules: {s['evaluated_schedules']}",
             f"- q_base (formal, uncached): {s['q_base']:.3f}" if s["q_base"] is not None else "- q_base: -",
             f"- best trial {s['best_trial']}: quick {s['best_quick']:.3f}, K={s['k']}, "
             f"{s['gflops_cached']:.3f} GFLOP vs {s['gflops_uncached']:.3f} uncached ({s['flops_ratio']:.2f}x)",
             f"- search wall time: {s['search_wall_time_s'] / 60:.1f} min"]
    for v in s["verifications"]:
        lines.append(f"- formal check trial {v['trial']}: quick {v['quick']:.3f}, formal {v['formal']:.3f} -> "
                     f"{'accepted' if v['accepted'] else 'rejected'}")
    if "final" in s:
        f, u = s["final"], s["final_uncached"]
        lines.append(f"- final {len(f['group_mean_scores'])}x{f['n_episodes'] // len(f['group_mean_scores'])}: schedule {f['mean_score']:.3f} ± {f['std_across_groups']:.3f}, "
                     f"uncached {u['mean_score']:.3f} ± {u['std_across_groups']:.3f} (retained {100 * s['retained']:.1f}%)")
    return "\n".join(lines) + "\n"


# ---- comparison of methods at one budget (issue: baselines and the paper's tables) ------------

FULL_PRECISION = "Full precision"  # the method row every other row is compared with

def step_similarity(policy, task: str, episodes: int = 2, max_queries: int = 16) -> np.ndarray:
    """Each unit's step-similarity matrix from uncached rollouts (BAC's input, the stress test's x axis)."""
    from evo_opt.baselines import unit_similarity
    from evo_opt.redundancy import collect

    return unit_similarity(collect(policy, task, n_episodes=episodes, max_queries=max_queries))


def method_schedules(policy, task: str, refreshes_per_unit: int, schedules: dict[str, str], bubble_units: int = 3):
    """The methods compared at budget M: name -> (schedule or None, DDIM steps or None).

    Full precision, EfficientVLA (uniform interval), BAC (DP over each unit's step similarity of
    recorded activations, bubbling union on the ``bubble_units`` most volatile units), every
    schedule file given (EVO and other searches), and DDIM with the step count whose FLOPs match
    the uniform schedule's (= M * B units' worth).
    """
    from evo_opt.baselines import bac, ddim_steps_matching, efficientvla

    cfg = policy.config
    L, T = cfg.n_layer, cfg.num_inference_steps
    uniform = efficientvla(L, T, refreshes_per_unit)
    similarity = step_similarity(policy, task)
    methods = {FULL_PRECISION: (None, None), f"EfficientVLA (M={refreshes_per_unit})": (uniform, None),
               f"BAC (M={refreshes_per_unit}, bubbling {bubble_units})": (bac(similarity, refreshes_per_unit, bubble_units), None)}
    for name, path in schedules.items():
        methods[name] = (Schedule.load(path, n_layers=L, n_steps=T).require_lattice(L, T), None)
    methods[f"DDIM ({ddim_steps_matching(cfg, uniform)} steps)"] = (None, ddim_steps_matching(cfg, uniform))
    return methods, similarity


def compare_methods(policy, task: str, methods: dict, episodes: int = 50, groups: int = 3, workers: int = 0,
                    done: dict | None = None, log=print) -> list[dict]:
    """Final-protocol evaluation (``groups`` x ``episodes`` on the test seeds) of every method.

    ``done`` maps a method name to an evaluation already made under this protocol (see
    :func:`matching_evaluation`), which is used instead of evaluating it again. A method whose
    schedule equals an earlier one's (e.g. a search that kept its EfficientVLA seed) takes that
    method's result: the evaluation is deterministic."""
    from dataclasses import replace

    from evo_opt.evaluate import evaluate
    from evo_opt.flops import reference_flops

    rows, by_schedule = [], {}
    full_gflops = reference_flops(policy.config) / 1e9
    for name, (schedule, ddim_steps) in methods.items():
        peer = policy.with_ddim(ddim_steps) if ddim_steps else policy
        signature = None if schedule is None else schedule.signature()
        same = by_schedule.get(signature)
        if done and name in done:
            result = done[name]
        elif same:
            log(f"{name}: the same schedule as {same[0]}, not evaluated again")
            result = same[1]
        else:
            result = evaluate(peer, task, episodes, groups, schedule=schedule, progress=False, workers=workers)
        if schedule is not None:
            by_schedule.setdefault(signature, (name, result))
            gflops, k = flops_report(policy.config, schedule)["gflops_cached"], schedule.k
        else:
            gflops = reference_flops(replace(policy.config, num_inference_steps=ddim_steps or policy.config.num_inference_steps)) / 1e9
            k = None
        row = {"method": name, "k": k, "ddim_steps": ddim_steps, "gflops": gflops, "flops_speedup": full_gflops / gflops,
               "schedule_signature": signature, **_brief(result)}
        rows.append(row)
        log(f"{name}: {row['mean_score']:.3f} ± {row['std_across_groups']:.3f}, success {row['success_rate']:.2f}, "
            f"{gflops:.3f} GFLOP ({row['flops_speedup']:.2f}x), {result['wall_time_s']:.0f} s")
    return rows


def matching_evaluation(path: str | Path, checkpoint: str, task: str, episodes: int, groups: int, workers: int,
                        batch_size: int | None = None, noise_seed: int = 0) -> dict:
    """A full-precision evaluation JSON (``python -m evo_opt.evaluate --out``) if it was made with
    this checkpoint's weights under this protocol (test seeds); otherwise ValueError naming what differs."""
    from evo_opt.checkpoint import weights_digest
    from evo_opt.evaluate import default_batch_size
    from evo_opt.tasks import get_task

    try:
        result = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it ({exc.strerror})") from None
    spec = get_task(task)
    batch_size = batch_size or default_batch_size(spec, episodes)
    expected = {"weights_sha256": weights_digest(checkpoint), "task": task, "schedule_k": None, "n_groups": groups,
                "n_episodes": groups * episodes, "seed_start": spec.test_seed_start, "noise_seed": noise_seed,
                "batch_size": batch_size, "workers": min(workers, batch_size)}

    def shown(key, value):  # digests by their first 12 hex digits
        return f"{value[:12]}..." if key == "weights_sha256" and isinstance(value, str) else repr(value)

    differ = [f"{key} {shown(key, result.get(key))} (here {shown(key, value)})"
              for key, value in expected.items() if result.get(key) != value]
    if differ:
        raise ValueError(f"{path} is not a full-precision evaluation of {checkpoint} under this protocol: {', '.join(differ)}")
    return result


def methods_markdown(rows: list[dict], task: str) -> str:
    full = rows[0]["mean_score"]
    lines = [f"| method ({task}) | K | GFLOP / query | FLOPs speed-up | score (mean ± std, {len(rows[0]['group_mean_scores'])} × {rows[0]['n_episodes'] // len(rows[0]['group_mean_scores'])}) | % of full | success |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['k'] or '-'} | {r['gflops']:.3f} | {r['flops_speedup']:.2f}× | "
                     f"{r['mean_score']:.3f} ± {r['std_across_groups']:.3f} | {100 * r['mean_score'] / max(full, 1e-9):.1f}% | "
                     f"{r['success_rate']:.2f} |")
    return "\n".join(lines) + "\n"


def schedule_table(schedules: dict[str, Schedule]) -> str:
    """Per unit, the steps each method refreshes (paper's schedule table)."""
    from evo_opt.schedule import unit_name

    names = list(schedules)
    any_schedule = next(iter(schedules.values()))
    lines = ["| unit | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for b in range(any_schedule.n_units):
        lines.append(f"| {unit_name(b)} | " + " | ".join(" ".join(map(str, s.steps_of(b))) for s in schedules.values()) + " |")
    return "\n".join(lines) + "\n"


def stress_test(policy, task: str, refreshes_per_unit: int, similarity: np.ndarray, episodes: int = 20,
                seed_start: int = 300000, workers: int = 0, log=print) -> dict:
    """Single-unit stress test (paper Fig. 3a): the uniform M pattern on one unit at a time, every
    other unit computed at every step; the score drop per unit, and its correlation with the
    unit's mean step similarity (Fig. 3b)."""
    from evo_opt.evaluate import evaluate
    from evo_opt.schedule import unit_name

    cfg = policy.config
    L, T = cfg.n_layer, cfg.num_inference_steps
    sparse = Schedule.uniform(L, T, refreshes_per_unit).steps_of(0)
    base = evaluate(policy, task, episodes, 1, seed_start=seed_start, progress=False, workers=workers)["mean_score"]
    drops = []
    for b in range(3 * L):
        positions = [(u, t) for u in range(3 * L) for t in (sparse if u == b else range(T))]
        score = evaluate(policy, task, episodes, 1, seed_start=seed_start, progress=False, workers=workers,
                         schedule=Schedule(positions, L, T))["mean_score"]
        drops.append(base - score)
        log(f"stress {unit_name(b)}: score {score:.3f} (drop {base - score:+.3f})")
    mean_similarity = similarity.mean(axis=(1, 2))
    return {"base": base, "episodes": episodes, "refreshes_per_unit": refreshes_per_unit, "drops": drops,
            "mean_similarity": mean_similarity.tolist(), "units": [unit_name(b) for b in range(3 * L)],
            "pearson": _pearson(mean_similarity, drops), "spearman": _pearson(_ranks(mean_similarity), _ranks(drops))}


def _pearson(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.std() == 0 or y.std() == 0:  # undefined (e.g. no unit's caching changed the score)
        return None
    return float(np.corrcoef(x, y)[0, 1])


def _ranks(x) -> np.ndarray:
    """Average ranks (ties share their mean rank), for Spearman's correlation."""
    x = np.asarray(x, float)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    for value in np.unique(x):
        ranks[x == value] = ranks[x == value].mean()
    return ranks


def stress_figures(stress: dict) -> dict[str, go.Figure]:
    bar = go.Figure(go.Bar(x=stress["units"], y=stress["drops"]))
    bar.update_layout(title=f"Single-unit stress test (uniform M={stress['refreshes_per_unit']} on one unit; "
                            f"{stress['episodes']} episodes)", xaxis_title="unit", yaxis_title="score drop")
    scatter = go.Figure(go.Scatter(x=stress["mean_similarity"], y=stress["drops"], mode="markers+text",
                                   text=stress["units"], textposition="top center"))
    scatter.update_layout(title=f"Feature similarity vs task sensitivity (Pearson {_fmt(stress['pearson'])}, "
                                f"Spearman {_fmt(stress['spearman'])})",
                          xaxis_title="mean step similarity of the unit", yaxis_title="score drop when cached")
    return {"stress_test": bar, "similarity_vs_sensitivity": scatter}


def write_figure(fig: go.Figure, path_stem: Path) -> list[str]:
    """HTML always; PNG too where plotly's image export (kaleido) works on this machine."""
    written = [str(path_stem.with_suffix(".html"))]
    fig.write_html(written[0], include_plotlyjs="cdn")
    try:
        fig.write_image(str(path_stem.with_suffix(".png")), scale=2)
        written.append(str(path_stem.with_suffix(".png")))
    except Exception as exc:  # kaleido or its browser missing: HTML only
        print(f"warning: {path_stem}.png not written ({type(exc).__name__}: {exc}); HTML only")
    return written


def draw_schedules(schedules: dict[str, Schedule], folder: Path) -> list[str]:
    """One unit x step heatmap per named schedule."""
    return [f for name, schedule in schedules.items()
            for f in write_figure(schedule_heatmap(schedule, f"{name}: K={schedule.k}"), folder / f"schedule_{_slug(name)}")]


def draw_stress(stress: dict, folder: Path) -> list[str]:
    """The stress-test bars and the similarity-vs-sensitivity scatter."""
    return [f for name, fig in stress_figures(stress).items() for f in write_figure(fig, folder / name)]


def redraw(folder: Path) -> list[str]:
    """Draw a report folder's figures again from its JSON (methods.json, ablation.json): no rollouts."""
    methods, ablation = folder / "methods.json", folder / "ablation.json"
    if not (methods.exists() or ablation.exists()):
        raise ValueError(f"{folder} holds no methods.json or ablation.json to draw from")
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
    return written


# ---- ablations: finished searches side by side -------------------------------------------------

def ablation_rows(run_dirs: dict[str, str]) -> list[dict]:
    """One row per finished search (its run folder's ``summary.json``): evaluations to target (or
    best quick score at the cap), hours of its rollout evaluations (summed trial wall time x torch
    threads: CPU-hours when the search had its cores to itself) and its final 3 x 50 score."""
    rows = []
    for name, run_dir in run_dirs.items():
        path = Path(run_dir) / "summary.json"
        if not path.is_file():
            raise ValueError(f"no finished search in {run_dir} (missing {path})")
        s = json.loads(path.read_text())
        stop = s.get("stop") or {}
        accepted = stop.get("reason") == "accepted"
        final, uncached = s.get("final"), s.get("final_uncached")
        threads = s.get("threads") or 1
        acceptance = next((v for v in s["verifications"] if v["accepted"]), None)
        study = optuna.load_study(study_name=s["study"], storage=f"sqlite:///{Path(run_dir) / 'study.db'}")
        done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)
        rows.append({"name": name, "study": s["study"], "run_dir": str(run_dir), "accepted": accepted,
                     "evaluations": s["evaluated_schedules"],
                     "steps_to_target": acceptance and acceptance["evaluations_before"],
                     "accepted_quick": acceptance and acceptance["quick"],
                     "formal_checks": len(s["verifications"]), "best_quick": s["best_quick"], "q_base": s["q_base"],
                     "eval_hours": s["search_wall_time_s"] * threads / 3600, "gflops": s["gflops_cached"],
                     "final": final and final["mean_score"], "final_std": final and final["std_across_groups"],
                     "retained": s.get("retained"), "final_uncached": uncached and uncached["mean_score"],
                     # best quick score after each evaluated schedule: the trajectory figure
                     "best_so_far": np.maximum.accumulate([t.value for t in done]).round(4).tolist()})
    return rows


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


def trajectories_figure(rows: list[dict]) -> go.Figure:
    """Best quick score against evaluated schedules for the searches of ``ablation_rows``, with their acceptances."""
    fig = go.Figure()
    for r in rows:
        fig.add_scatter(x=list(range(1, len(r["best_so_far"]) + 1)), y=r["best_so_far"], mode="lines", name=r["name"])
        if r["accepted"]:
            fig.add_scatter(x=[r["steps_to_target"]], y=[r["accepted_quick"]], mode="markers", showlegend=False,
                            marker=dict(symbol="star", size=12), name=f"{r['name']}: accepted")
    fig.add_hline(y=rows[-1]["q_base"], line_dash="dash", annotation_text="q_base")
    fig.update_layout(title="Search trajectories (best quick score; star: accepted by formal evaluation)",
                      xaxis_title="evaluated schedules", yaxis_title="best quick score")
    return fig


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
    import sys

    from evo_opt.checkpoint import checkpoint_task, load_policy

    parser = Parser(description="Compare cache-schedule methods at one budget: tables and figures.")
    parser.add_argument("--checkpoint", default="checkpoints/pusht")
    parser.add_argument("--task", default=None, help="task name (default: the checkpoint's)")
    parser.add_argument("--m", type=positive_int, default=8, help="refreshes per unit (K = M x 24)")
    parser.add_argument("--schedule", action="append", default=[], metavar="NAME=FILE",
                        help="a searched schedule to compare (e.g. 'EVO=runs/pusht_m8-evo/best_schedule.json'); repeatable")
    parser.add_argument("--episodes", type=positive_int, default=50)
    parser.add_argument("--groups", type=positive_int, default=3)
    parser.add_argument("--bubble-units", type=positive_int, default=3)
    parser.add_argument("--stress-episodes", type=count, default=0, help="run the single-unit stress test with this many episodes")
    parser.add_argument("--workers", type=count, default=0, help="env worker processes per evaluation")
    parser.add_argument("--threads", type=threads, default="auto", help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    parser.add_argument("--full-result", metavar="JSON",
                        help="use this full-precision evaluation (python -m evo_opt.evaluate --out) of the same checkpoint "
                             "and protocol instead of evaluating full precision again")
    parser.add_argument("--study", action="append", default=[], metavar="NAME=RUN_DIR",
                        help="a finished search's run folder for the ablation table and trajectories; repeatable")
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
    use_threads(args.threads)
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
        named, studies, latency = _pairs(args.schedule), _pairs(args.study), _pairs(args.latency)
        ablation = ablation_rows(studies) if studies else None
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
        tables = {"ablation.md": ablation_markdown(ablation)} | tables
    for name, table in tables.items():
        if table:
            out.mkdir(parents=True, exist_ok=True)
            (out / name).write_text(table)
            print(table)
    if args.skip_methods:
        return 0
    try:
        policy = load_policy(args.checkpoint)
        args.task = args.task or checkpoint_task(args.checkpoint) or "pusht"
        done = {FULL_PRECISION: matching_evaluation(args.full_result, args.checkpoint, args.task, args.episodes,
                                                    args.groups, args.workers)} if args.full_result else {}
        methods, similarity = method_schedules(policy, args.task, args.m, named, args.bubble_units)
    except ValueError as exc:  # includes ScheduleError, CheckpointError and bad JSON
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = compare_methods(policy, args.task, methods, args.episodes, args.groups, args.workers, done)
    schedules = {name: s for name, (s, _) in methods.items() if s is not None}
    result = {"task": args.task, "checkpoint": args.checkpoint, "m": args.m, "command": command,
              "rows": rows, "schedules": {n: s.to_dict() for n, s in schedules.items()}}
    for name, schedule in schedules.items():  # JSON too, for python -m evo_opt.latency --schedule
        schedule.save(out / f"schedule_{_slug(name)}.json")
    draw_schedules(schedules, out)
    if args.stress_episodes:
        result["stress"] = stress_test(policy, args.task, args.m, similarity, args.stress_episodes, workers=args.workers)
        draw_stress(result["stress"], out)
    write_methods(result, out)
    return 0


def write_methods(result: dict, out: Path) -> None:
    """methods.json and methods.md (methods table, schedule table, stress-test correlation) of one comparison."""
    schedules = {name: Schedule.from_dict(d) for name, d in result["schedules"].items()}
    markdown = methods_markdown(result["rows"], result["task"]) + "\n" + schedule_table(schedules)
    if "stress" in result:
        s = result["stress"]
        markdown += (f"\nSingle-unit stress test ({s['episodes']} episodes, base {s['base']:.3f}): correlation of a unit's "
                     f"mean step similarity with its score drop: Pearson {_fmt(s['pearson'])}, Spearman {_fmt(s['spearman'])}\n")
    write_json(out / "methods.json", result)
    (out / "methods.md").write_text(markdown)
    print(markdown)


def add_stress(out: Path, checkpoint: str, episodes: int, workers: int, command: str) -> dict:
    """Run the single-unit stress test for a finished comparison (``out/methods.json``) and add it
    there, without evaluating its methods again."""
    from evo_opt.checkpoint import load_policy

    path = out / "methods.json"
    try:
        result = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it ({exc.strerror}); run the comparison first") from None
    if result["checkpoint"] != checkpoint:
        raise ValueError(f"{path} compares {result['checkpoint']}, not {checkpoint}")
    policy = load_policy(checkpoint)
    similarity = step_similarity(policy, result["task"])
    result["stress"] = stress_test(policy, result["task"], result["m"], similarity, episodes, workers=workers)
    result["stress_command"] = command
    draw_stress(result["stress"], out)
    write_methods(result, out)
    return result


def _pairs(items: list[str]) -> dict[str, str]:
    """NAME=PATH arguments (the name may contain '='; the path is after the last one), paths checked."""
    pairs = {}
    for item in items:
        name, sep, path = item.rpartition("=")
        if not sep or not name:
            raise ValueError(f"expected NAME=PATH, got {item!r}")
        if not Path(path).exists():
            raise ValueError(f"{name}: no such file or folder {path!r}")
        pairs[name] = path
    return pairs


def _fmt(value) -> str:
    return "undefined" if value is None else f"{value:.2f}"


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.split(" (")[0]).lower()


if __name__ == "__main__":
    raise SystemExit(main())
