"""The frontier's outputs: ``frontier.json`` (strict JSON), ``frontier.md`` (its table) and the figure
(score against GFLOP per query, HTML and PNG), also uploaded as an artifact of the frontier's studies."""

from __future__ import annotations

import json
from pathlib import Path

import plotly.graph_objects as go

from evo_opt.common.files import write_text
from evo_opt.search.figures import write_figure
from evo_opt.search.run_folder import upload_once

FORMAT = "evo_opt.frontier/1"  # the format frontier.json files carry: it stays when the module moves
# the uncached "fewer steps" peers: each a solver of evo_opt.policy.schedule.SOLVERS, named as it
UNCACHED_METHODS = ("ddim", "dpm++2m", "dpm++3m", "unipc")
METHODS = ("evo", "efficientvla", "bac", *UNCACHED_METHODS, "evo_ddim", "evo_auto")
COLORS = dict(zip(METHODS, ("#d62728", "#2ca02c", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f", "#9467bd", "#1f77b4")))
LABELS = {"evo": "EVO", "efficientvla": "EfficientVLA", "bac": "BAC", "ddim": "DDIM (fewer steps)",
          "dpm++2m": "DPM-Solver++ 2M (fewer steps)", "dpm++3m": "DPM-Solver++ 3M (fewer steps)",
          "unipc": "UniPC (fewer steps)", "evo_ddim": "EVO on a DDIM lattice",
          "evo_auto": "EVO, lattice chosen by the search", "full": "Full precision"}


def figure(result: dict) -> go.Figure:
    """Score against GFLOP per query, one line per method, the target, each method's cheapest accepted point."""
    fig = go.Figure()
    for method in METHODS:
        pts = sorted((p for p in result["points"] if p["method"] == method and p["formal"] is not None),
                     key=lambda p: p["gflops"])
        if not pts:
            continue
        fig.add_trace(go.Scatter(x=[p["gflops"] for p in pts], y=[p["formal"] for p in pts], mode="lines+markers",
                                 name=LABELS[method], text=[p["key"] for p in pts], line=dict(color=COLORS[method]),
                                 hovertemplate="%{text}: %{y:.3f} at %{x:.4f} GFLOP<extra></extra>"))
        key = result["cheapest_accepted"].get(method)
        if key:
            p = next(p for p in pts if p["key"] == key)
            fig.add_trace(go.Scatter(x=[p["gflops"]], y=[p["formal"]], mode="markers", showlegend=False,
                                     marker=dict(symbol="star", size=16, line=dict(width=1, color="black"),
                                                 color=COLORS[method]),
                                     hovertemplate=f"{LABELS[method]}: cheapest accepted ({key})<extra></extra>"))
    full = result["full"]
    fig.add_trace(go.Scatter(x=[full["gflops"]], y=[full["formal"]], mode="markers", name=LABELS["full"],
                             marker=dict(symbol="diamond", size=12, color="black")))
    fig.add_hline(y=result["target"], line_dash="dash", annotation_text=f"target {result['target']:.3f} (q_base − δ)")
    fig.update_layout(title=f"Speed–quality frontier: {result['checkpoint']} ({result['task']}), formal protocol",
                      xaxis=dict(title="GFLOP per action query (log scale)", type="log",
                                 tickvals=[0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 1, 2, 5, 10, 20, 50]),
                      yaxis_title="score (50 formal episodes)",
                      template="plotly_white")
    return fig


def markdown(result: dict) -> str:
    """Every point of one frontier, then each method's cheapest accepted point against full precision."""
    full = result["full"]

    def final(p):
        f = p.get("final")
        return "-" if not f else f"{f['mean_score']:.3f} ± {f['std_across_groups']:.3f}"

    lines = [f"Frontier of `{result['checkpoint']}` ({result['task']}): q_base {result['q_base']:.3f}, "
             f"target {result['target']:.3f} (δ_acc {result['delta_acc']}); `{result['command']}`, {result['date']}.", "",
             "| point | K | lattice | GFLOP / query | speed-up | formal (50) | accepted | final (3 × 50) | evaluated schedules |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| full precision | - | - | {full['gflops']:.4f} | 1.00× | {full['formal']:.3f} | - | {final(full)} | - |"]
    for p in sorted(result["points"], key=lambda p: (METHODS.index(p["method"]), -p["gflops"])):
        lines.append(f"| {p['key']} | {p['k'] or '-'} | {p['lattice'] or '-'} | {p['gflops']:.4f} | "
                     f"{full['gflops'] / p['gflops']:.2f}× | {fmt(p['formal'])} | {'yes' if p['accepted'] else 'no'} | "
                     f"{final(p)} | {p.get('evaluations', '-')} |")
    return "\n".join(lines) + "\n"


def write_frontier(result: dict, folder: Path, studies: list) -> None:
    write_text(folder / "frontier.json", json.dumps(result, indent=1, allow_nan=False) + "\n")  # (NaN an error, not null)
    write_text(folder / "frontier.md", markdown(result))
    written = write_figure(figure(result), folder / "frontier")
    for study in {s.study_name: s for s in studies}.values():
        upload_once(study, folder, written)


def fmt(value) -> str:
    return "-" if value is None else f"{value:.3f}"
