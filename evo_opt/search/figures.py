"""Figures drawn from plain data (schedules, weights, stress-test and ablation records), and how they are written.

A leaf: it imports only plotly and the schedule value, so every product of the project can draw with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import plotly.graph_objects as go

from evo_opt.common.files import write_atomically
from evo_opt.policy.schedule import Schedule, unit_name


def correlation_text(value: float | None) -> str:
    return "undefined" if value is None else f"{value:.2f}"


def heatmap(weights: np.ndarray, title: str) -> go.Figure:
    """A unit x denoising-step heatmap (the prior, a mask)."""
    fig = go.Figure(go.Heatmap(z=weights, x=list(range(weights.shape[1])),
                               y=[unit_name(b) for b in range(weights.shape[0])], colorscale="Viridis",
                               colorbar=dict(title="w")))
    fig.update_layout(title=title, xaxis_title="denoising step", yaxis_title="unit", height=600)
    return fig


def schedule_heatmap(schedule: Schedule, title: str) -> go.Figure:
    fig = heatmap(schedule.mask().astype(float), title)
    fig.update_traces(colorscale=[[0, "#f4f4f4"], [1, "#1f3b73"]], showscale=False)
    return fig


def stress_figures(stress: dict) -> dict[str, go.Figure]:
    bar = go.Figure(go.Bar(x=stress["units"], y=stress["drops"]))
    bar.update_layout(title=f"Single-unit stress test (uniform M={stress['refreshes_per_unit']} on one unit; "
                            f"{stress['episodes']} episodes)", xaxis_title="unit", yaxis_title="score drop")
    scatter = go.Figure(go.Scatter(x=stress["mean_similarity"], y=stress["drops"], mode="markers+text",
                                   text=stress["units"], textposition="top center"))
    scatter.update_layout(title=f"Feature similarity vs task sensitivity (Pearson {correlation_text(stress['pearson'])}, "
                                f"Spearman {correlation_text(stress['spearman'])})",
                          xaxis_title="mean step similarity of the unit", yaxis_title="score drop when cached")
    return {"stress_test": bar, "similarity_vs_sensitivity": scatter}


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


def openloop_figure(result: dict) -> go.Figure:
    """Quick score against open-loop error, one colour per kind of schedule, from an :mod:`evo_opt.analysis.openloop` result."""
    fig = go.Figure()
    for kind in [k for k in result["n"] if k != "all"]:
        rows = [r for r in result["rows"] if r["kind"] == kind]
        fig.add_scatter(x=[r["openloop_error"] for r in rows], y=[r["quick"] for r in rows], mode="markers",
                        name=f"{kind} (n = {len(rows)}, Spearman {correlation_text(result['spearman'][kind])})",
                        text=[r["signature"][:8] for r in rows], marker=dict(opacity=0.7))
    fig.update_layout(title=f"{result['task']}: quick score against open-loop error (n = {result['n']['all']}, "
                            f"Spearman {correlation_text(result['spearman']['all'])})",
                      xaxis=dict(title="open-loop error (log)", type="log"), yaxis_title="quick score",
                      legend=dict(orientation="h", y=-0.2))
    return fig


def write_figure(fig: go.Figure, path_stem: Path) -> list[str]:
    """HTML always; PNG too where plotly's image export (kaleido) works on this machine."""
    written = [str(write_atomically(path_stem.with_suffix(".html"), lambda p: fig.write_html(p, include_plotlyjs="cdn")))]
    try:
        written.append(str(write_atomically(path_stem.with_suffix(".png"), lambda p: fig.write_image(str(p), scale=2))))
    except Exception as exc:  # kaleido or its browser missing: HTML only
        print(f"warning: {path_stem}.png not written ({type(exc).__name__}: {exc}); HTML only")
    return written


def certified_figure(result: dict) -> go.Figure:
    """Retained % of full precision against FLOPs ratio per decided point (``python -m evo_opt.certify``): the
    anytime-valid bounds of its decision, the held-out check beside it, the margin as a line."""
    fig = go.Figure()
    for method in sorted({r["method"] for r in result["decisions"]}):
        rows = [r for r in result["decisions"] if r["method"] == method]
        d = [r["decision"] for r in rows]
        hi = [100 * (x["hi"] if x["hi"] not in (None, float("inf")) else 2.0) for x in d]  # an open bound drawn at 200%
        fig.add_scatter(x=[r["flops_ratio"] for r in rows], y=[100 * x["retained"] for x in d], mode="markers",
                        name=f"{method} (certificate)", text=[f"{r['key']}: {x['verdict']}, {x['episodes']} paired episodes"
                                                               for r, x in zip(rows, d)],
                        marker=dict(size=10, symbol=["star" if x["verdict"] == "accept" else "x" for x in d]),
                        error_y=dict(type="data", symmetric=False, array=[h - 100 * x["retained"] for h, x in zip(hi, d)],
                                     arrayminus=[100 * (x["retained"] - x["lo"]) for x in d]))
        held = [r for r in rows if r.get("held_out")]
        if held:
            h = [r["held_out"] for r in held]
            fig.add_scatter(x=[r["flops_ratio"] * 1.02 for r in held], y=[100 * x["retained"] for x in h], mode="markers",
                            name=f"{method} (held-out, 95%)", marker=dict(size=8, symbol="circle-open"),
                            error_y=dict(type="data", symmetric=False, array=[100 * (x["hi"] - x["retained"]) for x in h],
                                         arrayminus=[100 * (x["retained"] - x["lo"]) for x in h]))
    fig.add_hline(y=100 * (1 - result["margin"]), line_dash="dash", annotation_text=f"keeps {100 * (1 - result['margin']):.0f}%")
    fig.update_layout(title=f"Paired certificates: {result['checkpoint']} ({result['task']}), {100 * result['confidence']:.0f}% "
                            "across the planned decisions", xaxis_title="FLOPs ratio (full precision / schedule)",
                      yaxis_title="retained % of full precision (paired)", yaxis_range=[60, 130])
    return fig
