"""Block Push on MuJoCo: a seed fixes the episode, p1 / p2 read the blocks against the targets, and the scripted expert
reaches the first target in a short episode."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from evo_opt.sim.tasks import get_expert, get_task  # noqa: E402
from evo_opt.sim.tasks.blockpush import HALF, in_targets  # noqa: E402

TASK = get_task("blockpush")


def play(env, actions):
    return [env.step(a) for a in actions]


def test_a_seed_fixes_the_start_and_the_steps():
    a, b = TASK.make_env(), TASK.make_env()
    actions = np.random.default_rng(0).uniform((0.1, -0.5), (0.75, 0.5), (40, 2))
    first, _ = a.reset(seed=7)
    assert np.array_equal(first, b.reset(seed=7)[0]) and not np.array_equal(first, b.reset(seed=8)[0])
    b.reset(seed=7)
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(play(a, actions), play(b, actions)))


def put_blocks(env, xy):
    u = env.unwrapped
    for adr, p in zip(u._block_qpos, xy):
        u.data.qpos[adr:adr + 3] = [p[0], p[1], HALF]
    u.data.qvel[:] = 0
    import mujoco

    mujoco.mj_forward(u.model, u.data)


def test_p1_and_p2_read_the_blocks_against_the_targets():
    env = TASK.make_env()
    env.reset(seed=0)
    targets = env.unwrapped.targets()
    far = np.array([[-0.2, 0.2], [-0.2, -0.2]])
    cases = {"none": (far, (0, 0)), "one": (np.stack([targets[1], far[1]]), (1, 0)),
             "both, crossed": (targets[::-1] + 0.01, (1, 1)), "both on one target": (np.stack([targets[0], targets[0] + 0.045]), (1, 0))}
    for name, (blocks, expected) in cases.items():
        assert in_targets(blocks, targets) == tuple(map(bool, expected)), name
    hold = env.unwrapped.effector_target.copy()
    put_blocks(env, np.stack([targets[1], far[1]]))
    _, reward, terminated, _, info = env.step(hold)
    assert (info["p1"], info["p2"], reward, terminated) == (1.0, 0.0, 0.5, False)
    put_blocks(env, targets[::-1])
    _, reward, terminated, _, info = env.step(hold)
    assert (info["p1"], info["p2"], reward, terminated) == (1.0, 1.0, 1.0, True)
    infos = [{"p1": 0.0, "p2": 0.0}, {"p1": 1.0, "p2": 0.0}, {"p1": 0.0, "p2": 0.0}]
    assert TASK.episode_values(infos) == {"p1": 1.0, "p2": 0.0}
    assert TASK.episode_metrics([0.0, 0.5, 0.0], infos) == (0.5, False)


def test_an_idle_effector_scores_nothing():
    env = TASK.make_env()
    env.reset(seed=3)
    infos = [step[-1] for step in play(env, np.repeat(env.unwrapped.effector_target[None], 30, 0))]
    assert TASK.episode_values(infos) == {"p1": 0.0, "p2": 0.0}


def test_the_expert_reaches_the_first_target_in_a_short_episode():
    env, Expert = TASK.make_env(), get_expert("blockpush")
    env.reset(seed=1)
    expert = Expert(np.random.default_rng(1))
    expert.reset(env)
    infos = []
    for _ in range(60):
        infos.append(env.step(expert.act(env))[-1])
    assert TASK.episode_values(infos)["p1"] == 1.0


def test_a_copied_state_steps_as_its_source():
    a, b = TASK.make_env(), TASK.make_env()
    a.reset(seed=4), b.reset(seed=5)
    play(a, np.full((10, 2), 0.4))
    TASK.copy_state(a, b)
    actions = np.random.default_rng(1).uniform((0.1, -0.5), (0.75, 0.5), (20, 2))
    assert all(np.allclose(x[0], y[0]) for x, y in zip(play(a, actions), play(b, actions)))


def test_an_evaluation_records_each_episodes_p1_and_p2_and_their_means():
    from evo_opt.sim.evaluate import evaluate

    class StillPolicy:  # stand-in for a policy: the effector target where it is (obs[8:10]), so no block moves
        class config:
            n_obs_steps, n_action_steps, obs_dim, action_dim, obs_shapes = 2, 8, 16, 2, None

        def predict_action(self, obs_dict, generator=None):
            return {"action": obs_dict["obs"][:, -1:, 8:10].repeat(1, 8, 1)}

    result = evaluate(StillPolicy(), "blockpush", n_episodes=2, progress=False)
    assert result["values"] == {"p1": 0.0, "p2": 0.0} and result["mean_score"] == 0.0
    assert [e["values"] for e in result["per_episode"]] == [{"p1": 0.0, "p2": 0.0}] * 2
