"""``python -m evo_opt.score_table``: the scores of several schedules on one or more policies under one protocol, as a
Markdown table (a row per schedule, a column per policy) and JSON. One seed group each (noise seed 0).

    python -m evo_opt.score_table --checkpoint checkpoints/pusht_v --schedule full --schedule uniform:8 --episodes 20 --seed-start 300000
    python -m evo_opt.score_table --checkpoint checkpoints/pusht --checkpoint checkpoints/pusht_v \\
        --schedule uniform:2 --schedule random:192:0 --episodes 20 --seed-start 300000 --jobs 2 --out probe.json
"""

from __future__ import annotations

from evo_opt.common.workers import use_threads
from evo_opt.policy.schedule import Schedule


def schedule_for(spec: str, config):
    """The schedule ``spec`` (on the policy's lattice, or the one it names), checked; None for ``full`` (the uncached
    policy)."""
    if spec == "full":
        return None
    schedule = Schedule.from_spec(spec, config.n_layer, config.num_inference_steps)
    schedule.solver_on(config.n_layer, config.num_inference_steps)
    return schedule


def score(checkpoint: str, spec: str, episodes: int, seed_start: int, threads) -> dict:
    """One seed group of ``checkpoint`` under the schedule ``spec`` (``full``: uncached), as ``evaluate`` makes it."""
    # imported here: score_table loads without torch, so the commands importing it start fast
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.sim.evaluate import evaluate

    use_threads(threads)
    policy = load_policy(checkpoint)
    schedule = schedule_for(spec, policy.config)
    result = evaluate(policy, policy.source.task or "pusht", episodes, 1, seed_start, schedule, progress=False)
    return {"checkpoint": checkpoint, "schedule": spec, "k": result["schedule_k"], "mean_score": result["mean_score"],
            "success_rate": result["success_rate"], "wall_time_s": result["wall_time_s"]}


def markdown(rows: list[dict], checkpoints: list[str], schedules: list[str], episodes: int, seed_start: int) -> str:
    by = {(r["checkpoint"], r["schedule"]): r["mean_score"] for r in rows}
    lines = [f"| schedule ({episodes} episodes from seed {seed_start}) | " + " | ".join(f"`{c}`" for c in checkpoints) + " |",
             "|---|" + "---|" * len(checkpoints)]
    lines += [f"| {s} | " + " | ".join(f"{by[c, s]:.3f}" for c in checkpoints) + " |" for s in schedules]
    return "\n".join(lines) + "\n"
