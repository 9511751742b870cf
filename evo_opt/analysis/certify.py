"""``python -m evo_opt.certify``: decide whether schedules keep full precision's score, paired and sequentially.

One schedule (``--schedule``), or a frontier's points (``--frontier frontier.json``: per method its cheapest point
accepted by the paper's rule, then the next ones up, ``--tries`` at most, until one is certified). Each decision is
the paired sequential test of :mod:`evo_opt.common.paired` on the formal seeds (per-episode noise, ``--chunk`` episodes per
look, at most ``--cap``); the planned decisions share ``1 - --confidence`` equally (Bonferroni over the plan, fixed
before any episode), so the chance that any certified point keeps less than ``1 - --margin`` is at most that.
Every certified point then gets a held-out check on ``--held-out`` fresh paired episodes (the task's test seeds,
used by no decision). Per-episode scores are kept in ``--store`` (JSON), so a rerun plays nothing twice and an
interrupted run goes on at its next chunk.

    python -m evo_opt.certify --checkpoint checkpoints/pusht --schedule uniform:24
    python -m evo_opt.certify --frontier docs/results/pusht_frontier/frontier.json --out certified.json
"""

from __future__ import annotations

import datetime
import json
import math
import os
import sys
from pathlib import Path

from evo_opt.analysis.frontier_outputs import UNCACHED_METHODS
from evo_opt.common.files import write_text
from evo_opt.common.paired import held_out, percent_bounds
from evo_opt.policy.flops import flops_report, reference_flops
from evo_opt.policy.schedule import Schedule
from evo_opt.sim.tasks import check_policy_fits, get_task

# A frontier's points were accepted by the paper's rule on the formal seeds (from 200000): deciding them on those
# episodes again would count the episodes they were selected on (the winner's curse), so decisions take seeds that
# no protocol uses (quick 300000, formal 200000, bank 400000, prior 500000, confirmation 600000, test 100000).
DECISION_SEED_START = 700000
# the format certified.json files carry (a name of its own: it stays when the module moves)
FORMAT = "evo_opt.certify/1"


def _unpaired_fixed_episodes(cand, full, margin: float, alpha: float, power: float = 0.8) -> int | None:
    """Episodes (both arms together) a fixed-size unpaired one-sided z-test of ``mean(c) >= (1 - margin) mean(f)``
    (or of ``<``, for a schedule below the margin) needs at level ``alpha`` and ``power`` at the effect and spreads
    observed: the reference the sequential paired test is compared with."""
    import numpy as np
    from scipy.stats import norm

    c, f = np.asarray(cand), np.asarray(full)
    effect = abs(c.mean() - (1 - margin) * f.mean())
    if effect == 0:
        return None
    z = norm.ppf(1 - alpha) + norm.ppf(power)
    per_arm = z ** 2 * (c.var(ddof=1) + (1 - margin) ** 2 * f.var(ddof=1)) / effect ** 2
    return int(2 * math.ceil(per_arm))


class JsonStore:
    """Per-episode records in one JSON file, written whole (temporary file, then rename) after each chunk."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.data = json.loads(self.path.read_text()) if self.path.exists() else {}

    def get(self, key):
        return self.data.get(key)

    def put(self, key, value) -> None:
        self.data[key] = value
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data))
        os.replace(tmp, self.path)


def frontier_plan(frontier: dict, methods, tries: int) -> list[dict]:
    """Per method, its points accepted by the paper's rule from the cheapest up, ``tries`` at most."""
    plan = []
    for method in methods or sorted({p["method"] for p in frontier["points"]}):
        points = sorted((p for p in frontier["points"] if p["method"] == method and p.get("accepted")), key=lambda p: p["gflops"])
        plan += points[:tries]
    return plan


def point_policy(policy, point: dict):
    """The policy and schedule a frontier point runs: a solver's points sample with fewer steps, uncached; a
    schedule runs on its own lattice."""
    if point["method"] in UNCACHED_METHODS:
        return policy.with_solver(point["method"], point["n"]), None
    return policy, Schedule.from_dict(point["schedule"])


