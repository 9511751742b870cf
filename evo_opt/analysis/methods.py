"""Methods compared at one budget (the paper's tables): full precision, EfficientVLA, BAC, searched schedules and
DDIM, each evaluated on the final protocol; the single-unit stress test; their JSON, Markdown and figures.

    python -m evo_opt.report --checkpoint checkpoints/pusht --m 8 --schedule "EVO=runs/pusht_m8-evo/best_schedule.json" --out docs/results/pusht_m8_methods
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from evo_opt.analysis.baselines import bac, ddim_steps_matching, efficientvla, unit_similarity
from evo_opt.common.files import write_json, write_text
from evo_opt.policy.flops import flops_report, reference_flops
from evo_opt.policy.schedule import Schedule, unit_name
from evo_opt.search.figures import correlation_text, schedule_heatmap, stress_figures, write_figure
from evo_opt.search.results import brief

FULL_PRECISION = "Full precision"  # the method row every other row is compared with


def step_similarity(policy, task: str, episodes: int = 2, max_queries: int = 16) -> np.ndarray:
    """Each unit's step-similarity matrix from uncached rollouts (BAC's input, the stress test's x axis)."""
    # imported here: methods loads without torch, so the commands importing it start fast
    from evo_opt.search.redundancy import collect

    return unit_similarity(collect(policy, task, n_episodes=episodes, max_queries=max_queries))


def method_schedules(policy, task: str, refreshes_per_unit: int, schedules: dict[str, str], bubble_units: int = 3):
    """The methods compared at budget M: name -> (schedule or None, DDIM steps or None).

    Full precision, EfficientVLA (uniform interval), BAC (DP over each unit's step similarity of
    recorded activations, bubbling union on the ``bubble_units`` most volatile units), every
    schedule file given (EVO and other searches), and DDIM with the step count whose FLOPs match
    the uniform schedule's (= M * B units' worth).
    """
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
                    done: dict | None = None, log=print, max_episode_steps: int | None = None) -> list[dict]:
    """Final-protocol evaluation (``groups`` x ``episodes`` on the test seeds, episodes of ``max_episode_steps``,
    None: the task's length) of every method.

    ``done`` maps a method name to an evaluation already made under this protocol (see
    :func:`matching_evaluation`), which is used instead of evaluating it again. A method whose
    schedule equals an earlier one's (e.g. a search that kept its EfficientVLA seed) takes that
    method's result: the evaluation is deterministic."""
    from dataclasses import replace

    # imported here: methods loads without torch, so the commands importing it start fast
    from evo_opt.sim.evaluate import evaluate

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
            result = evaluate(peer, task, episodes, groups, schedule=schedule, progress=False, workers=workers,
                              max_episode_steps=max_episode_steps)
        if schedule is not None:
            by_schedule.setdefault(signature, (name, result))
            gflops, k = flops_report(policy.config, schedule)["gflops_cached"], schedule.k
        else:
            gflops = reference_flops(replace(policy.config, num_inference_steps=ddim_steps or policy.config.num_inference_steps)) / 1e9
            k = None
        row = {"method": name, "k": k, "ddim_steps": ddim_steps, "gflops": gflops, "flops_speedup": full_gflops / gflops,
               "schedule_signature": signature, **brief(result)}
        rows.append(row)
        log(f"{name}: {row['mean_score']:.3f} ± {row['std_across_groups']:.3f}, success {row['success_rate']:.2f}, "
            f"{gflops:.3f} GFLOP ({row['flops_speedup']:.2f}x), {result['wall_time_s']:.0f} s")
    return rows


def methods_markdown(rows: list[dict], task: str) -> str:
    """The paper's table; a multi-stage task's p_x (the share of the episodes that reached stage x) in columns of
    their own."""
    full = rows[0]["mean_score"]
    stages = list(rows[0].get("values", {}))
    groups = len(rows[0]["group_mean_scores"])
    lines = [f"| method ({task}) | K | GFLOP / query | FLOPs speed-up | score (mean ± std, {groups} × {rows[0]['n_episodes'] // groups}) "
             "| % of full | success |" + "".join(f" {x} |" for x in stages), "|---|---|---|---|---|---|---|" + "---|" * len(stages)]
    for r in rows:
        lines.append(f"| {r['method']} | {r['k'] or '-'} | {r['gflops']:.3f} | {r['flops_speedup']:.2f}× | "
                     f"{r['mean_score']:.3f} ± {r['std_across_groups']:.3f} | {100 * r['mean_score'] / max(full, 1e-9):.1f}% | "
                     f"{r['success_rate']:.2f} |" + "".join(f" {r['values'][x]:.2f} |" for x in stages))
    return "\n".join(lines) + "\n"


