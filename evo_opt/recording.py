"""Episodes at batch 1 for the callers that look at the simulator between steps: animated GIFs of a policy
(``python -m evo_opt.evaluate --gif``) and failure probes, under the evaluator's chunked protocol."""

from __future__ import annotations

import numpy as np
import torch

from evo_opt.cache import apply_schedule, remove_schedule
from evo_opt.tasks import get_task


def play_episode(policy, task, env, seed: int, generator: torch.Generator):
    """One episode on ``env`` from ``seed`` at batch 1, under the evaluator's chunked protocol
    (observation history, ``n_action_steps`` actions per query, the task's step limit). Yields
    ``(obs, terminated)`` once after the reset (``terminated`` False) and after every env step,
    for callers that look at the simulator between steps."""
    obs = env.reset(seed=int(seed))[0]
    history = np.repeat(task.observe(obs)[None], policy.config.n_obs_steps, axis=0)
    yield obs, False
    steps = 0
    while True:
        actions = policy.predict_action({"obs": torch.from_numpy(history[None])}, generator=generator)["action"][0]
        for action in actions.numpy():
            obs, _, terminated, truncated, _ = env.step(action)
            steps += 1
            history = np.concatenate([history[1:], task.observe(obs)[None]])
            yield obs, terminated
            if terminated or truncated or steps >= task.max_steps:
                return


def record_gif(policy, task, seeds, path, schedule=None, noise_seed: int = 0, size: int = 256) -> int:
    """Play ``seeds`` one after another (one episode per env, as in evaluation) and write the
    rendered frames as an animated GIF at the task's control rate. Returns the frame count."""
    from PIL import Image

    task = get_task(task) if isinstance(task, str) else task
    generator = torch.Generator().manual_seed(noise_seed)
    frames = []
    if schedule is not None:
        apply_schedule(policy, schedule)
    try:
        for seed in seeds:
            env = task.make_env(render_mode="rgb_array")
            frames += [env.render() for _ in play_episode(policy, task, env, seed, generator)]  # reset frame + one per step
            env.close()
    finally:
        if schedule is not None:
            remove_schedule(policy)
    images = [Image.fromarray(f).resize((size, size)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=100, loop=0, optimize=True)
    return len(images)
