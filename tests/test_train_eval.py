import json
import math
import statistics

import gymnasium as gym

import numpy as np
import pytest
import torch

from evo_opt.sim.data import EpisodeWindows
from evo_opt.sim.evaluate import LockstepEvaluator, evaluate
from evo_opt.policy.schedule import Schedule
from evo_opt.train import main as train_main


def test_windows_pad_within_episodes():
    demos = {"obs": np.arange(10.0)[:, None], "action": 100 + np.arange(10.0)[:, None], "episode_ends": np.array([4, 10])}
    w = EpisodeWindows(demos, horizon=4, pad_before=1, pad_after=2)
    # episode of length L yields L - horizon + pad_before + pad_after + 1 windows
    assert len(w) == (4 - 4 + 3 + 1) + (6 - 4 + 3 + 1)
    obs, action = w.batch(np.arange(len(w)))
    assert obs[0, :, 0].tolist() == [0, 0, 1, 2]  # first step repeated before the episode
    assert obs[3, :, 0].tolist() == [2, 3, 3, 3]  # last step repeated after it
    assert obs[4, :, 0].tolist() == [4, 4, 5, 6]  # never crosses into the previous episode
    assert torch.equal(action - 100, obs)


def test_tiny_training_reduces_loss(tmp_path, toy_demos):
    out = tmp_path / "run"
    args = ["--demos", str(toy_demos), "--out", str(out), "--preset", "tiny", "--batch-size", "64",
            "--lr", "1e-3", "--warmup", "10", "--log-every", "20", "--eval-every", "1000", "--eval-episodes", "0"]
    assert train_main(args + ["--steps", "120"]) == 0
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in log if "loss" in r]
    assert losses[-1] < 0.6 * losses[0], losses
    assert (out / "ema" / "model.safetensors").exists()
    # rerunning the same command with more steps resumes where it stopped
    assert train_main(args + ["--steps", "140"]) == 0
    steps = [r["step"] for r in (json.loads(l) for l in (out / "log.jsonl").read_text().splitlines()) if "loss" in r]
    assert steps[-2:] == [120, 140]


def test_prediction_type_option(tmp_path, toy_demos):
    from evo_opt.policy.checkpoint import load_policy

    base = ["--demos", str(toy_demos), "--preset", "tiny", "--batch-size", "16", "--warmup", "1", "--steps", "2",
            "--eval-every", "1000", "--eval-episodes", "0"]
    assert train_main(base + ["--out", str(tmp_path / "eps")]) == 0
    eps = load_policy(tmp_path / "eps" / "ema")
    assert eps.noise_scheduler.config.prediction_type == "epsilon"  # Diffusion Policy's default
    # fine-tuning re-targets the model when asked, and keeps the policy's own type otherwise
    assert train_main(base + ["--out", str(tmp_path / "x0"), "--init-from", str(tmp_path / "eps" / "ema"),
                              "--prediction-type", "sample"]) == 0
    assert load_policy(tmp_path / "x0" / "ema").noise_scheduler.config.prediction_type == "sample"
    assert train_main(base + ["--out", str(tmp_path / "x0b"), "--init-from", str(tmp_path / "x0" / "ema")]) == 0
    assert load_policy(tmp_path / "x0b" / "ema").noise_scheduler.config.prediction_type == "sample"


@pytest.fixture(scope="module")
def evaluator():
    return LockstepEvaluator("pusht", batch_size=3)