def run(args, log=print) -> dict:
    # imported here: certify loads without torch, so the commands importing it start fast
    from evo_opt.policy.checkpoint import load_any_policy
    from evo_opt.objectives.paired_acceptance import EpisodeStore, PairedSettings, sequential_decision
    from evo_opt.objectives.rollout import Protocol, RolloutObjective

    settings = PairedSettings(margin=args.margin, confidence=args.confidence, chunk=args.chunk, cap=args.cap)
    frontier = json.loads(Path(args.frontier).read_text()) if args.frontier else None
    checkpoint = frontier["checkpoint"] if frontier else args.checkpoint
    policy = load_any_policy(checkpoint)
    digest = policy.source.weights_sha256
    if frontier and frontier["weights_sha256"] != digest:
        raise ValueError(f"{args.frontier} was made with other weights than those in {checkpoint} now")
    task = get_task(args.task or (frontier["task"] if frontier else policy.source.task))
    check_policy_fits(task, policy.config)
    if frontier:
        plan = frontier_plan(frontier, args.methods, args.tries)
        if not plan:
            raise ValueError(f"{args.frontier}: no accepted point to certify")
    else:
        schedule = Schedule.from_spec(args.schedule, policy.config.n_layer, args.ddim_steps or policy.config.num_inference_steps)
        policy.lattice_scheduler(schedule)  # it runs on its own lattice
        plan = [{"key": f"schedule:{schedule.signature()[:12]}", "method": "schedule", "schedule": schedule.to_dict(),
                 "gflops": None}]
    protocol = Protocol(noise="episode", batch_size=args.batch_size, env_workers=args.workers,
                        max_episode_steps=args.max_episode_steps, formal_seed_start=args.seed_start)
    store_path = args.store or Path("runs") / "certify" / f"{task.name}-{digest[:12]}.json"
    backing = JsonStore(store_path)
    store = EpisodeStore(None, settings.chunk, get=backing.get, put=backing.put, prefix=f"episodes:{digest[:12]}")
    full = RolloutObjective(policy, task.name, 0, protocol)
    alpha = settings.alpha / len(plan)
    full_gflops = reference_flops(policy.config) / 1e9
    log(f"{len(plan)} planned decision(s), each at alpha {alpha:.4f} (margin {settings.margin}, confidence "
        f"{settings.confidence} across them); episodes kept in {store_path}")
    decisions, certified = [], {}
    for point in plan:
        if point["method"] in certified:
            continue
        peer, schedule = point_policy(policy, point)
        if point["gflops"] is None:  # a schedule given on the command line
            point = {**point, "gflops": flops_report(peer.config, schedule)["gflops_cached"]}
        objective = RolloutObjective(peer, task.name, 0, protocol)
        d, cand, ref = sequential_decision(store, objective, full, schedule, args.seed_start, margin=settings.margin,
                                           alpha=alpha, cap=settings.cap, desc="formal",
                                           on_look=lambda d: log(f"{point['key']}: {d.describe()} -> {d.verdict}"))
        cand, ref = cand[:d.episodes], ref[:d.episodes]
        record = {"key": point["key"], "method": point["method"], "gflops": point["gflops"],
                  "schedule": None if schedule is None else {"signature": schedule.signature(), "k": schedule.k,
                                                              "lattice_steps": schedule.n_steps},
                  "flops_ratio": full_gflops / point["gflops"] if point["gflops"] else None,
                  "paper_formal": point.get("formal"), "decision": d.to_dict(),
                  "unpaired_fixed_episodes": _unpaired_fixed_episodes(cand, ref, settings.margin, alpha),
                  "paired_episodes_spent": 2 * d.episodes}
        if d.verdict == "accept":
            certified[point["method"]] = point["key"]
            if args.held_out:
                start = task.test_seed_start
                hc = store.scores(objective, schedule, start, args.held_out, "held-out")
                hf = store.scores(full, None, start, args.held_out, "held-out")
                h = held_out(hc, hf)
                record["held_out"] = {**h, "seed_start": start, "at_or_above_certified_lo": h["retained"] >= d.lo}
                log(f"{point['key']}: held-out {args.held_out} paired episodes: retained "
                    f"{percent_bounds(h['retained'], h['lo'], h['hi'])} (certified lower bound {100 * d.lo:.1f}%)")
        decisions.append(record)
    result = {"format": FORMAT, "task": task.name, "checkpoint": checkpoint, "weights_sha256": digest,
              "frontier": str(args.frontier) if args.frontier else None, "margin": settings.margin,
              "confidence": settings.confidence, "alpha_per_decision": alpha, "chunk": settings.chunk, "cap": settings.cap,
              "seed_start": args.seed_start, "protocol": {"batch_size": args.batch_size, "env_workers": args.workers,
                                                          "max_episode_steps": args.max_episode_steps, "noise": "episode"},
              "decisions": decisions, "cheapest_certified": certified,
              "command": "python -m evo_opt.certify " + " ".join(sys.argv[1:]), "date": datetime.date.today().isoformat()}
    return result