def schedule_table(schedules: dict[str, Schedule]) -> str:
    """Per unit, the steps each method refreshes (paper's schedule table)."""
    names = list(schedules)
    any_schedule = next(iter(schedules.values()))
    lines = ["| unit | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for b in range(any_schedule.n_units):
        lines.append(f"| {unit_name(b)} | " + " | ".join(" ".join(map(str, s.steps_of(b))) for s in schedules.values()) + " |")
    return "\n".join(lines) + "\n"


def stress_test(policy, task: str, refreshes_per_unit: int, similarity: np.ndarray, episodes: int = 20,
                seed_start: int = 300000, workers: int = 0, log=print, max_episode_steps: int | None = None) -> dict:
    """Single-unit stress test (paper Fig. 3a): the uniform M pattern on one unit at a time, every
    other unit computed at every step; the score drop per unit, and its correlation with the
    unit's mean step similarity (Fig. 3b)."""
    # imported here: methods loads without torch, so the commands importing it start fast
    from evo_opt.sim.evaluate import evaluate

    cfg = policy.config
    L, T = cfg.n_layer, cfg.num_inference_steps
    sparse = Schedule.uniform(L, T, refreshes_per_unit).steps_of(0)
    kw = dict(seed_start=seed_start, progress=False, workers=workers, max_episode_steps=max_episode_steps)
    base = evaluate(policy, task, episodes, 1, **kw)["mean_score"]
    drops = []
    for b in range(3 * L):
        positions = [(u, t) for u in range(3 * L) for t in (sparse if u == b else range(T))]
        score = evaluate(policy, task, episodes, 1, schedule=Schedule(positions, L, T), **kw)["mean_score"]
        drops.append(base - score)
        log(f"stress {unit_name(b)}: score {score:.3f} (drop {base - score:+.3f})")
    mean_similarity = similarity.mean(axis=(1, 2))
    return {"base": base, "episodes": episodes, "refreshes_per_unit": refreshes_per_unit, "drops": drops,
            "mean_similarity": mean_similarity.tolist(), "units": [unit_name(b) for b in range(3 * L)],
            "pearson": pearson(mean_similarity, drops), "spearman": pearson(ranks(mean_similarity), ranks(drops))}


def pearson(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.std() == 0 or y.std() == 0:  # undefined (e.g. no unit's caching changed the score)
        return None
    return float(np.corrcoef(x, y)[0, 1])


def ranks(x) -> np.ndarray:
    """Average ranks (ties share their mean rank), for Spearman's correlation."""
    x = np.asarray(x, float)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    for value in np.unique(x):
        ranks[x == value] = ranks[x == value].mean()
    return ranks


def draw_schedules(schedules: dict[str, Schedule], folder: Path) -> list[str]:
    """One unit x step heatmap per named schedule."""
    return [f for name, schedule in schedules.items()
            for f in write_figure(schedule_heatmap(schedule, f"{name}: K={schedule.k}"), folder / f"schedule_{_slug(name)}")]


def draw_stress(stress: dict, folder: Path) -> list[str]:
    """The stress-test bars and the similarity-vs-sensitivity scatter."""
    return [f for name, fig in stress_figures(stress).items() for f in write_figure(fig, folder / name)]


def run_comparison(policy, checkpoint: str, task: str, m: int, methods: dict, similarity: np.ndarray, out: Path,
                   command: str, episodes: int, groups: int, workers: int, done: dict, stress_episodes: int = 0,
                   max_episode_steps: int | None = None) -> dict:
    """Evaluate every method of :func:`method_schedules` and write the comparison into ``out``: methods.json and
    .md, each schedule as JSON (for ``python -m evo_opt.latency --schedule``) and heatmap, and the stress test."""
    out.mkdir(parents=True, exist_ok=True)
    rows = compare_methods(policy, task, methods, episodes, groups, workers, done, max_episode_steps=max_episode_steps)
    schedules = {name: s for name, (s, _) in methods.items() if s is not None}
    result = {"task": task, "checkpoint": checkpoint, "m": m, "command": command, "max_episode_steps": max_episode_steps,
              "rows": rows, "schedules": {n: s.to_dict() for n, s in schedules.items()}}
    for name, schedule in schedules.items():
        schedule.save(out / f"schedule_{_slug(name)}.json")
    draw_schedules(schedules, out)
    if stress_episodes:
        result["stress"] = stress_test(policy, task, m, similarity, stress_episodes, workers=workers,
                                       max_episode_steps=max_episode_steps)
        draw_stress(result["stress"], out)
    write_methods(result, out)
    return result


def write_methods(result: dict, out: Path) -> None:
    """methods.json and methods.md (methods table, schedule table, stress-test correlation) of one comparison."""
    schedules = {name: Schedule.from_dict(d) for name, d in result["schedules"].items()}
    markdown = methods_markdown(result["rows"], result["task"]) + "\n" + schedule_table(schedules)
    if "stress" in result:
        s = result["stress"]
        markdown += (f"\nSingle-unit stress test ({s['episodes']} episodes, base {s['base']:.3f}): correlation of a unit's "
                     f"mean step similarity with its score drop: Pearson {correlation_text(s['pearson'])}, Spearman {correlation_text(s['spearman'])}\n")
    write_json(out / "methods.json", result)
    write_text(out / "methods.md", markdown)
    print(markdown)


def add_stress(out: Path, checkpoint: str, episodes: int, workers: int, command: str) -> dict:
    """Run the single-unit stress test for a finished comparison (``out/methods.json``) and add it
    there, without evaluating its methods again."""
    # imported here: methods loads without torch, so the commands importing it start fast
    from evo_opt.policy.checkpoint import load_policy

    path = out / "methods.json"
    try:
        result = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it ({exc.strerror}); run the comparison first") from None
    if result["checkpoint"] != checkpoint:
        raise ValueError(f"{path} compares {result['checkpoint']}, not {checkpoint}")
    policy = load_policy(checkpoint)
    similarity = step_similarity(policy, result["task"])
    result["stress"] = stress_test(policy, result["task"], result["m"], similarity, episodes, workers=workers,
                                   max_episode_steps=result.get("max_episode_steps"))  # the comparison's episodes
    result["stress_command"] = command
    draw_stress(result["stress"], out)
    write_methods(result, out)
    return result


def time_methods(out: Path, checkpoint: str, threads: int = 1, protocol: tuple[int, int, int] = (3, 10, 50)) -> dict[str, str]:
    """The paper's latency protocol (``python -m evo_opt.latency``) for every cached method and the DDIM row of
    a finished comparison (``out/methods.json``): ``out/schedule_<method>_latency.json`` and
    ``out/ddim_latency.json``. ``protocol``: fresh processes, warm-up and timed calls. Returns
    {method: JSON file}, for the wall-clock table (each run is the command's own process, as a user runs it)."""

    rows = json.loads((out / "methods.json").read_text())["rows"]
    runs = {_slug(r["method"]): ["--schedule", str(out / f"schedule_{_slug(r['method'])}.json")]
            for r in rows if r["schedule_signature"] is not None}
    runs |= {"ddim": ["--ddim-steps", str(r["ddim_steps"])] for r in rows if r["ddim_steps"]}
    files = {}
    for name, spec in runs.items():
        files[name] = str(out / (f"schedule_{name}_latency.json" if name != "ddim" else "ddim_latency.json"))
        processes, warmup, iters = (str(n) for n in protocol)
        if subprocess.run([sys.executable, "-m", "evo_opt.latency", "--checkpoint", checkpoint, *spec, "--threads", str(threads),
                           "--processes", processes, "--warmup", warmup, "--iters", iters, "--json", files[name]]).returncode:
            raise ValueError(f"the latency protocol failed for {name}")
    return files


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.split(" (")[0]).lower()