def test_training_recipes_set_the_options_of_the_commands_they_replace():
    """A recipe (evo_opt/conf/train/) gives the same options as the flags the scripts used to spell out; the command
    line still wins; an unknown recipe is refused in one line."""
    from evo_opt.train import parse_args

    common = ["--demos", "d.npz", "--out", "runs/x"]

    def options(argv):
        return {k: v for k, v in vars(parse_args(common + argv)).items() if k != "recipe"}

    assert options(["--recipe", "scratch_cpu", "--steps", "8000"]) == options(
        "--preset cpu --steps 8000 --lr 5e-4 --warmup 300 --p-drop-attn 0.1 --threads 1 --eval-every 2000 --eval-episodes 0".split())
    assert options(["--recipe", "finetune_v", "--init-from", "p", "--steps", "5000", "--lr", "2e-4", "--threads", "2"]) == options(
        "--init-from p --prediction-type v_prediction --steps 5000 --lr 2e-4 --warmup 200 --threads 2 --eval-every 2000 "
        "--eval-episodes 0 --p-drop-attn 0.0".split())
    assert options(["--recipe", "finetune_nodrop", "--init-from", "p", "--steps", "6000"]) == options(
        "--init-from p --steps 6000 --lr 3e-4 --warmup 300 --threads 1 --eval-every 2000 --eval-episodes 0 --p-drop-attn 0.0".split())
    with pytest.raises(SystemExit):
        parse_args(common + ["--recipe", "no_such_recipe"])


def test_time_budget_sets_the_steps_from_a_probe_runs_step_time(tmp_path):
    from evo_opt.train import parse_args

    log = tmp_path / "log.jsonl"
    log.write_text('{"step": 50, "s_per_step": 0.5}\n{"step": 150, "s_per_step": 0.02}\n')  # the last line counts
    common = ["--demos", "d.npz", "--out", "runs/x", "--probe-log", str(log)]
    long = parse_args(common + ["--steps", "1000", "--time-budget", "300"])  # 15000 steps fit
    assert (long.steps, long.warmup) == (15000, 1000)
    short = parse_args(common + ["--steps", "1000", "--time-budget", "25"])  # 1250 fit: 1000 (a multiple of 500)
    assert (short.steps, short.warmup) == (1000, 100)
    assert parse_args(common + ["--steps", "1500", "--time-budget", "1"]).steps == 1500  # at least --steps
    with pytest.raises(SystemExit):
        parse_args(["--demos", "d.npz", "--out", "runs/x", "--time-budget", "300"])  # no probe log


def test_evaluation_is_deterministic(tiny_policy, evaluator):
    kwargs = dict(n_episodes=3, n_groups=1, seed_start=100000, progress=False, evaluator=evaluator)
    a, b = evaluate(tiny_policy, "pusht", **kwargs), evaluate(tiny_policy, "pusht", **kwargs)
    assert [e["score"] for e in a["per_episode"]] == [e["score"] for e in b["per_episode"]]
    assert a["per_episode"][0]["seed"] == 100000 and a["n_episodes"] == 3
    for e in a["per_episode"]:
        assert 0.0 <= e["score"] <= 1.0 and 1 <= e["steps"] <= 300
    c = evaluate(tiny_policy, "pusht", **kwargs | {"seed_start": 5})
    assert [e["score"] for e in c["per_episode"]] != [e["score"] for e in a["per_episode"]]


def test_env_workers_match_in_process_stepping(tiny_policy, evaluator):
    kwargs = dict(n_episodes=4, n_groups=1, seed_start=100000, progress=False, batch_size=4)
    in_process = evaluate(tiny_policy, "pusht", **kwargs | {"evaluator": LockstepEvaluator("pusht", 4)})
    # one worker process holding all envs: the same batches, so the same episodes exactly
    one = evaluate(tiny_policy, "pusht", workers=1, **kwargs)
    assert one["per_episode"] == in_process["per_episode"] and one["workers"] == 1
    # two pipelined workers: other noise batches, but deterministic and with the same protocol
    two = LockstepEvaluator("pusht", batch_size=4, workers=2)
    try:
        a, b = (evaluate(tiny_policy, "pusht", evaluator=two, **kwargs) for _ in range(2))
    finally:
        two.close()
    assert a["per_episode"] == b["per_episode"]
    assert [e["seed"] for e in a["per_episode"]] == [e["seed"] for e in in_process["per_episode"]]
    assert all(1 <= e["steps"] <= 300 for e in a["per_episode"])
    assert not any(g.process.is_alive() for g in two.groups)


