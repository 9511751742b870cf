"""Kitchen (Relay Policy Learning's Franka kitchen, as Diffusion Policy evaluates it) on Gymnasium-Robotics'
``FrankaKitchen-v1`` (MuJoCo).

A Franka arm in a kitchen with seven things to do: open the microwave, move the kettle, turn the bottom or top
burner's knob, flip the light switch, slide the sliding cabinet, open the hinge cabinet. Metrics, per episode:
``p_x`` = the episode completed at least ``x`` of them (x = 1..4), each counted once, in any order (a subtask is
complete when its joints come within 0.3 of their goal, Gymnasium-Robotics' own test). The score the search
maximises is the fraction of four completed (0, 0.25, .., 1: graded, and 1 exactly on a p4 episode).

Observation (59): Gymnasium-Robotics' ``observation`` vector: the robot's 9 joint positions and 9 velocities, the
kitchen's 21 object joint positions and 20 velocities, with that env's observation noise. Action (9): the 7 arm
joints' and 2 fingers' velocities in [-1, 1] (that env's scale: 2 rad/s, as position targets for its actuators).
An episode is 280 steps (12.5 Hz) and ends early once four subtasks are complete.

Differences from the original (D4RL's ``kitchen-*`` envs, Diffusion Policy's ``kitchen`` runner): the same model and
control; its 60-dim observation (the 30 positions and a 30-dim goal) is here the 59 positions and velocities
without the goal, since every subtask counts, and as in the original the start is fixed (only the observation
noise differs from seed to seed).
"""

from __future__ import annotations

import copy

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np

SUBTASKS = ("microwave", "kettle", "bottom burner", "top burner", "light switch", "slide cabinet", "hinge cabinet")
STAGES = 4  # p1..p4, as the original's four-subtask episodes
OBS_DIM, ACTION_DIM = 59, 9
MAX_EPISODE_STEPS = 280
TEST_SEED_START = 100000

gym.register_envs(gymnasium_robotics)


class KitchenEnv(gym.Env):
    """``FrankaKitchen-v1`` with every subtask to complete and a flat observation; ``info`` holds ``completed``
    (the subtasks completed so far, in order) and ``p1``..``p4`` of this step; terminated once four are."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(self, render_mode: str | None = None):
        self.kitchen = gym.make("FrankaKitchen-v1", tasks_to_complete=list(SUBTASKS), terminate_on_tasks_completed=False,
                                render_mode=render_mode).unwrapped
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)

    @property
    def model(self) -> mujoco.MjModel:
        return self.kitchen.model

    @property
    def data(self) -> mujoco.MjData:
        return self.kitchen.data

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        obs, _ = self.kitchen.reset(seed=seed)
        self.raw_obs = self._flat(obs)  # the last observation (drawing it again would draw new noise)
        return self.raw_obs, self._info()

    def step(self, action):
        obs, _, _, _, _ = self.kitchen.step(np.asarray(action, dtype=np.float64))
        info = self._info()
        self.raw_obs = self._flat(obs)
        return self.raw_obs, progress(info), bool(info["p4"]), False, info

    def completed(self) -> list[str]:
        return list(self.kitchen.episode_task_completions)

    def _info(self) -> dict:
        done = self.completed()
        return {"completed": done, **{f"p{x}": float(len(done) >= x) for x in range(1, STAGES + 1)}}

    @staticmethod
    def _flat(obs) -> np.ndarray:
        return np.asarray(obs["observation"], dtype=np.float32)

    def render(self):
        return self.kitchen.render()

    def close(self):
        self.kitchen.close()


def progress(info: dict) -> float:
    """The fraction of the four subtasks completed (0, 0.25, .., 1)."""
    return min(len(info.get("completed", ())), STAGES) / STAGES


class KitchenTask:
    """Kitchen under Diffusion Policy's protocol: 280 steps, score = the fraction of four subtasks completed,
    success = four (p4)."""

    name = "kitchen"
    obs_dim, obs_shapes, action_dim = OBS_DIM, None, ACTION_DIM
    max_steps = MAX_EPISODE_STEPS
    test_seed_start = TEST_SEED_START
    default_batch_size = None  # envs are cheap (3.5 ms a step): all episodes in lockstep
    success_progress = 1.0  # four subtasks

    def make_env(self, **kwargs) -> gym.Env:
        return gym.wrappers.TimeLimit(KitchenEnv(**kwargs), MAX_EPISODE_STEPS)

    def observe(self, raw_obs) -> np.ndarray:
        return np.asarray(raw_obs, dtype=np.float32)

    progress = staticmethod(progress)

    def episode_metrics(self, rewards, infos) -> tuple[float, bool]:
        return max(rewards, default=0.0), any(info.get("p4", 0.0) for info in infos)

    @staticmethod
    def episode_values(infos) -> dict:
        """The paper's p_x of one episode: at least x subtasks completed by some step."""
        most = max((len(i.get("completed", ())) for i in infos), default=0)
        return {f"p{x}": float(most >= x) for x in range(1, STAGES + 1)}

    @staticmethod
    def copy_state(src: gym.Env, dst: gym.Env) -> None:
        s, d = src.unwrapped.kitchen, dst.unwrapped.kitchen
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(s.model, spec))
        mujoco.mj_getState(s.model, s.data, state, spec)
        mujoco.mj_setState(d.model, d.data, state, spec)
        mujoco.mj_forward(d.model, d.data)
        d.robot_env._last_robot_qpos = s.robot_env._last_robot_qpos.copy()  # the velocity action's reference
        d.robot_env._np_random = copy.deepcopy(s.robot_env.np_random)  # the observation noise's stream
        d.tasks_to_complete = copy.copy(s.tasks_to_complete)
        d.episode_task_completions = list(s.episode_task_completions)
