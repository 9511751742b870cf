"""The end of one search: its best schedule, final evaluation, summary and plots (also as Optuna artifacts).

Files in the run folder: ``best_schedule.json`` (and ``.txt`` table), ``summary.json``,
``summary.md``, ``schedule.html``, ``redundancy.html``, ``trajectory.html``; the HTML plots are
also uploaded as artifacts of the study so ``optuna-dashboard`` shows them
(``--artifact-dir runs/<study>/artifacts``).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import optuna
import plotly.graph_objects as go
import torch
from optuna.trial import TrialState

from evo_opt.common.files import write_atomically, write_json, write_text
from evo_opt.search.figures import schedule_heatmap
from evo_opt.policy.flops import flops_report
from evo_opt.common.paired import held_out, percent_bounds
from evo_opt.search.results import brief
from evo_opt.search.run_folder import upload_once
from evo_opt.objectives.early_stopping import Q_BASE, TargetEarlyStopping, confirmations, stop_record, verifications
from evo_opt.objectives.paired_acceptance import SCREEN_KEY
from evo_opt.objectives.trial_schedule import schedule_of


def trajectory_figure(study: optuna.Study) -> go.Figure:
    """Best quick score per evaluated trial, formal evaluations and the stop point (paper Fig. A.6)."""
    done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)
    xs = list(range(1, len(done) + 1))
    best = np.maximum.accumulate([t.value for t in done]) if done else []
    position = {t.number: i + 1 for i, t in enumerate(done)}
    fig = go.Figure()
    fig.add_scatter(x=xs, y=[t.value for t in done], mode="markers", name="trial value",
                    marker=dict(size=4, color="#9aa"))
    fig.add_scatter(x=xs, y=list(best), mode="lines", name="best so far")
    ver = verifications(study)
    paired = any("decision" in v for v in ver)  # acceptance=paired: values and certificates are retained fractions
    if ver:
        fig.add_scatter(x=[position.get(v["trial"]) for v in ver],
                        y=[v["decision"]["retained"] if paired else v["formal"] for v in ver], mode="markers",
                        name="paired certificate" if paired else "formal evaluation",
                        marker=dict(size=10, symbol=["star" if v["accepted"] else "x" for v in ver]),
                        error_y=dict(type="data", symmetric=False, array=[min(v["decision"]["hi"], 2) - v["decision"]["retained"] for v in ver],
                                     arrayminus=[v["decision"]["retained"] - v["decision"]["lo"] for v in ver]) if paired else None)
    if paired:
        fig.add_hline(y=1 - ver[0]["decision"]["margin"], line_dash="dash", annotation_text="margin")
    elif Q_BASE in study.user_attrs:
        fig.add_hline(y=study.user_attrs[Q_BASE], line_dash="dash", annotation_text="q_base")
    stop = stop_record(study)
    if stop and stop.get("trial") in position:
        fig.add_vline(x=position[stop["trial"]], line_dash="dot", annotation_text="accepted")
    fig.update_layout(title=f"Search trajectory: {study.study_name}", xaxis_title="evaluated schedules",
                      yaxis_title="retained (paired)" if paired else "score", legend=dict(orientation="h", y=-0.2))
    return fig


def publish_files(study: optuna.Study, run_dir: Path, files: dict) -> None:
    """Write ``files`` ({file name: plotly figure (HTML) or data (JSON)}) into ``run_dir`` and upload each once as an
    artifact of the study (``optuna-dashboard ... --artifact-dir <run_dir>/artifacts`` lists them)."""
    for name, content in files.items():
        if isinstance(content, go.Figure):
            write_atomically(run_dir / name, lambda p, c=content: c.write_html(p, include_plotlyjs="cdn"))
        else:
            write_json(run_dir / name, content, indent=None)
    upload_once(study, run_dir, [run_dir / name for name in files])


def best_trial(study: optuna.Study, objective, log=print, stopper=None):
    """The accepted trial, else the best by ``stopper``'s rule (the paper's: confirmed on fresh episodes if the
    protocol says so)."""
    stop = stop_record(study)
    if stop and stop.get("reason") == "accepted":
        return study.trials[stop["trial"]]
    return (stopper or TargetEarlyStopping(objective, log=log)).honest_best(study)


def held_out_check(study: optuna.Study, objective, full_objective, schedule) -> dict | None:
    """Under paired episodes, the final seed groups (seeds no decision used) as a held-out paired check: retained
    and its fixed-sample 95% interval (delta method) over the schedule's and full precision's final episodes."""
    if objective.protocol.noise != "episode":
        return None
    cand = objective.kept_scores("final_groups", schedule, study)
    full = full_objective.kept_scores("final_groups", None, study)
    if not cand or len(cand) != len(full):
        return None
    return held_out(cand, full)


def write_study_report(study: optuna.Study, objective, run_dir: Path, final_eval: bool = True, log=print,
                       full_result: dict | None = None, full_objective=None, stopper=None) -> dict:
    """``full_result``: the uncached policy's final evaluation made earlier (see :func:`matching_evaluation`);
    ``full_objective``: full precision's (default ``objective``'s policy uncached); ``stopper``: the search's
    acceptance callback (default the paper's)."""
    run_dir = Path(run_dir)
    full_objective = full_objective or objective
    trial = best_trial(study, objective, log, stopper)
    schedule = schedule_of(trial)
    schedule.save(run_dir / "best_schedule.json")
    write_text(run_dir / "best_schedule.txt", schedule.to_table() + "\n")
    evaluated = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    summary = {
        "study": study.study_name, "task": objective.task.name, "k": schedule.k, "stop": stop_record(study),
        "q_base": study.user_attrs.get(Q_BASE), "verifications": verifications(study),
        "evaluated_schedules": len(evaluated), "best_trial": trial.number, "best_quick": trial.value,
        "search_wall_time_s": sum((t.duration.total_seconds() for t in evaluated if t.duration), 0.0),
        "threads": torch.get_num_threads(),
        # against full precision, the policy as trained (on another solver's lattice, not that solver uncached)
        **{k: v for k, v in flops_report(full_objective.policy.config, schedule).items() if k != "k"},
    }
    settings = getattr(stopper, "settings", None)
    summary["acceptance"] = ({"name": "paired", **asdict(settings)} if settings is not None
                             else {"name": "paper", "delta_acc": getattr(stopper, "delta_acc", None)})
    if settings is not None:  # the screens' paired episodes and the best trial's screen, for the last line
        screens = [t.user_attrs.get(SCREEN_KEY) for t in evaluated if t.user_attrs.get(SCREEN_KEY)]
        summary["screen_episodes"] = sum(s.get("played", s["episodes"]) for s in screens)
        summary["screens_passed"] = sum(s["verdict"] == "pass" for s in screens)
        summary["best_screen"] = trial.user_attrs.get(SCREEN_KEY)
    confirmed = confirmations(study).get(schedule.signature())
    if confirmed is not None:  # honest selection: the score over quick and fresh episodes
        summary["best_confirmed"] = confirmed["pooled"]
    if final_eval:
        size = f"{objective.protocol.final_groups} x {objective.protocol.final_episodes}"
        if "final_uncached" not in study.user_attrs:
            if full_result is None:
                log(f"final evaluation of the uncached policy ({size}{_kept(objective, None, study)}) ...")
            study.set_user_attr("final_uncached", brief(full_result or objective.final(None, study)))
        stored = study.user_attrs.get("final")
        if stored is None or stored.get("signature") != schedule.signature():  # a rerun does not evaluate it again
            log(f"final evaluation of trial {trial.number}'s schedule ({size}{_kept(objective, schedule, study)}) ...")
            stored = {"signature": schedule.signature(), "trial": trial.number, **brief(objective.final(schedule, study))}
            study.set_user_attr("final", stored)
        summary["final"] = {k: v for k, v in stored.items() if k not in ("signature", "trial")}
        summary["final_uncached"] = study.user_attrs["final_uncached"]
        summary["retained"] = summary["final"]["mean_score"] / max(summary["final_uncached"]["mean_score"], 1e-9)
        if objective.protocol.noise == "episode" and not full_objective.kept_scores("final_groups", None, study):
            log("final evaluation of full precision, paired with the schedule's (held-out check) ...")
            full_objective.final(None, study)  # the uncached final was adopted from another study without its episodes
        held = held_out_check(study, objective, full_objective, schedule)
        if held is not None:
            summary["held_out"] = held
    write_json(run_dir / "summary.json", summary)
    write_text(run_dir / "summary.md", _markdown(summary))
    publish_files(study, run_dir, {
        "schedule.html": schedule_heatmap(schedule, f"Best schedule (trial {trial.number}, K={schedule.k})"),
        "trajectory.html": trajectory_figure(study)})
    log(f"wrote {run_dir / 'summary.md'}")
    log(_markdown(summary))
    return summary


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
    if "best_confirmed" in s:
        lines.insert(-1, f"- best trial's score confirmed on fresh episodes (over quick and confirmation): {s['best_confirmed']:.3f}")
    for v in s["verifications"]:
        if "decision" in v:  # acceptance=paired
            d = v["decision"]
            lines.append(f"- paired certificate trial {v['trial']} (decision {v['decision_index']}, alpha {d['alpha']:.4f}): "
                         f"retained {percent_bounds(d['retained'], d['lo'], d['hi'])} over {d['episodes']} "
                         f"paired episodes (schedule {d['candidate_mean']:.3f}, full precision {d['full_mean']:.3f}) -> {d['verdict']}")
            continue
        confirmed = f", confirmed {v['confirmed']:.3f}" if "confirmed" in v else ""
        lines.append(f"- formal check trial {v['trial']}: quick {v['quick']:.3f}{confirmed}, formal {v['formal']:.3f} -> "
                     f"{'accepted' if v['accepted'] else 'rejected'}")
    if "final" in s:
        f, u = s["final"], s["final_uncached"]
        lines.append(f"- final {len(f['group_mean_scores'])}x{f['n_episodes'] // len(f['group_mean_scores'])}: schedule {f['mean_score']:.3f} ± {f['std_across_groups']:.3f}, "
                     f"uncached {u['mean_score']:.3f} ± {u['std_across_groups']:.3f} (retained {100 * s['retained']:.1f}%)")
    if "held_out" in s:
        h = s["held_out"]
        lines.append(f"- held-out check (the final seeds, used by no decision): retained {percent_bounds(h['retained'], h['lo'], h['hi'])} "
                     f"({100 * h['level']:.0f}% interval, {h['episodes']} paired episodes)")
    return "\n".join(lines) + "\n"