def test_max_episode_steps_ends_episodes_early_in_process_and_in_workers(tiny_policy, evaluator):
    """The protocol's shorter episodes: the first steps of each benchmark-length episode (same noise), cut there."""
    kwargs = dict(n_episodes=3, n_groups=1, seed_start=100000, progress=False)
    full = evaluate(tiny_policy, "pusht", evaluator=evaluator, **kwargs)
    assert full["max_episode_steps"] is None and min(e["steps"] for e in full["per_episode"]) > 20
    short = evaluate(tiny_policy, "pusht", max_episode_steps=20, **kwargs)
    assert short["max_episode_steps"] == 20 and [e["steps"] for e in short["per_episode"]] == [20, 20, 20]
    # Push-T scores an episode by its best coverage: a prefix of the same episode scores at most as much
    assert all(s["score"] <= f["score"] for s, f in zip(short["per_episode"], full["per_episode"]))
    assert short["per_episode"] != full["per_episode"]
    assert evaluate(tiny_policy, "pusht", max_episode_steps=20, workers=1, **kwargs)["per_episode"] == short["per_episode"]
    with pytest.raises(ValueError, match="max_episode_steps=301: expected null or 1 to pusht's 300 steps"):
        LockstepEvaluator("pusht", 1, max_episode_steps=301)


def test_evaluation_under_schedule_and_json_fields(tiny_policy, evaluator):
    schedule = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2)
    res = evaluate(tiny_policy, "pusht", n_episodes=3, n_groups=2, schedule=schedule, progress=False, evaluator=evaluator)
    assert res["schedule_k"] == 12 and tiny_policy.cache is None
    assert res["n_groups"] == 2 and len(res["group_mean_scores"]) == 2
    scores = [e["score"] for e in res["per_episode"]]  # the normal 95% interval, from the episodes by hand
    half = statistics.NormalDist().inv_cdf(0.975) * statistics.stdev(scores) / math.sqrt(len(scores))
    assert res["ci95"] == pytest.approx([statistics.mean(scores) - half, statistics.mean(scores) + half], abs=1e-4 * half)  # (its z is 1.96)
    assert json.loads(json.dumps(res)) == res


def test_schedule_arguments():
    assert Schedule.from_spec("uniform:2", 2, 10).k == 12
    assert Schedule.from_spec("random:20:3", 2, 10) == Schedule.random(20, np.random.default_rng(3), 2, 10)
    assert Schedule.from_spec("full", 2, 10).is_full()
    assert Schedule.from_spec("steps:0,5", 2, 10) == Schedule.uniform(2, 10, 2)
    assert Schedule.from_spec("steps:3,7", 2, 10).steps_of(4) == [0, 3, 7]  # step 0 is always there


def test_schedule_of_a_frontier_point(tmp_path):
    import pytest

    from evo_opt.policy.schedule import ScheduleError

    evo = Schedule.random(20, np.random.default_rng(1), 2, 10)
    points = [{"key": "evo:M3", "schedule": evo.to_dict()}, {"key": "ddim:N8", "schedule": None}]
    (tmp_path / "frontier.json").write_text(json.dumps({"points": points}))
    assert Schedule.from_spec(f"{tmp_path / 'frontier.json'}#evo:M3") == evo
    with pytest.raises(ScheduleError, match="has no point 'evo:M8'; its points: evo:M3, ddim:N8"):
        Schedule.from_spec(f"{tmp_path / 'frontier.json'}#evo:M8")
    with pytest.raises(ScheduleError, match="point 'ddim:N8' has no cache schedule"):
        Schedule.from_spec(f"{tmp_path / 'frontier.json'}#ddim:N8")
    (tmp_path / "other.json").write_text("[1, 2]")
    with pytest.raises(ScheduleError, match="not a frontier.json"):
        Schedule.from_spec(f"{tmp_path / 'other.json'}#evo:M3")


def test_gif_of_an_episode(tiny_policy, tmp_path):
    from PIL import Image

    from evo_opt.sim.evaluate import record_gif

    schedule = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2)
    n, written = record_gif(tiny_policy, "pusht", [100000], tmp_path / "ep.gif", schedule=schedule, size=64)
    assert written == tmp_path / "ep.gif"
    with Image.open(tmp_path / "ep.gif") as gif:
        assert 1 < gif.n_frames <= n and gif.size == (64, 64)  # PIL merges identical consecutive frames
    assert 2 <= n <= 301 and tiny_policy.cache is None  # reset frame + one per step; schedule removed


