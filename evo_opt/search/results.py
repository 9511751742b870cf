"""Evaluation results as the project keeps them: their brief form (what studies and tables store), and whether a
stored one (``python -m evo_opt.evaluate --out``) was made with given weights under a given protocol."""

from __future__ import annotations

import json
from pathlib import Path

from evo_opt.objectives.protocol import Protocol
from evo_opt.sim.tasks import Task, get_task


def brief(result: dict) -> dict:
    """What studies, frontiers and tables keep of an evaluation: its aggregates, and the task's own metrics' means
    (``values``, e.g. Block Push's p1 and p2) where it has some.

    >>> r = {"mean_score": 0.5, "std_across_groups": 0.0, "success_rate": 0.0, "group_mean_scores": [0.5], "ci95": None,
    ...      "n_episodes": 1, "wall_time_s": 2.0, "per_episode": []}
    >>> "values" in brief(r), brief(r | {"values": {"p1": 1.0, "p2": 0.0}})["values"]
    (False, {'p1': 1.0, 'p2': 0.0})
    """
    keys = ("mean_score", "std_across_groups", "success_rate", "group_mean_scores", "ci95", "n_episodes", "wall_time_s",
            "values")
    return {k: result[k] for k in keys if k in result or k != "values"}


def matching_evaluation(path: str | Path, source, task: Task | str, protocol: Protocol) -> dict:
    """A full-precision evaluation JSON (``python -m evo_opt.evaluate --out``) if it was made with
    the weights of ``source`` (a loaded policy's :class:`~evo_opt.policy.checkpoint.PolicySource`) under ``protocol``'s
    final evaluation (test seeds); otherwise ValueError naming what differs."""
    # imported here: results loads without torch, so the commands importing it start fast
    from evo_opt.sim.evaluate import default_batch_size

    try:
        result = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it ({exc.strerror})") from None
    spec = get_task(task) if isinstance(task, str) else task
    p = protocol
    batch_size = p.batch_size or default_batch_size(spec, p.final_episodes)
    expected = {"weights_sha256": source.weights_sha256, "task": spec.name, "schedule_k": None, "n_groups": p.final_groups,
                "n_episodes": p.final_groups * p.final_episodes, "seed_start": spec.test_seed_start,
                "noise_seed": p.noise_seed, "batch_size": batch_size, "workers": min(p.env_workers, batch_size),
                "max_episode_steps": p.max_episode_steps, "noise": p.noise}
    result = {"noise": "batch", **result}  # files written before 2026-12-24: one noise stream per batch

    def shown(key, value):  # digests by their first 12 hex digits
        return f"{value[:12]}..." if key == "weights_sha256" and isinstance(value, str) else repr(value)

    differ = [f"{key} {shown(key, result.get(key))} (here {shown(key, value)})"
              for key, value in expected.items() if result.get(key) != value]
    if differ:
        raise ValueError(f"{path} is not a full-precision evaluation of {source.path} under this protocol: {', '.join(differ)}")
    return result
