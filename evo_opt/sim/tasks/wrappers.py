"""The episode protocol of a diffusion policy as Gymnasium wrappers, the same for every task and caller.

A task's ``make_env()`` is a Gymnasium env with flat float32 observations (:func:`flat_observations`)
and its step limit (Gymnasium's ``TimeLimit``). :func:`policy_env` adds what Diffusion Policy's
``MultiStepWrapper`` does: an observation history of ``n_obs_steps`` (Gymnasium's
``FrameStackObservation``, the first observation repeated at reset) and :class:`ActionChunking`, which
executes a chunk of actions per ``step`` until the episode ends. Callers that look at the simulator
between steps (GIFs, DAgger's takeovers, failure probes) put their own wrapper under the chunking
(``inner``), so the loop that plays episodes (``evo_opt.sim.evaluate.LockstepEvaluator``) stays one.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FrameStackObservation, TransformObservation


def flat_observations(env: gym.Env, observe: Callable, obs_dim: int) -> gym.Env:
    """``env`` with observations mapped by ``observe`` to flat float32 ``(obs_dim,)`` vectors."""
    space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    return TransformObservation(env, observe, space)


def pack(values: dict, obs_shapes: dict) -> np.ndarray:
    """An image task's observation as one flat float32 vector, key after key in ``obs_shapes``' order: an image
    (H, W, C) uint8 as the hybrid policy takes it, (C, H, W) in [0, 1]; a low-dim key as it is. The policy
    unpacks it by the same shapes (``DiffusionPolicy.condition``), so every loop that keeps flat histories
    serves image tasks unchanged."""
    parts = []
    for key, shape in obs_shapes.items():
        x = np.asarray(values[key])
        if len(shape) == 3:
            x = np.moveaxis(x, -1, 0).astype(np.float32) / 255.0
        parts.append(np.asarray(x, dtype=np.float32).reshape(-1))
    return np.concatenate(parts)


def packed_size(obs_shapes: dict) -> int:
    return int(sum(np.prod(shape) for shape in obs_shapes.values()))


class ActionChunking(gym.Wrapper):
    """``step(actions)`` executes the rows of ``actions`` (an action chunk) one by one until the episode
    terminates or is truncated. It returns the last observation, the max reward of the executed steps,
    the flags, and an info with each executed step's ``rewards`` and ``infos``."""

    def __init__(self, env: gym.Env, n_action_steps: int):
        super().__init__(env)
        self.action_space = gym.spaces.Box(np.repeat(env.action_space.low[None], n_action_steps, 0),
                                           np.repeat(env.action_space.high[None], n_action_steps, 0))

    def step(self, actions):
        rewards, infos = [], []
        for action in actions:
            obs, reward, terminated, truncated, info = self.env.step(action)
            rewards.append(float(reward))
            infos.append(info)
            if terminated or truncated:
                break
        return obs, max(rewards), terminated, truncated, {"rewards": rewards, "infos": infos}


def policy_env(env: gym.Env, n_obs_steps: int, n_action_steps: int,
               inner: Callable[[gym.Env], gym.Env] | None = None) -> ActionChunking:
    """A task env as a policy with ``n_obs_steps`` of history and chunks of ``n_action_steps`` sees it;
    ``inner`` wraps the per-step env first (e.g. ``gymnasium.wrappers.RenderCollection``)."""
    if inner is not None:
        env = inner(env)
    return ActionChunking(FrameStackObservation(env, n_obs_steps, padding_type="reset"), n_action_steps)