class _ChunkCountingTask:
    """Stand-in for a task whose episodes end after a seed-given number of action chunks, so the
    test controls when envs free up (a real env decides that by success or time limit)."""

    name, obs_dim, action_dim, max_steps, default_batch_size = "chunks", 1, 1, 10_000, None
    chunks_of_seed = {0: 4, 1: 1, 2: 1, 3: 1, 4: 1}

    class Env(gym.Env):
        observation_space = action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            self.left = 8 * _ChunkCountingTask.chunks_of_seed[seed]
            return np.zeros(1, dtype=np.float32), {}

        def step(self, action):
            self.left -= 1
            return np.zeros(1, dtype=np.float32), 1.0, self.left == 0, False, {}

    def make_env(self):
        return self.Env()

    def episode_metrics(self, rewards, infos):
        return float(len(rewards)), True


class _BatchRecordingPolicy:
    """Stand-in for a policy: zero actions, records the batch size of each call."""

    def __init__(self):
        from types import SimpleNamespace

        self.config = SimpleNamespace(n_obs_steps=2, n_action_steps=8, obs_dim=1, action_dim=1)
        self.batches = []

    def predict_action(self, obs_dict, generator=None):
        n = obs_dict["obs"].shape[0]
        self.batches.append(n)
        return {"action": torch.zeros(n, 8, 1)}


def test_freed_env_starts_the_next_seed():
    policy, evaluator = _BatchRecordingPolicy(), LockstepEvaluator(_ChunkCountingTask(), batch_size=2)
    episodes = evaluator.run(policy, [0, 1, 2, 3, 4], progress=False)
    assert [e.seed for e in episodes] == [0, 1, 2, 3, 4]
    assert [e.steps for e in episodes] == [32, 8, 8, 8, 8]
    # seeds 2, 3, 4 run beside seed 0 as seed 1, 2, 3 end: 4 calls of 2 (not 4 + 1 + 1 batch by batch)
    assert policy.batches == [2, 2, 2, 2]
    assert [e.seed for e in evaluator.run(policy, [1, 1, 0], progress=False)] == [1, 1, 0]  # a seed may repeat


def test_ctrl_c_while_the_simulator_steps_is_raised_when_its_chunk_is_done():
    """SIGINT in the middle of a chunk: the chunk's steps all run, then KeyboardInterrupt. The wrapper stands for
    pymunk's collision handler, a C callback that prints and swallows what Python raises inside it (cffi): there
    the Ctrl-C of a search was lost and the run went on (a clean-clone CI run, 2026-12-20)."""
    import signal

    from evo_opt.sim.env_groups import EnvGroup

    steps, swallowed = [], []

    class SwallowingCallback(gym.Wrapper):
        def step(self, action):
            if not steps:
                try:
                    signal.raise_signal(signal.SIGINT)
                    sum(range(1000))  # Python runs the handler between these bytecodes, "inside the callback"
                except KeyboardInterrupt as exc:
                    swallowed.append(exc)
            steps.append(action)
            return super().step(action)

    group = EnvGroup("pusht", 1, inner=SwallowingCallback)
    ignored = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's, also where pytest runs as a background job
    try:
        group.reset({0: 0}, (2, 8))
        with pytest.raises(KeyboardInterrupt):
            group.run_chunk({0: np.full((8, 2), 256.0)})
        assert len(steps) == 8 and not swallowed
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back
    finally:
        signal.signal(signal.SIGINT, ignored)
        group.close()


