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

import numpy as np

from evo_opt.objectives.early_stopping import confirmed_score
from evo_opt.policy.schedule import Schedule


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


def winners_curse(policy, run: dict, source: str, *, top: int, formal_episodes: int, confirm_episodes: int, confirm_top: int,
                  pool: int, draws: int) -> dict:
    """The open-loop probe ``run`` (read from ``source``): its ``top`` best quick scores evaluated formally and confirmed,
    then each rule's pick and overstatement on the whole pool and on ``draws`` random sub-pools of ``pool`` schedules."""
    from tqdm import tqdm

    # imported here: selection loads without torch, so the commands importing it start fast
    from evo_opt.objectives.rollout import Protocol, RolloutObjective

    rows = run["rows"]
    pc = policy.config
    quick_protocol = run["quick"]
    protocol = Protocol(quick_episodes=quick_protocol["n_episodes"], quick_seed_start=quick_protocol["seed_start"],
                        noise_seed=quick_protocol["noise_seed"], formal_episodes=formal_episodes,
                        confirm_episodes=confirm_episodes, confirm_top=confirm_top)
    quick = np.array([r["quick"] for r in rows])
    head = np.argsort(-quick, kind="stable")[:top]
    formal, confirm, formal_se = np.full(len(rows), np.nan), np.full(len(rows), np.nan), {}
    objective = RolloutObjective(policy, run["task"], None, protocol)
    for i in tqdm(head, desc="formal + confirmation", disable=None):
        schedule = Schedule.from_items(rows[i]["items"], pc.n_layer, pc.num_inference_steps)
        result = objective.formal(schedule)
        formal[i], formal_se[int(i)] = result["mean_score"], float(np.std([e["score"] for e in result["per_episode"]], ddof=1)
                                                                  / np.sqrt(result["n_episodes"]))
        confirm[i] = objective.confirm(schedule)["mean_score"]

    def outcome(subset: np.ndarray) -> dict | None:
        a, b, pooled = picks(quick[subset], confirm[subset], protocol)
        a, b = int(subset[a]), int(subset[b])
        if np.isnan(formal[a]) or np.isnan(formal[b]):  # a pick outside the evaluated top: the draw is not counted
            return None
        return {"quick_rule": {"row": a, "score": quick[a], "formal": formal[a], "overstatement": quick[a] - formal[a],
                               "formal_se": formal_se[a]},
                "confirmed_rule": {"row": b, "score": pooled, "formal": formal[b], "overstatement": pooled - formal[b],
                                   "formal_se": formal_se[b]}}

    rng = np.random.default_rng(0)
    counted = [d for d in (outcome(rng.choice(len(rows), pool, replace=False)) for _ in range(draws)) if d]
    summary = {rule: {stat: float(f([d[rule]["overstatement"] for d in counted])) for stat, f in
                      (("mean", np.mean), ("median", np.median), ("p10", lambda x: np.percentile(x, 10)),
                       ("p90", lambda x: np.percentile(x, 90)))} for rule in ("quick_rule", "confirmed_rule")} if counted else {}
    result = {"openloop": source, "checkpoint": run["checkpoint"], "task": run["task"], "m": run["m"],
              "schedules": len(rows), "top": top, "confirm_episodes": confirm_episodes,
              "confirm_top": confirm_top, "formal_episodes": protocol.formal_episodes,
              "whole_pool": outcome(np.arange(len(rows))), "pool": pool, "draws": draws,
              "draws_counted": len(counted), "sub_pools": summary,
              "evaluated": [{"row": int(i), "quick": quick[i], "confirm": confirm[i], "formal": formal[i],
                             "formal_se": formal_se[int(i)]} for i in head]}
    return result
