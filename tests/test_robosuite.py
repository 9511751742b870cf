"""robosuite tasks (Lift): the gymnasium wrapper, seeded resets, the protocol, the scripted expert and the evaluator."""

import numpy as np
import pytest

from evo_opt.sim.demos import run_expert_episode
from evo_opt.sim.tasks import get_task
from evo_opt.sim.tasks.robosuite_experts import LiftExpert


@pytest.fixture(scope="module")
def lift():
    task = get_task("lift")
    env = task.make_env()
    yield task, env
    env.close()


def test_lift_observation_layout_and_seeded_resets(lift):
    task, env = lift
    a, _ = env.reset(seed=7)
    state = np.random.get_state()[1].copy()
    b, _ = env.reset(seed=7)
    c, _ = env.reset(seed=8)
    assert a.shape == (task.obs_dim,) == (19,) and env.action_space.shape == (7,)
    assert np.array_equal(a, b) and not np.allclose(a[:3], c[:3])  # the cube is placed from the seed
    assert np.array_equal(np.random.get_state()[1], state)  # the caller's global RNG is untouched
    raw = env.unwrapped.raw_obs
    assert np.allclose(c[:10], raw["object-state"]) and np.allclose(c[10:13], raw["robot0_eef_pos"])


def test_lift_protocol_no_success_without_acting(lift):
    task, env = lift
    env.reset(seed=3)
    infos, rewards = [], []
    for _ in range(5):
        _, r, terminated, truncated, info = env.step(np.zeros(7))
        rewards.append(r), infos.append(info)
    assert not terminated and not truncated
    assert task.episode_metrics(rewards, infos) == (0.0, False)
    assert task.episode_metrics([0.0, 1.0], [{"success": False}, {"success": True}]) == (1.0, True)


def test_lift_expert_lifts_the_cube(lift):
    task, env = lift
    ep = run_expert_episode(env, LiftExpert(np.random.default_rng(0)), reset_seed=11, max_steps=task.max_steps, task=task)
    assert ep["success"] and ep["steps"] < 150 and ep["score"] == 1.0
    assert ep["obs"].shape == (ep["steps"], 19) and ep["action"].shape == (ep["steps"], 7)
    assert np.abs(ep["action"]).max() <= 1.0


def test_copied_state_steps_like_the_original(lift):
    """DAgger's shadow env: after copy_state it steps exactly as the source (controller state included)."""
    task, source = lift
    copy = task.make_env()
    rng = np.random.default_rng(0)
    source.reset(seed=5)
    copy.reset(seed=0)
    for _ in range(40):
        source.step(rng.uniform(-1, 1, 7))
    task.copy_state(source, copy)
    for _ in range(30):
        action = rng.uniform(-1, 1, 7)
        a, b = source.step(action)[0], copy.step(action)[0]
        np.testing.assert_array_equal(a, b)
    copy.close()


def test_expert_resumes_in_the_phase_the_state_shows(lift):
    """A robosuite expert taking over (DAgger) descends if aligned over the object, carries on
    lifting if the gripper holds it, and otherwise approaches it with the gripper open."""
    task, env = lift
    env.reset(seed=11)
    expert = LiftExpert(np.random.default_rng(0))
    expert.reset(env)
    while expert.phase == 0:
        env.step(expert.act(env))
    env.step(expert.act(env))  # one step into the descent
    fresh = LiftExpert(np.random.default_rng(1))
    fresh.reset(env)
    fresh.resume(env, None)
    assert fresh.phase == 1
    for _ in range(150):
        env.step(expert.act(env))
        if expert.phase >= 3:
            break
    for _ in range(5):  # the fingers close on the cube
        env.step(expert.act(env))
    fresh = LiftExpert(np.random.default_rng(1))
    fresh.reset(env)
    fresh.resume(env, None)
    assert fresh.phase == 3 and fresh.act(env)[6] == 1.0  # keeps the gripper closed
    env.reset(seed=11)
    fresh.reset(env)
    fresh.resume(env, None)
    assert fresh.phase == 0 and fresh.act(env)[6] == -1.0  # nothing held: open, go to the cube


