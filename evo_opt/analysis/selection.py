"""The winner's curse of a search, measured: how much the best of many quick scores overstates its schedule's
formal score, when the best is chosen by the quick score alone (the paper's rule) and when the top few are
first confirmed on fresh episodes (``protocol.confirm_episodes``, :mod:`evo_opt.objectives.early_stopping`).

The pool is the schedules of an open-loop run (``python -m evo_opt.openloop``: each with its quick score at
one budget). Its ``--top`` best quick scores get the formal evaluation and the confirmation; then, for the
whole pool and for ``--draws`` random sub-pools of ``--pool`` schedules (a search's worth), each rule picks
its best and the overstatement is the picked score minus its formal score:

    python -m evo_opt.selection --openloop docs/results/pusht_v_openloop.json --json docs/results/pusht_v_selection.json
"""

from __future__ import annotations

import sys

import numpy as np

from evo_opt.common.arguments import Parser, count, output_file, positive_int, threads

from evo_opt.common.files import write_json
from evo_opt.objectives.early_stopping import confirmed_score


def picks(quick: np.ndarray, confirm: np.ndarray, protocol) -> tuple[int, int, float]:
    """Indices picked by the quick score alone and by the confirmed rule (best mean over quick and
    confirmation episodes among the ``protocol.confirm_top`` best quick scores), and the latter's score.

    >>> from evo_opt.objectives.rollout import Protocol
    >>> picks(np.array([0.9, 0.85, 0.5]), np.array([0.6, 0.85, 0.5]), Protocol(confirm_episodes=20, confirm_top=3))
    (0, 1, 0.85)
    """
    best_quick = int(np.argmax(quick))
    head = np.argsort(-quick, kind="stable")[:protocol.confirm_top]
    pooled = confirmed_score(quick[head], confirm[head], protocol)
    chosen = int(np.argmax(pooled))
    return best_quick, int(head[chosen]), float(pooled[chosen])


def main(argv=None) -> int:
    import json

    from evo_opt.policy.checkpoint import CheckpointError, load_policy
    from evo_opt.objectives.rollout import Protocol, RolloutObjective
    from evo_opt.policy.schedule import Schedule
    from evo_opt.common.workers import use_threads

    parser = Parser(description="How much the best quick score overstates its formal score, with and without confirmation")
    parser.add_argument("--openloop", required=True, help="a python -m evo_opt.openloop JSON whose rows hold their schedules' items")
    parser.add_argument("--top", type=positive_int, default=20, help="best quick scores evaluated formally and confirmed")
    parser.add_argument("--formal-episodes", type=positive_int, default=50)
    parser.add_argument("--confirm-episodes", type=positive_int, default=20)
    parser.add_argument("--confirm-top", type=positive_int, default=3)
    parser.add_argument("--pool", type=positive_int, default=100, help="schedules in each sub-pool")
    parser.add_argument("--draws", type=count, default=2000)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--json", type=output_file, required=True)
    args = parser.parse_args(argv)
    use_threads(args.threads)
    try:
        run = json.loads(open(args.openloop).read())
        rows = run["rows"]
        if not rows or "items" not in rows[0]:
            raise ValueError(f"--openloop {args.openloop}: its rows hold no schedules (rerun python -m evo_opt.openloop)")
        if "quick" not in run:
            raise ValueError(f"--openloop {args.openloop}: its rows are searches' schedules (--from-study); use a probe's file")
        if args.top < args.confirm_top or args.pool > len(rows):
            raise ValueError(f"need --confirm-top <= --top and --pool <= {len(rows)} schedules")
        policy = load_policy(run["checkpoint"])
    except (OSError, ValueError, KeyError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    pc = policy.config
    quick_protocol = run["quick"]
    protocol = Protocol(quick_episodes=quick_protocol["n_episodes"], quick_seed_start=quick_protocol["seed_start"],
                        noise_seed=quick_protocol["noise_seed"], formal_episodes=args.formal_episodes,
                        confirm_episodes=args.confirm_episodes, confirm_top=args.confirm_top)
    quick = np.array([r["quick"] for r in rows])
    head = np.argsort(-quick, kind="stable")[:args.top]
    formal, confirm, formal_se = np.full(len(rows), np.nan), np.full(len(rows), np.nan), {}
    objective = RolloutObjective(policy, run["task"], None, protocol)
    for i in tqdm(head, desc="formal + confirmation", disable=None):
        schedule = Schedule.from_items(rows[i]["items"], pc.n_layer, pc.num_inference_steps)
        result = objective.formal(schedule)
        formal[i], formal_se[int(i)] = result["mean_score"], float(np.std([e["score"] for e in result["per_episode"]], ddof=1)
                                                                  / np.sqrt(result["n_episodes"]))
        confirm[i] = objective.confirm(schedule)["mean_score"]

    def outcome(pool: np.ndarray) -> dict | None:
        a, b, pooled = picks(quick[pool], confirm[pool], protocol)
        a, b = int(pool[a]), int(pool[b])
        if np.isnan(formal[a]) or np.isnan(formal[b]):  # a pick outside the evaluated top: the draw is not counted
            return None
        return {"quick_rule": {"row": a, "score": quick[a], "formal": formal[a], "overstatement": quick[a] - formal[a],
                               "formal_se": formal_se[a]},
                "confirmed_rule": {"row": b, "score": pooled, "formal": formal[b], "overstatement": pooled - formal[b],
                                   "formal_se": formal_se[b]}}

    rng = np.random.default_rng(0)
    draws = [d for d in (outcome(rng.choice(len(rows), args.pool, replace=False)) for _ in range(args.draws)) if d]
    summary = {rule: {stat: float(f([d[rule]["overstatement"] for d in draws])) for stat, f in
                      (("mean", np.mean), ("median", np.median), ("p10", lambda x: np.percentile(x, 10)),
                       ("p90", lambda x: np.percentile(x, 90)))} for rule in ("quick_rule", "confirmed_rule")} if draws else {}
    result = {"openloop": args.openloop, "checkpoint": run["checkpoint"], "task": run["task"], "m": run["m"],
              "schedules": len(rows), "top": args.top, "confirm_episodes": args.confirm_episodes,
              "confirm_top": args.confirm_top, "formal_episodes": protocol.formal_episodes,
              "whole_pool": outcome(np.arange(len(rows))), "pool": args.pool, "draws": args.draws,
              "draws_counted": len(draws), "sub_pools": summary,
              "evaluated": [{"row": int(i), "quick": quick[i], "confirm": confirm[i], "formal": formal[i],
                             "formal_se": formal_se[int(i)]} for i in head]}
    write_json(args.json, result)
    whole = result["whole_pool"]
    print(f"| rule | best of {len(rows)}: picked score | its formal (± s.e.) | overstatement | "
          f"sub-pools of {args.pool} ({len(draws)} draws): median overstatement [p10, p90] |\n|---|---|---|---|---|")
    for rule, name in (("quick_rule", "quick score alone"), ("confirmed_rule", f"top {args.confirm_top} confirmed")):
        w, s = whole[rule], summary.get(rule)
        spread = f"{s['median']:+.3f} [{s['p10']:+.3f}, {s['p90']:+.3f}]" if s else "-"
        print(f"| {name} | {w['score']:.3f} | {w['formal']:.3f} ± {w['formal_se']:.3f} | {w['overstatement']:+.3f} | {spread} |")
    return 0