TABLE_BEGIN, TABLE_END = "<!-- certified:begin -->", "<!-- certified:end -->"


def latency_ratio(folder: Path, record: dict) -> float | None:
    """The median one-thread latency speed-up of a certified point, from the frontier folder's latency JSONs
    (``python -m evo_opt.latency``): matched by schedule signature, or by name for an uncached solver's point."""
    for path in sorted(folder.glob("latency_*.json")):
        data = json.loads(path.read_text())
        signature = (record.get("schedule") or {}).get("signature")
        by_name = record["method"] in UNCACHED_METHODS and path.stem == "latency_" + record["key"].replace(":", "_")
        if by_name or (signature and data.get("schedule_signature") == signature):
            return data.get("speedup_median")
    return None


def certified_table(paths) -> str:
    """The Markdown table of certified.json files: every decided point, per policy and method from the cheapest (the
    first certified one is its method's answer), with its FLOPs and latency ratios, decision, retained % [bounds],
    paired episodes, the decisions' first seed and held-out check."""
    rows = ["| policy | method | point | FLOPs ratio | latency ratio | decision | retained % [bounds] | paired episodes "
            "| seeds from | held-out retained % [95% CI] (episodes) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for path in paths:
        data = json.loads(Path(path).read_text())
        folder = Path(path).parent
        for r in sorted(data["decisions"], key=lambda r: (r["method"], -r["flops_ratio"])):
            d, h = r["decision"], r.get("held_out")
            latency = latency_ratio(folder, r) or latency_ratio(folder.parent, r)
            held = f"{percent_bounds(h['retained'], h['lo'], h['hi'])} ({h['episodes']})" if h else "-"
            rows.append(f"| `{data['checkpoint']}` | {r['method']} | {r['key']} | {r['flops_ratio']:.2f}× | "
                        f"{f'{latency:.2f}×' if latency else '-'} | {d['verdict']} at {100 * (1 - d['alpha']):.4g}% | "
                        f"{percent_bounds(d['retained'], d['lo'], d['hi'])} | {d['episodes']} | {data['seed_start']} | {held} |")
    return "\n".join(rows)


def write_table(paths, document: Path) -> None:
    """Replace the block between the markers in ``document`` with :func:`certified_table`."""
    text = document.read_text()
    if TABLE_BEGIN not in text or TABLE_END not in text:
        raise ValueError(f"{document}: no {TABLE_BEGIN} ... {TABLE_END} block to fill")
    head, rest = text.split(TABLE_BEGIN, 1)
    _, tail = rest.split(TABLE_END, 1)
    write_text(document, f"{head}{TABLE_BEGIN}\n{certified_table(paths)}\n{TABLE_END}{tail}")
