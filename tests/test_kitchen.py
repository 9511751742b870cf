"""Kitchen on Gymnasium-Robotics' FrankaKitchen-v1: a seed fixes the episode, p1..p4 count the subtasks the kitchen's
own test completes, and the scripted expert completes its first subtask in a short episode."""

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")

from evo_opt.sim.tasks import get_expert, get_task  # noqa: E402

TASK = get_task("kitchen")


def play(env, actions):
    return [env.step(a) for a in actions]


def test_a_seed_fixes_the_observation_noise_and_the_steps():
    a, b = TASK.make_env(), TASK.make_env()
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 9))
    first, _ = a.reset(seed=7)
    assert first.shape == (TASK.obs_dim,) and first.dtype == np.float32
    assert np.array_equal(first, b.reset(seed=7)[0]) and not np.array_equal(first, b.reset(seed=8)[0])
    b.reset(seed=7)
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(play(a, actions), play(b, actions)))


def set_joint(env, name: str, value: float) -> None:
    import mujoco

    u = env.unwrapped
    u.data.qpos[u.model.jnt_qposadr[u.model.joint(name).id]] = value
    mujoco.mj_forward(u.model, u.data)


def hold(env) -> dict:
    """One step that keeps the arm where it is; the step's info."""
    return env.step(np.zeros(9))[-1]


def test_p_x_count_the_subtasks_the_kitchen_completes():
    env = TASK.make_env()
    env.reset(seed=0)
    info = hold(env)
    assert info["completed"] == [] and [info[f"p{x}"] for x in range(1, 5)] == [0.0] * 4
    set_joint(env, "microwave", -0.3)  # 0.45 from its goal of -0.75: not open enough (the kitchen's threshold is 0.3)
    assert hold(env)["completed"] == []
    opened = [("microwave", -0.75), ("slide_cabinet", 0.37), ("knob_Joint_2", -0.88), ("knob_Joint_4", -0.92)]
    for k, (joint, goal) in enumerate(opened, start=1):
        set_joint(env, joint, goal)
        _, reward, terminated, _, info = env.step(np.zeros(9))
        assert len(info["completed"]) == k and reward == k / 4 and terminated == (k == 4)
        assert [info[f"p{x}"] for x in range(1, 5)] == [float(k >= x) for x in range(1, 5)]
    infos = [{"completed": []}, {"completed": ["microwave", "kettle"]}, {"completed": ["microwave"]}]
    assert TASK.episode_values(infos) == {"p1": 1.0, "p2": 1.0, "p3": 0.0, "p4": 0.0}
    assert TASK.episode_metrics([0.0, 0.5, 0.25], infos) == (0.5, False)


def test_an_idle_arm_completes_nothing():
    env = TASK.make_env()
    env.reset(seed=3)
    infos = [step[-1] for step in play(env, np.zeros((20, 9)))]
    assert TASK.episode_values(infos) == {"p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": 0.0}


def test_the_expert_completes_its_first_subtask_in_a_short_episode():
    env, Expert = TASK.make_env(), get_expert("kitchen")
    env.reset(seed=1)
    expert = Expert(np.random.default_rng(1))
    expert.reset(env)
    first = expert.todo[0]
    infos = [env.step(expert.act(env))[-1] for _ in range(90)]
    assert infos[-1]["completed"][:1] == [first] and TASK.episode_values(infos)["p1"] == 1.0


def test_a_copied_state_steps_as_its_source():
    a, b = TASK.make_env(), TASK.make_env()
    a.reset(seed=4), b.reset(seed=5)
    play(a, np.full((5, 9), 0.3))
    TASK.copy_state(a, b)
    actions = np.random.default_rng(1).uniform(-1, 1, (10, 9))
    assert all(np.allclose(x[0], y[0]) for x, y in zip(play(a, actions), play(b, actions)))