def test_lift_scene_is_the_same_in_every_process(lift):
    """robosuite draws the model (Lift's cube size) from the global np.random at construction."""
    import subprocess
    import sys

    task, env = lift
    code = ("import numpy as np; from evo_opt.sim.tasks import get_task; "
            "print(repr(get_task('lift').make_env().reset(seed=7)[0].tolist()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    other = np.array(eval(out.stdout.strip().splitlines()[-1]), dtype=np.float32)
    assert np.array_equal(other, env.reset(seed=7)[0])


def test_shipped_lift_policy_in_the_evaluator_with_workers():
    """The batched evaluator on robosuite: 2 env worker processes, 2 envs refilled for 3 episodes,
    the shipped Lift policy (uncached, sampled with DDIM at 8 steps, which keeps its score: docs/results_lift.md,
    Lift's frontier, and costs the test an eighth of the denoising); deterministic when repeated."""
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.sim.evaluate import LockstepEvaluator, evaluate

    policy = load_policy("checkpoints/lift").with_ddim(8)
    evaluator = LockstepEvaluator("lift", batch_size=2, workers=2)
    try:
        runs = [evaluate(policy, "lift", n_episodes=3, evaluator=evaluator, progress=False)
                for _ in range(2)]
    finally:
        evaluator.close()
    episodes = runs[0]["per_episode"]
    assert [e["seed"] for e in episodes] == [100000, 100001, 100002]
    assert runs[0]["per_episode"] == runs[1]["per_episode"]
    assert sum(e["success"] for e in episodes) >= 2  # the shipped policy lifts the cube
    assert all(e["steps"] <= 400 and e["score"] == float(e["success"]) for e in episodes)


def test_evaluate_writes_a_gif_of_a_robosuite_episode(tmp_path):
    """--gif renders robosuite offscreen (EGL, no display): it used to crash on the render_mode argument."""
    import subprocess
    import sys

    from PIL import Image

    gif = tmp_path / "lift.gif"
    proc = subprocess.run([sys.executable, "-m", "evo_opt.evaluate", "--checkpoint", "checkpoints/lift", "--episodes", "1",
                           "--groups", "1", "--gif", str(gif), "--gif-episodes", "1", "--threads", "1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    image = Image.open(gif)
    assert image.n_frames > 10 and image.size == (256, 256)
    first = np.asarray(image.convert("RGB"))
    image.seek(image.n_frames - 1)
    last = np.asarray(image.convert("RGB"))
    assert first.std() > 10 and np.abs(first.astype(int) - last).mean() > 1  # a scene, and the robot moved


def test_a_robosuite_task_without_robosuite_says_which_extra_installs_it(monkeypatch):
    """Stands in for a machine without the robosuite extra: find_spec reports the module missing."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "robosuite" else real(name, *a))
    with pytest.raises(ValueError, match=r"^task 'can' needs robosuite, not installed here: pip install 'evo_opt\[robosuite\]'$"):
        get_task("can")
    assert get_task("pusht").name == "pusht"  # Push-T needs no extra


def test_camera_observations_as_robomimic_images():
    """robomimic's two cameras at 84 x 84, rendered headless (EGL) into the observation beside the low-dim keys;
    and gym-pusht's 96 x 96 pixels. In a fresh process: the OpenGL backend is chosen when robosuite is imported."""
    import json
    import os
    import subprocess
    import sys

    code = """
import json, numpy as np, gymnasium as gym
from evo_opt.sim.tasks.robosuite_tasks import ROBOMIMIC_CAMERAS, OBS_KEYS, RobosuiteEnv
from evo_opt.sim.tasks.pusht import ENV_ID
env = RobosuiteEnv("Lift", cameras=ROBOMIMIC_CAMERAS, camera_size=84)
obs, _ = env.reset(seed=0)
out = {k: [list(np.shape(obs[k])), str(np.asarray(obs[k]).dtype), float(np.asarray(obs[k]).std())] for k in obs}
out["space"] = sorted(env.observation_space.spaces)
pixels, _ = gym.make(ENV_ID, obs_type="pixels_agent_pos", disable_env_checker=True).reset(seed=0)
out["pusht"] = [list(pixels["pixels"].shape), str(pixels["pixels"].dtype), list(pixels["agent_pos"].shape)]
out["keys"] = list(OBS_KEYS)
from evo_opt.sim.tasks import get_task
task = get_task("lift_image")
env = task.make_env()
packed, _ = env.reset(seed=0)
raw = env.unwrapped.raw_obs
views = np.split(packed[:2 * 3 * 84 * 84], 2)
out["packed"] = [len(packed), task.obs_dim, list(task.obs_shapes),
                 all(np.allclose(v.reshape(3, 84, 84), np.moveaxis(raw[k][::-1], -1, 0) / 255) for v, k in
                     zip(views, ("agentview_image", "robot0_eye_in_hand_image"))),
                 np.allclose(packed[-9:], np.concatenate([raw["robot0_eef_pos"], raw["robot0_eef_quat"], raw["robot0_gripper_qpos"]]))]
print(json.dumps(out))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env=os.environ | {"MUJOCO_GL": "egl"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for camera in ("agentview", "robot0_eye_in_hand"):
        shape, dtype, std = out[f"{camera}_image"]
        assert shape == [84, 84, 3] and dtype == "uint8" and std > 5  # an image of a scene, not a blank
        assert f"{camera}_image" in out["space"]
    assert set(out["keys"]) <= set(out["space"])
    assert out["pusht"] == [[96, 96, 3], "uint8", [2]]
    # lift_image: both views flipped to rows top to bottom as robomimic stores them, (C, H, W) in [0, 1], then the robot's state
    assert out["packed"] == [2 * 3 * 84 * 84 + 9, 2 * 3 * 84 * 84 + 9, ["agentview_image", "robot0_eye_in_hand_image",
                             "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"], True, True]
