"""Push-T environment helpers (gym-pusht 0.1.8).

Observation
-----------
``make_env`` uses ``obs_type="environment_state_agent_pos"``; gym-pusht then returns
a dict with

* ``environment_state`` -- float64 (16,): the world coordinates of the T block's 8
  polygon vertices, flattened as ``[x0, y0, x1, y1, ..., x7, y7]`` (pixels, ~[0, 512]).
  The T is built from two pymunk boxes and the vertices come out in pymunk's order,
  in the block's body frame (origin = top-middle of the bar, +y towards the stem):
  bar corners ``0:(-60,0) 1:(60,0) 2:(60,30) 3:(-60,30)`` then stem corners
  ``4:(-15,30) 5:(15,30) 6:(15,120) 7:(-15,120)``, each rotated by the block angle
  and translated by the block position. (The diagram in gym-pusht's
  ``get_keypoints`` docstring does not match this order; the values above are what
  ``shape.get_vertices()`` really yields.)
* ``agent_pos`` -- float64 (2,): the agent (pusher disc, radius 15) centre.

``flatten_obs`` concatenates them into float32 (18,) = 16 keypoint coords + agent xy; ``make_env``
returns the env with these flat observations.

Action: (2,) absolute target position for the agent in [0, 512]; a PD controller
(kp=100, kv=20, 10 physics sub-steps of 0.01 s per control step) drives the agent.

Reward / success
----------------
Each step gym-pusht computes ``coverage`` = area(block ∩ goal T) / area(goal T)
(goal pose (256, 256, pi/4)), returns ``reward = clip(coverage / 0.95, 0, 1)`` and puts
``info["coverage"]`` and ``info["is_success"] = coverage > 0.95`` in the info dict
(``terminated`` is the same flag). Following Diffusion Policy, an episode's score is
the max reward over its steps, and we call it a success when its max coverage is
>= ``SUCCESS_COVERAGE``. ``reset`` puts no ``coverage`` in info.
"""

from __future__ import annotations

import gymnasium as gym
import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
import numpy as np

from evo_opt.sim.tasks.wrappers import flat_observations, pack, packed_size

ENV_ID = "gym_pusht/PushT-v0"
OBS_DIM = 18
ACTION_DIM = 2
MAX_EPISODE_STEPS = 300
SUCCESS_COVERAGE = 0.95
TEST_SEED_START = 100000  # Diffusion Policy's Push-T test seeds start here


def make_env(observe=None, obs_dim: int = OBS_DIM, **kwargs) -> gym.Env:
    """Push-T with flat observations and a 300-step limit: by default the vertices + agent position
    (:func:`flatten_obs`); ``observe`` maps gym-pusht's ``obs_type`` observation to ``obs_dim`` numbers instead."""
    kwargs.setdefault("obs_type", "environment_state_agent_pos")
    kwargs.setdefault("max_episode_steps", MAX_EPISODE_STEPS)
    # gym-pusht's float64 keypoints trip the passive checker's float32 space check on every reset
    kwargs.setdefault("disable_env_checker", True)
    return flat_observations(gym.make(ENV_ID, **kwargs), observe or flatten_obs, obs_dim)


def flatten_obs(obs: dict) -> np.ndarray:
    """Dict observation -> float32 (18,) = 16 T-keypoint coords + agent (x, y)."""
    return np.concatenate(
        [np.asarray(obs["environment_state"], dtype=np.float32).reshape(16),
         np.asarray(obs["agent_pos"], dtype=np.float32).reshape(2)]
    ).astype(np.float32, copy=False)


def copy_state(src: gym.Env, dst: gym.Env) -> None:
    """Put gym-pusht env ``dst`` into ``src``'s physical state (poses and velocities)."""
    s, d = src.unwrapped, dst.unwrapped
    d.block.angle = s.block.angle  # angle first: setting it rotates about the centre of gravity
    d.block.position = s.block.position
    d.block.velocity = s.block.velocity
    d.block.angular_velocity = s.block.angular_velocity
    d.agent.position = s.agent.position
    d.agent.velocity = s.agent.velocity
    d.space.reindex_shapes_for_body(d.block)
    d.space.reindex_shapes_for_body(d.agent)


def coverage_to_reward(coverage: float) -> float:
    return float(np.clip(coverage / SUCCESS_COVERAGE, 0.0, 1.0))


def episode_score(rewards) -> float:
    """Diffusion Policy's Push-T score: the max reward over the episode's steps."""
    rewards = np.asarray(rewards, dtype=np.float64)
    return float(rewards.max()) if rewards.size else 0.0


def is_success(max_coverage: float) -> bool:
    return bool(max_coverage >= SUCCESS_COVERAGE)


class PushTTask:
    """Push-T under Diffusion Policy's protocol (score = max reward; test seeds from 100000)."""

    name = "pusht"
    obs_dim = OBS_DIM
    obs_shapes = None
    action_dim = ACTION_DIM
    max_steps = MAX_EPISODE_STEPS
    test_seed_start = TEST_SEED_START
    default_batch_size = None  # envs are cheap: all episodes in lockstep

    def make_env(self, **kwargs) -> gym.Env:
        return make_env(**kwargs)

    def observe(self, obs: dict) -> np.ndarray:
        return flatten_obs(obs)

    @staticmethod
    def copy_state(src: gym.Env, dst: gym.Env) -> None:
        copy_state(src, dst)

    # an expert episode succeeds once progress(info) reaches success_progress
    success_progress = SUCCESS_COVERAGE

    @staticmethod
    def progress(info: dict) -> float:
        return float(info.get("coverage", 0.0))

    def episode_metrics(self, rewards, infos) -> tuple[float, bool]:
        max_coverage = max((info.get("coverage", 0.0) for info in infos), default=0.0)
        return episode_score(rewards), is_success(max_coverage)


IMAGE_SHAPES = {"image": (3, 96, 96), "agent_pos": (2,)}  # Diffusion Policy's image Push-T shape_meta, in its order


class PushTImageTask(PushTTask):
    """Push-T observed as Diffusion Policy's image Push-T: gym-pusht's 96 x 96 RGB render and the agent position
    (``pixels_agent_pos``), packed (:func:`evo_opt.sim.tasks.wrappers.pack`) for its hybrid image checkpoints."""

    name = "pusht_image"
    obs_shapes = IMAGE_SHAPES
    obs_dim = packed_size(IMAGE_SHAPES)

    def make_env(self, **kwargs) -> gym.Env:
        return make_env(self.observe, self.obs_dim, **{"obs_type": "pixels_agent_pos", "observation_width": 96,
                                                       "observation_height": 96, **kwargs})

    def observe(self, obs: dict) -> np.ndarray:
        return pack({"image": obs["pixels"], "agent_pos": obs["agent_pos"]}, self.obs_shapes)
