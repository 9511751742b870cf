"""The Task protocol and registry, and the episode protocol's Gymnasium wrappers (evo_opt.tasks.wrappers)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import TimeLimit

from evo_opt.tasks import TASKS, Task, get_task
from evo_opt.tasks.wrappers import policy_env


class CountingTask:
    """Stand-in for a new task (one module, one registry entry): each step's observation is the step count,
    the episode terminates after ``3 + seed`` steps, and its score is the number of steps it ran."""

    name, obs_dim, action_dim, max_steps, test_seed_start, default_batch_size = "counting", 1, 1, 50, 0, None
    success_progress = 1.0

    class Env(gym.Env):
        observation_space = action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            self.t, self.end = 0, 3 + seed
            return np.zeros(1, np.float32), {}

        def step(self, action):
            self.t += 1
            return np.full(1, self.t, np.float32), float(self.t), self.t == self.end, False, {"t": self.t}

    def make_env(self, **kwargs):
        return TimeLimit(self.Env(), self.max_steps)

    def observe(self, raw_obs):
        return raw_obs

    def episode_metrics(self, rewards, infos):
        return float(len(rewards)), infos[-1]["t"] == len(rewards)

    def progress(self, info):
        return 0.0

    def copy_state(self, src, dst):
        dst.unwrapped.t, dst.unwrapped.end = src.unwrapped.t, src.unwrapped.end


def test_action_chunks_and_observation_history():
    env = policy_env(CountingTask().make_env(), n_obs_steps=2, n_action_steps=4)
    history, _ = env.reset(seed=3)  # ends after 6 steps
    assert history.shape == (2, 1) and history.dtype == np.float32 and history.tolist() == [[0.0], [0.0]]  # first obs repeated
    history, reward, terminated, truncated, info = env.step(np.zeros((4, 1), np.float32))
    assert history.tolist() == [[3.0], [4.0]] and info["rewards"] == [1.0, 2.0, 3.0, 4.0] and reward == 4.0
    assert not terminated and [i["t"] for i in info["infos"]] == [1, 2, 3, 4]
    history, _, terminated, truncated, info = env.step(np.zeros((4, 1), np.float32))
    assert terminated and not truncated and info["rewards"] == [5.0, 6.0]  # the chunk stops at the episode's end
    assert history.tolist() == [[5.0], [6.0]]


def test_the_time_limit_is_the_envs_own():
    env = policy_env(TimeLimit(CountingTask.Env(), 5), n_obs_steps=1, n_action_steps=4)
    env.reset(seed=100)
    assert not env.step(np.zeros((4, 1)))[3]
    _, _, terminated, truncated, info = env.step(np.zeros((4, 1)))
    assert truncated and not terminated and len(info["rewards"]) == 1


def test_a_new_task_is_one_registry_entry(monkeypatch):
    from evo_opt.evaluate import evaluate

    class ZeroPolicy:  # stand-in for a policy: chunks of zero actions
        class config:
            n_obs_steps, n_action_steps = 2, 4

        def predict_action(self, obs_dict, generator=None):
            return {"action": torch.zeros(obs_dict["obs"].shape[0], 4, 1)}

    monkeypatch.setitem(TASKS, "counting", ("tests.test_tasks:CountingTask", None))
    result = evaluate(ZeroPolicy(), "counting", n_episodes=3, seed_start=0, progress=False)
    assert [e["score"] for e in result["per_episode"]] == [3.0, 4.0, 5.0] and result["success_rate"] == 1.0
    monkeypatch.setitem(TASKS, "needs", ("tests.test_tasks:CountingTask", "no_such_simulator"))
    with pytest.raises(ValueError, match="task 'needs' needs no_such_simulator, not installed here"):
        get_task("needs")


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_registered_task_keeps_the_protocol(name):
    """Each task has the protocol's members, and make_env gives flat float32 observations and its TimeLimit."""
    pytest.importorskip(TASKS[name][1] or "gymnasium")
    task = get_task(name)
    members = set(Task.__annotations__) | {m for m in vars(Task) if not m.startswith("_")}
    assert {m for m in members if not hasattr(task, m)} == set()
    env = task.make_env()
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (task.obs_dim,) and obs.dtype == np.float32 and env.action_space.shape == (task.action_dim,)
        limits, e = [], env
        while isinstance(e, gym.Wrapper):
            limits += [e] if isinstance(e, TimeLimit) else []
            e = e.env
        assert len(limits) == 1 and limits[0]._max_episode_steps == task.max_steps
        assert np.array_equal(task.observe(env.unwrapped.raw_obs if hasattr(env.unwrapped, "raw_obs")
                                           else env.unwrapped.get_obs()), obs)
    finally:
        env.close()

