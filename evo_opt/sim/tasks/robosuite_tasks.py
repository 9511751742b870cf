"""Low-dim robosuite tasks (robosuite 1.5.1, mujoco 3.9.0) under Diffusion Policy's robomimic protocol.

Panda arm, OSC pose controller with delta input (robosuite's ``BASIC`` composite config), 7-dim
actions ``[dx, dy, dz, droll, dpitch, dyaw, gripper]`` in [-1, 1], 20 Hz, at most 400 steps.
The observation is robomimic's low-dim layout, in its order: ``object`` (robosuite's
``object-state``), ``robot0_eef_pos`` (3), ``robot0_eef_quat`` (4, xyzw) and
``robot0_gripper_qpos`` (2): the task's ``make_env`` flattens the bare env's dict observation so
(``RobosuiteTask.observe``) and adds Gymnasium's ``TimeLimit``. Success is the env's own ``_check_success()``; an episode ends at
its first success (score 1) or after 400 steps (score 0), so the score is the max reward of
Diffusion Policy's runner.

robosuite draws from the global ``np.random`` stream when it builds the model (e.g. Lift's cube
size) and when it places objects, so construction runs under a fixed seed (every process builds
the same model) and ``reset(seed=s)`` seeds the stream for the reset; the caller's global state is
restored afterwards. A seed gives the same scene in every process.
"""

from __future__ import annotations

import copy
import logging
import os
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from evo_opt.sim.tasks.wrappers import flat_observations, pack, packed_size

# offscreen rendering (cameras, GIFs) through EGL, which needs no display; MuJoCo picks its OpenGL backend when
# robosuite is first imported, which this module does (lazily, in RobosuiteEnv)
os.environ.setdefault("MUJOCO_GL", "egl")

MAX_EPISODE_STEPS = 400
TEST_SEED_START = 100000
OBS_KEYS = ("object-state", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
ROBOMIMIC_CAMERAS = ("agentview", "robot0_eye_in_hand")  # robomimic's image datasets, 84 x 84
# robosuite env name and the size of its object-state vector
ENVS = {"lift": ("Lift", 10), "can": ("PickPlaceCan", 14), "square": ("NutAssemblySquare", 14)}


CONSTRUCTION_SEED = 0


@contextmanager
def _global_np_seed(seed: int):
    """Run robosuite code that draws from the global ``np.random`` under ``seed``; restore it after."""
    state = np.random.get_state()
    np.random.seed(int(seed) % 2**32)
    try:
        yield
    finally:
        np.random.set_state(state)


def _quiet_robosuite() -> None:
    """robosuite logs a warning per unused part controller on every make; keep errors only."""
    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)


class RobosuiteEnv(gym.Env):
    """A robosuite env behind the gymnasium API (reset(seed) -> obs, info; step -> 5-tuple), with robosuite's
    dict observation of :data:`OBS_KEYS` (the step limit is the task's TimeLimit). ``cameras`` adds their
    images to it (``<camera>_image``, uint8 ``camera_size`` x ``camera_size`` x 3, robosuite's rows bottom to
    top), as robomimic's image datasets observe (:data:`ROBOMIMIC_CAMERAS` at 84 x 84)."""

    metadata = {"render_modes": ["rgb_array"]}
    camera, render_size = "agentview", 256

    def __init__(self, env_name: str, max_episode_steps: int = MAX_EPISODE_STEPS, render_mode: str | None = None,
                 cameras: tuple[str, ...] = (), camera_size: int = 84):
        import robosuite as suite
        from robosuite.controllers import load_composite_controller_config

        _quiet_robosuite()  # after the import: importing robosuite sets its logger to INFO
        with _global_np_seed(CONSTRUCTION_SEED):
            self.env = suite.make(
                env_name, robots="Panda", controller_configs=load_composite_controller_config(controller="BASIC"),
                has_renderer=False, has_offscreen_renderer=render_mode == "rgb_array" or bool(cameras),
                use_camera_obs=bool(cameras), camera_names=list(cameras) or "agentview", camera_heights=camera_size,
                camera_widths=camera_size, use_object_obs=True,
                reward_shaping=False, control_freq=20, horizon=max_episode_steps, ignore_done=True, hard_reset=False)
            obs = self.env.reset()
        low, high = self.env.action_spec
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32))
        self.observation_space = gym.spaces.Dict(
            {k: gym.spaces.Box(-np.inf, np.inf, np.shape(obs[k]), np.float32) for k in OBS_KEYS}
            | {f"{c}_image": gym.spaces.Box(0, 255, np.shape(obs[f"{c}_image"]), np.uint8) for c in cameras})
        self.raw_obs: dict = obs
        self.render_mode = render_mode

    def render(self) -> np.ndarray:
        """The agent-view camera (rgb_array); offscreen rendering needs an OpenGL backend, e.g. MUJOCO_GL=egl."""
        image = self.env.sim.render(camera_name=self.camera, width=self.render_size, height=self.render_size)
        return image[::-1]  # MuJoCo's rows run bottom to top

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        if seed is None:
            obs = self.env.reset()
        else:
            with _global_np_seed(seed):
                obs = self.env.reset()
        self.raw_obs = obs
        return obs, {"success": False}

    def step(self, action):
        obs, _, _, info = self.env.step(np.asarray(action, dtype=np.float64))
        self.raw_obs = obs
        success = bool(self.env._check_success())
        return obs, float(success), success, False, dict(info, success=success)

    def copy_state_from(self, src: "RobosuiteEnv") -> None:
        """Put this env into ``src``'s state, so that both step alike from here (same task).

        MuJoCo's integration state (positions, velocities, controls, solver warm start, time) is
        not all of it: robosuite keeps the OSC and gripper controllers' goals and update flags,
        the gripper's smoothed command and the observables' sampling state outside MuJoCo.
        """
        import mujoco

        s, d = src.env, self.env
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(s.sim.model._model, spec))
        mujoco.mj_getState(s.sim.model._model, s.sim.data._data, state, spec)
        mujoco.mj_setState(d.sim.model._model, d.sim.data._data, state, spec)
        d.sim.forward()
        for rs, rd in zip(s.robots, d.robots):
            for arm, gripper in rs.gripper.items():
                rd.gripper[arm].current_action = np.array(gripper.current_action, copy=True)
            for name, part in rs.composite_controller.part_controllers.items():
                target = rd.composite_controller.part_controllers[name]
                for attr, value in vars(part).items():
                    if value is None or isinstance(value, (np.ndarray, bool, int, float)):
                        setattr(target, attr, copy.copy(value))
        d._obs_cache = copy.deepcopy(s._obs_cache)
        d.cur_time, d.timestep = s.cur_time, s.timestep
        for name, observable in s._observables.items():
            d._observables[name]._time_since_last_sample = observable._time_since_last_sample
            d._observables[name]._current_observed_value = copy.deepcopy(observable._current_observed_value)
        self.raw_obs = src.raw_obs

    def close(self):
        self.env.close()