def test_score_table_scores_as_evaluate_does(tiny_checkpoint, tmp_path, capsys):
    """Each cell is evaluate's mean score of one seed group under the same protocol; bad input refused up front."""
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.score_table import main

    out = tmp_path / "scores.json"
    assert main(["--checkpoint", str(tiny_checkpoint), "--schedule", "full", "--schedule", "uniform:2", "--episodes", "2",
                 "--seed-start", "300000", "--jobs", "2", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    policy = load_policy(tiny_checkpoint)
    expected = [evaluate(policy, "pusht", 2, 1, 300000, s, progress=False)["mean_score"] for s in (None, Schedule.uniform(2, 10, 2))]
    assert [r["mean_score"] for r in rows] == expected and [r["k"] for r in rows] == [None, 12]
    table = capsys.readouterr().out
    assert table.splitlines()[2] == f"| full | {expected[0]:.3f} |"
    assert main(["--checkpoint", str(tiny_checkpoint), "--schedule", "uniform:8:x"]) == 2
    assert main(["--checkpoint", str(tiny_checkpoint), "--schedule", "steps:0,10"]) == 2  # beyond the 10-step lattice


def test_an_image_task_s_demos_train_a_hybrid_policy_whose_encoder_learns_and_is_averaged(tmp_path):
    """Expert demos on pusht_image (gym-pusht's render + agent, packed), then a few training steps: the exported
    policy is a hybrid image DP-T with Diffusion Policy's crop and normalizer, and EMA covers its encoder."""
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.demos import main as demos_main
    from evo_opt.sim.demos import load_many
    from evo_opt.policy.diffusion import DiffusionPolicy

    demos = tmp_path / "demos.npz"
    assert demos_main(["--task", "pusht_image", "--episodes", "1", "--out", str(demos)]) == 0
    agent = load_many([str(demos)])["obs"][:, -2:]
    assert len(agent) > 16  # the expert's episode of seed 0 succeeds (and is kept)
    out = tmp_path / "run"
    assert train_main(["--demos", str(demos), "--out", str(out), "--preset", "tiny", "--steps", "3", "--batch-size", "4",
                       "--warmup", "1", "--log-every", "1", "--eval-every", "3", "--eval-episodes", "0", "--threads", "1"]) == 0
    policy = load_policy(out / "ema")
    c = policy.config
    assert c.obs_shapes == {"image": (3, 96, 96), "agent_pos": (2,)} and c.crop_shape == (84, 84) and c.obs_dim == 66
    image, agent_norm = policy.obs_normalizers["image"], policy.obs_normalizers["agent_pos"]
    assert image.scale.tolist() == [2.0] and image.offset.tolist() == [-1.0]
    assert torch.allclose(agent_norm.normalize(torch.from_numpy(agent)).min(0).values, torch.tensor([-1.0, -1.0]), atol=1e-5)
    state = torch.load(out / "state.pt", weights_only=True)
    trained, initial = state["policy"], DiffusionPolicy.build(c).state_dict()
    key = "obs_encoder.obs_nets.image.nets.3.weight"
    assert not torch.equal(trained[key], initial[key])  # the encoder trains with the transformer
    ema_shadow = state["ema"]["shadow_params"]
    assert len(ema_shadow) == len(policy.trained_parameters()) > len(list(policy.model.parameters()))
    assert evaluate(policy, "pusht_image", 1, seed_start=0, progress=False)["n_episodes"] == 1


def test_the_actions_executed_per_query_are_an_option_of_training(tmp_path):
    """--n-action-steps sets the trained policy's chunk (Diffusion Policy's 8 by default); more than the horizon
    leaves after the observation steps is refused in one line before any work."""
    from evo_opt.demos import main as demos_main
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.train import parse_args

    with pytest.raises(SystemExit):
        parse_args(["--demos", "d.npz", "--out", str(tmp_path / "never"), "--n-action-steps", "16"])
    assert not (tmp_path / "never").exists()
    demos = tmp_path / "demos.npz"
    assert demos_main(["--task", "pusht", "--episodes", "1", "--out", str(demos)]) == 0
    out = tmp_path / "run"
    assert train_main(["--demos", str(demos), "--out", str(out), "--preset", "tiny", "--steps", "2", "--batch-size", "4",
                       "--warmup", "1", "--eval-every", "2", "--eval-episodes", "0", "--threads", "1", "--n-action-steps", "3"]) == 0
    assert load_policy(out / "ema").config.n_action_steps == 3
    assert parse_args(["--demos", "d.npz", "--out", "x"]).n_action_steps == 8
