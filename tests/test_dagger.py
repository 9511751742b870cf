import numpy as np

from evo_opt.policy.checkpoint import save_policy
from evo_opt.dagger import main
from evo_opt.sim.demos import load_demos
from evo_opt.sim.tasks.pusht import copy_state, make_env


def run_twice_alike(args, tmp_path) -> dict:
    """Run ``python -m evo_opt.dagger args`` twice; check both files hold the same arrays; return one. At one torch
    thread: rollouts repeat bit for bit at a fixed thread count, and ``auto`` counts the test workers running."""
    assert main(args + ["--threads", "1", "--out", str(tmp_path / "a.npz")]) == 0
    assert main(args + ["--threads", "1", "--out", str(tmp_path / "b.npz")]) == 0
    a, b = load_demos(tmp_path / "a.npz"), load_demos(tmp_path / "b.npz")
    for key in ("obs", "action", "episode_ends", "seeds"):
        np.testing.assert_array_equal(a[key], b[key])
    return a


def test_copied_state_steps_like_the_original():
    rng = np.random.default_rng(0)
    source, copy = make_env(), make_env()
    source.reset(seed=5)
    copy.reset(seed=0)
    for _ in range(60):
        source.step(rng.uniform(150, 350, 2).astype(np.float32))
    copy_state(source, copy)
    for _ in range(30):
        action = rng.uniform(150, 350, 2).astype(np.float32)
        a, b = source.step(action)[0], copy.step(action)[0]
        np.testing.assert_array_equal(a, b)  # T keypoints and agent position


def test_takeovers_are_expert_labels_and_reproducible(tiny_policy, tmp_path):
    save_policy(tiny_policy, tmp_path / "policy")
    args = ["--checkpoint", str(tmp_path / "policy"), "--episodes", "1", "--seed", "7",
            "--label-every", "10", "--label-steps", "5"]
    a = run_twice_alike(args, tmp_path)
    # 300 steps = 38 chunks of 8, every 10th labelled: chunks 0, 10, 20, 30
    assert a["meta"]["episodes"][0]["steps"] == 300
    ends = a["episode_ends"]
    assert len(ends) == 4 and (a["seeds"] == 700000).all()
    lengths = np.diff(np.concatenate([[0], ends]))
    assert lengths[0] == 5 and (lengths[1:] == 6).all()  # later takeovers start with the policy's last step
    # the expert moves its target at most 18 px a step, starting from the policy's last target
    for start, end in zip(ends[1:] - 6, ends[1:]):
        steps = np.linalg.norm(np.diff(a["action"][start:end], axis=0), axis=1)
        assert (steps <= 18.0 + 1e-3).all()


def test_takeover_length_does_not_depend_on_earlier_takeovers():
    from evo_opt.sim.dagger import expert_takeover
    from evo_opt.sim.tasks import get_task
    from evo_opt.sim.tasks.pusht_expert import PushTExpert

    task, shadow = get_task("pusht"), make_env()
    obs = shadow.reset(seed=0)[0]
    for _ in range(300):  # as many steps as the env's time limit, as after many takeovers
        shadow.step(np.array([256.0, 400.0], dtype=np.float32))
    obs_l, act_l = expert_takeover(shadow, PushTExpert(np.random.default_rng(0)), task, obs, None, 5)
    assert len(obs_l) == len(act_l) == 5


def test_robosuite_takeovers_are_reproducible(tmp_path):
    """DAgger on a robosuite task (Lift): the checkpoint's task picks env and expert; same arguments, same file."""
    import torch

    from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
    from tests.conftest import TINY

    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(**(TINY | dict(obs_dim=19, action_dim=7)))).eval()
    save_policy(policy, tmp_path / "policy", metadata={"task": "lift"})
    args = ["--checkpoint", str(tmp_path / "policy"), "--episodes", "2", "--seed", "3",
            "--label-every", "20", "--label-steps", "4"]
    a = run_twice_alike(args, tmp_path)
    assert a["meta"]["task"] == "lift" and a["meta"]["args"]["batch_size"] == 10  # the task's evaluation batch
    assert a["obs"].shape[1] == 19 and a["action"].shape[1] == 7
    # a random policy never lifts the cube: 400 steps = 50 chunks of 8, every 20th labelled (0, 20, 40)
    assert [e["steps"] for e in a["meta"]["episodes"]] == [400, 400]
    assert len(a["episode_ends"]) == 6 and set(a["seeds"]) == {300000, 300001}
    assert np.abs(a["action"]).max() <= 1.0