class RobosuiteTask:
    """A robosuite task under the robomimic protocol (score = success within 400 steps)."""

    max_steps = MAX_EPISODE_STEPS
    test_seed_start = TEST_SEED_START
    action_dim = 7
    # envs take seconds to build and stepping dominates: a few envs, refilled as episodes end
    default_batch_size = 10

    obs_shapes = None

    def __init__(self, name: str):
        self.name = name
        self.env_name, object_dim = ENVS[name]
        self.obs_dim = object_dim + 3 + 4 + 2

    def make_env(self, **kwargs) -> gym.Env:
        env = TimeLimit(RobosuiteEnv(self.env_name, max_episode_steps=self.max_steps, **kwargs), self.max_steps)
        return flat_observations(env, self.observe, self.obs_dim)

    @staticmethod
    def observe(obs: dict) -> np.ndarray:
        return np.concatenate([np.asarray(obs[k], dtype=np.float32).ravel() for k in OBS_KEYS])

    @staticmethod
    def copy_state(src: gym.Env, dst: gym.Env) -> None:
        dst.unwrapped.copy_state_from(src.unwrapped)

    success_progress = 1.0

    @staticmethod
    def progress(info: dict) -> float:
        return float(info.get("success", False))

    def episode_metrics(self, rewards, infos) -> tuple[float, bool]:
        success = any(info.get("success", False) for info in infos)
        return float(success), success


# robomimic's image datasets (and Diffusion Policy's robomimic image tasks): both cameras, then the robot's state
IMAGE_SHAPES = {"agentview_image": (3, 84, 84), "robot0_eye_in_hand_image": (3, 84, 84), "robot0_eef_pos": (3,),
                "robot0_eef_quat": (4,), "robot0_gripper_qpos": (2,)}


class RobosuiteImageTask(RobosuiteTask):
    """The task observed as robomimic's image datasets: agent-view and eye-in-hand 84 x 84 RGB (rows top to
    bottom, as robomimic flips robosuite's renders) and the robot's state, packed for hybrid image checkpoints."""

    obs_shapes = IMAGE_SHAPES

    def __init__(self, name: str):
        super().__init__(name)
        self.name, self.obs_dim = f"{name}_image", packed_size(IMAGE_SHAPES)

    def make_env(self, **kwargs) -> gym.Env:
        env = RobosuiteEnv(self.env_name, max_episode_steps=self.max_steps, cameras=ROBOMIMIC_CAMERAS, camera_size=84, **kwargs)
        return flat_observations(TimeLimit(env, self.max_steps), self.observe, self.obs_dim)

    def observe(self, obs: dict) -> np.ndarray:
        return pack({k: obs[k][::-1] if k.endswith("_image") else obs[k] for k in self.obs_shapes}, self.obs_shapes)


def LiftImageTask() -> RobosuiteImageTask:
    return RobosuiteImageTask("lift")


def CanImageTask() -> RobosuiteImageTask:
    return RobosuiteImageTask("can")


def SquareImageTask() -> RobosuiteImageTask:
    return RobosuiteImageTask("square")


def LiftTask() -> RobosuiteTask:
    return RobosuiteTask("lift")


def CanTask() -> RobosuiteTask:
    return RobosuiteTask("can")


def SquareTask() -> RobosuiteTask:
    return RobosuiteTask("square")
