"""Push-T observed as Diffusion Policy's low-dim Push-T policies observe it (task ``pusht_keypoints``).

Diffusion Policy's keypoint Push-T env observes 20 numbers: 9 keypoints of the T block (x, y in
pixels, ~[0, 512]) and the agent position. The 9 keypoints are fixed points in the block's body
frame, defined by Diffusion Policy as follows (and computed here the same way, from the same
simulator: gym-pusht's T and its pygame drawing): draw the T alone at position (256, 300), angle 0,
on a white 512 x 512 surface; take the body-frame coordinates of its non-white pixels (row-major);
with ``numpy.random.default_rng(0)``, start a farthest point sampling of 9 points at a random pixel,
then add a uniform [0, 1) shift to each. The observation places them by the block's pose
(``R(angle) p + position``) and appends the agent position. Checked against Diffusion Policy's own
code on the same states (docs/own_checkpoint.md); the rest of the task (actions, reward, score,
seeds) is Push-T's.

Example:
    >>> block_keypoints().shape
    (9, 2)
"""

from __future__ import annotations

from functools import lru_cache

import gymnasium as gym
import numpy as np

from evo_opt.sim.tasks.pusht import PushTTask, make_env

N_BLOCK_KEYPOINTS = 9
OBS_DIM = 2 * N_BLOCK_KEYPOINTS + 2
KEYPOINT_SEED = 0
DRAW_POSE = ((256, 300), 0.0)  # where the T is drawn to define them
WINDOW = 512


def farthest_points(points: np.ndarray, n: int, first: int) -> np.ndarray:
    """``n`` of ``points``, each the farthest (Euclidean) from those chosen before, from ``points[first]``."""
    chosen = [first]
    nearest = np.linalg.norm(points - points[first], axis=-1)
    for _ in range(n - 1):
        chosen.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, np.linalg.norm(points - points[chosen[-1]], axis=-1))
    return points[chosen].copy()


@lru_cache(maxsize=1)
def block_keypoints() -> np.ndarray:
    """The 9 keypoints in the T's body frame, float64 (9, 2)."""
    import pygame
    import pymunk
    from gym_pusht.envs.pusht import PushTEnv
    from gym_pusht.envs.pymunk_override import DrawOptions

    space = pymunk.Space()
    (x0, y0), angle = DRAW_POSE
    PushTEnv.add_tee(space, (x0, y0), angle)
    surface = pygame.Surface((WINDOW, WINDOW))
    surface.fill(pygame.Color("white"))
    space.debug_draw(DrawOptions(surface))
    pixels = pygame.surfarray.array3d(surface).transpose(1, 0, 2)  # [row = y, col = x]
    rows, cols = np.nonzero((pixels != 255).any(axis=-1))
    local = np.stack([cols, rows], axis=-1).astype(np.float64) - (x0, y0)  # angle 0: the body frame is a shift
    rng = np.random.default_rng(KEYPOINT_SEED)
    points = farthest_points(local, N_BLOCK_KEYPOINTS, int(rng.choice(len(local))))
    return points + rng.uniform(0, 1, size=points.shape)


def keypoint_observation(state: np.ndarray) -> np.ndarray:
    """gym-pusht's state ``[agent x, agent y, block x, block y, block angle]`` -> float32 (20,): the block's 9
    keypoints at its pose, flattened ``[x0, y0, ..., x8, y8]``, then the agent position."""
    state = np.asarray(state, dtype=np.float64)
    c, s = np.cos(state[4]), np.sin(state[4])
    pose = np.array([[c, -s, state[2]], [s, c, state[3]]])
    kp = block_keypoints()
    world = np.hstack([kp, np.ones((len(kp), 1))]) @ pose.T
    return np.concatenate([world.ravel(), state[:2]]).astype(np.float32)


class PushTKeypointsTask(PushTTask):
    """Push-T with Diffusion Policy's 20-number keypoint observation (its low-dim Push-T checkpoints run on it)."""

    name = "pusht_keypoints"
    obs_dim = OBS_DIM

    def make_env(self, **kwargs) -> gym.Env:
        return make_env(keypoint_observation, OBS_DIM, **{"obs_type": "state", **kwargs})

    def observe(self, obs) -> np.ndarray:
        return keypoint_observation(obs)
