"""The Task protocol and registry, and the episode protocol's Gymnasium wrappers (evo_opt.sim.tasks.wrappers)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import TimeLimit

from evo_opt.sim.tasks import TASKS, Task, get_task
from evo_opt.sim.tasks.wrappers import policy_env


class CountingTask:
    """Stand-in for a new task (one module, one registry entry): each step's observation is the step count,
    the episode terminates after ``3 + seed`` steps, and its score is the number of steps it ran."""

    name, obs_dim, action_dim, max_steps, test_seed_start, default_batch_size = "counting", 1, 1, 50, 0, None
    obs_shapes = None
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
    from evo_opt.sim.evaluate import Evaluation, evaluate

    class ZeroPolicy:  # stand-in for a policy: chunks of zero actions
        class config:
            n_obs_steps, n_action_steps, obs_dim, action_dim, obs_shapes = 2, 4, 1, 1, None

        def predict_action(self, obs_dict, generator=None):
            return {"action": torch.zeros(obs_dict["obs"].shape[0], 4, 1)}

    monkeypatch.setitem(TASKS, "counting", ("tests.test_tasks:CountingTask", None))
    result = evaluate(ZeroPolicy(), "counting", n_episodes=3, seed_start=0, progress=False)
    assert [e["score"] for e in result["per_episode"]] == [3.0, 4.0, 5.0] and result["success_rate"] == 1.0
    # the record's keys, in order, are those its type names (values: only for a task with its own metrics)
    assert list(result) == [k for k in Evaluation.__annotations__ if k in Evaluation.__required_keys__]
    assert Evaluation.__optional_keys__ == {"values"}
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



# Diffusion Policy's 9 Push-T keypoints in the T's body frame, as evo_opt.sim.tasks.pusht_keypoints computes them (equal
# to Diffusion Policy's own PymunkKeypointManager.create_from_pusht_env: docs/own_checkpoint.md)
DP_BLOCK_KEYPOINTS = [[9.26978671, 90.04097352], [-60.98347236, -1.18672976], [60.91275558, -1.39336422],
                      [-0.27050344, 25.54362499], [-14.06492758, 122.81585355], [39.0027385, 32.85740428],
                      [-39.96641442, 32.72965545], [-16.82434438, 62.86317892], [23.54146122, -1.70028811]]


def test_pusht_keypoints_are_diffusion_policys_and_follow_the_block():
    from evo_opt.sim.tasks.pusht_keypoints import block_keypoints, farthest_points, keypoint_observation

    kp = block_keypoints()
    assert np.allclose(kp, DP_BLOCK_KEYPOINTS, atol=1e-8, rtol=0)
    # on the drawn T (bar 120 x 30 over a 30 x 90 stem, a 2-pixel outline, plus the [0, 1) shift)
    assert (kp[:, 0] > -63).all() and (kp[:, 0] < 63).all() and (kp[:, 1] > -3).all() and (kp[:, 1] < 124).all()
    # farthest point sampling: each point is the farthest from those before it
    line = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [7.0, 0.0]])
    assert farthest_points(line, 3, 0).tolist() == [[0.0, 0.0], [7.0, 0.0], [3.0, 0.0]]
    # placed by the block's pose: rotated about the body origin, then moved; the agent position last
    angle, position, agent = 0.7, np.array([200.0, 310.0]), np.array([50.0, 60.0])
    obs = keypoint_observation(np.array([*agent, *position, angle]))
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    assert obs.shape == (20,) and obs.dtype == np.float32
    assert np.allclose(obs[:18].reshape(9, 2), kp @ rotation.T + position, atol=1e-4) and obs[18:].tolist() == [50.0, 60.0]
    # in an episode: the task's observation of the simulator's state, the block's pose from its body
    task = get_task("pusht_keypoints")
    env = task.make_env()
    try:
        obs, _ = env.reset(seed=100000)
        block = env.unwrapped.block
        expected = kp @ np.array([[np.cos(block.angle), -np.sin(block.angle)], [np.sin(block.angle), np.cos(block.angle)]]).T
        assert np.allclose(obs[:18].reshape(9, 2), expected + np.array(block.position), atol=1e-3)
        assert np.allclose(obs[18:], env.unwrapped.agent.position)
    finally:
        env.close()


def tiny_image_policy(obs_shapes):
    """An untrained hybrid image DP-T (small transformer) with Diffusion Policy's image normalizer (x -> 2x - 1)."""
    from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
    from evo_opt.policy.vision import encoder_output_dim

    torch.manual_seed(0)
    config = PolicyConfig(obs_dim=encoder_output_dim(obs_shapes), action_dim=2, horizon=10, n_layer=2, n_emb=32,
                          num_inference_steps=4, obs_shapes=obs_shapes, crop_shape=(84, 84))
    policy = DiffusionPolicy.build(config).eval()
    for key, shape in obs_shapes.items():
        norm = policy.obs_normalizers[key]
        norm.scale.fill_(2.0 if len(shape) == 3 else 2 / 512), norm.offset.fill_(-1.0)
    policy.action_normalizer.scale.fill_(2 / 512), policy.action_normalizer.offset.fill_(-1.0)
    return policy


def test_pusht_image_observes_gym_pushts_render_and_the_agent_packed_for_a_hybrid_policy():
    from evo_opt.sim.evaluate import evaluate
    from evo_opt.sim.tasks import check_policy_fits
    from evo_opt.sim.tasks.pusht import ENV_ID

    task = get_task("pusht_image")
    obs, _ = task.make_env().reset(seed=3)
    raw, _ = gym.make(ENV_ID, obs_type="pixels_agent_pos", disable_env_checker=True).reset(seed=3)
    image = np.moveaxis(raw["pixels"], -1, 0) / 255.0  # (C, H, W) in [0, 1], as Diffusion Policy's image env gives it
    assert obs.shape == (3 * 96 * 96 + 2,) and np.allclose(obs[:-2].reshape(3, 96, 96), image) and np.array_equal(obs[-2:], raw["agent_pos"])
    policy = tiny_image_policy(task.obs_shapes)
    check_policy_fits(task, policy.config)
    history = torch.from_numpy(np.stack([obs, obs])[None])  # (B, To, packed)
    as_dict = {"image": torch.from_numpy(image).float()[None, None].repeat(1, 2, 1, 1, 1),
               "agent_pos": torch.from_numpy(raw["agent_pos"]).float()[None, None].repeat(1, 2, 1)}
    assert torch.allclose(policy.condition(history), policy.condition(as_dict), atol=1e-6)  # packed = Diffusion Policy's dict
    with pytest.raises(ValueError, match=r"^the policy observes image \(3, 96, 96\), agent_pos \(2,\) and acts with 2; "
                                         r"task 'pusht' observes 18 numbers and acts with 2 \(task pusht_image fits it\)$"):
        check_policy_fits(get_task("pusht"), policy.config)
    here, spawned = (evaluate(policy, "pusht_image", 2, seed_start=0, workers=w) for w in (0, 1))
    assert here["n_episodes"] == 2 and here["mean_score"] == spawned["mean_score"]
