"""Fast checks of the Push-T helpers, the demo file format and the scripted expert."""

import numpy as np
import pytest

from evo_opt.sim.demos import load_demos, run_expert_episode, save_demos
from evo_opt.sim.tasks.pusht import (
    SUCCESS_COVERAGE,
    coverage_to_reward,
    episode_score,
    flatten_obs,
    make_env,
)
from evo_opt.sim.tasks.pusht_expert import PushTExpert

EXPERT_SEED = 7  # verified: solved in ~80 steps (< 1 s)


@pytest.fixture(scope="module")
def env():
    e = make_env()
    yield e
    e.close()


def test_flatten_obs_shape_dtype(env):
    x, _ = env.reset(seed=0)  # make_env's observations are flat: flatten_obs of gym-pusht's dict
    obs = env.unwrapped.get_obs()
    assert x.shape == (18,) and x.dtype == np.float32 and np.array_equal(x, flatten_obs(obs))
    np.testing.assert_allclose(x[:16], obs["environment_state"], rtol=1e-6)
    np.testing.assert_allclose(x[16:], obs["agent_pos"], rtol=1e-6)


def test_keypoints_are_block_vertices(env):
    env.reset(seed=3)
    u = env.unwrapped
    kp = flatten_obs(u.get_obs())[:16].reshape(8, 2)
    body = [(-60, 0), (60, 0), (60, 30), (-60, 30), (-15, 30), (15, 30), (15, 120), (-15, 120)]
    world = np.array([u.block.local_to_world(v) for v in body])
    np.testing.assert_allclose(kp, world, atol=1e-3)


def test_same_seed_same_obs(env):
    a = env.reset(seed=123)[0]
    b = env.reset(seed=123)[0]
    c = env.reset(seed=124)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_score_is_max_reward(env):
    # block started partly over the goal, then pushed away: a non-constant reward stream
    env.reset(seed=5, options={"reset_to_state": [100.0, 100.0, 256.0, 256.0, np.pi / 4]})
    rng = np.random.default_rng(0)
    agent = np.array(env.unwrapped.agent.position)
    block = np.array(env.unwrapped.block.position)
    rewards, covs = [], []
    for t in range(40):  # sweep the agent through the block so the reward changes
        a = np.clip(agent + (block - agent) * min(1.0, (t + 1) / 20) + rng.normal(0, 2, 2), 0, 512)
        _, r, term, trunc, info = env.step(a.astype(np.float32))
        rewards.append(r)
        covs.append(info["coverage"])
        assert r == pytest.approx(coverage_to_reward(info["coverage"]))
        if term or trunc:
            break
    assert episode_score(rewards) == pytest.approx(max(rewards))
    assert episode_score(rewards) == pytest.approx(min(1.0, max(covs) / SUCCESS_COVERAGE))
    assert len(set(np.round(rewards, 6))) > 1


def test_demo_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    eps = [
        {"obs": rng.random((n, 18), dtype=np.float32) * 512, "action": rng.random((n, 2), dtype=np.float32),
         "seed": s}
        for n, s in [(5, 11), (3, 42), (7, 9)]
    ]
    meta = {"task": "pusht", "n_kept": 3}
    path = tmp_path / "demos.npz"
    save_demos(path, eps, meta)
    d = load_demos(path)
    assert d["obs"].dtype == np.float32 and d["obs"].shape == (15, 18)
    assert d["action"].dtype == np.float32 and d["action"].shape == (15, 2)
    assert d["episode_ends"].dtype == np.int64 and d["episode_ends"].tolist() == [5, 8, 15]
    assert d["seeds"].dtype == np.int64 and d["seeds"].tolist() == [11, 42, 9]
    assert d["meta"] == meta
    np.testing.assert_array_equal(d["obs"][5:8], eps[1]["obs"])
    np.testing.assert_array_equal(d["action"][8:], eps[2]["action"])


def test_several_demo_files_load_as_one(tmp_path):
    from evo_opt.sim.demos import load_many

    rng = np.random.default_rng(1)
    for name, lengths in (("a", (2, 3)), ("b", (4,))):
        eps = [{"obs": rng.random((n, 18), dtype=np.float32), "action": rng.random((n, 2), dtype=np.float32), "seed": n}
               for n in lengths]
        save_demos(tmp_path / f"{name}.npz", eps, {"task": "pusht", "file": name})
    d = load_many([tmp_path / "a.npz", tmp_path / "b.npz"])
    assert d["episode_ends"].tolist() == [2, 5, 9] and d["obs"].shape == (9, 18) and d["seeds"].tolist() == [2, 3, 4]
    np.testing.assert_array_equal(d["action"][5:], load_demos(tmp_path / "b.npz")["action"])
    assert d["meta"]["file"] == "a"


def test_expert_solves_fixed_seed(env):
    expert = PushTExpert(np.random.default_rng([0, EXPERT_SEED]))
    ep = run_expert_episode(env, expert, EXPERT_SEED, max_steps=300)
    assert ep["success"] and ep["max_progress"] >= SUCCESS_COVERAGE
    assert ep["steps"] <= 300
    acts = ep["action"]
    assert acts.dtype == np.float32 and acts.shape[1] == 2
    assert acts.min() >= 0 and acts.max() <= 512
    assert np.linalg.norm(np.diff(acts, axis=0), axis=1).max() <= expert.max_step + 1e-3
    assert ep["obs"].shape == (len(acts), 18)


def test_demos_do_not_depend_on_workers_and_noise_keeps_clean_labels(tmp_path):
    from evo_opt.demos import main as demos_main

    common = ["--episodes", "2", "--seed", "3", "--action-noise", "8", "--noisy-fraction", "1.0"]
    assert demos_main(common + ["--out", str(tmp_path / "a.npz")]) == 0
    assert demos_main(common + ["--workers", "2", "--out", str(tmp_path / "b.npz")]) == 0
    a, b = load_demos(tmp_path / "a.npz"), load_demos(tmp_path / "b.npz")
    for key in ("obs", "action", "episode_ends", "seeds"):
        np.testing.assert_array_equal(a[key], b[key])
    assert all(e["noisy"] for e in a["meta"]["episodes"])
    # labels are the expert's own targets: they move at most max_step px per step, the noise does not
    ends = np.concatenate([[0], a["episode_ends"]])
    for s, e in zip(ends[:-1], ends[1:]):
        assert np.linalg.norm(np.diff(a["action"][s:e], axis=0), axis=1).max() <= PushTExpert().max_step + 1e-3
