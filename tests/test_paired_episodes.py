"""Per-episode noise (``evaluate(noise="episode")``): an episode is a function of its seed alone, whatever the batch
size, chunking, env workers or an interruption, so a schedule and full precision play the same episodes."""

import numpy as np
import optuna
import pytest
import torch

from evo_opt.sim.evaluate import evaluate
from evo_opt.objectives.paired_acceptance import EpisodeStore
from evo_opt.objectives.rollout import Protocol, RolloutObjective
from evo_opt.policy.schedule import Schedule

from evo_opt.policy.checkpoint import load_policy

STEPS = 64  # long enough for the trained policy to move the T: the scores then depend on the noise
SEEDS = dict(n_episodes=6, seed_start=500, max_episode_steps=STEPS, progress=False)


@pytest.fixture(scope="module")
def policy():
    """The shipped Push-T policy (a trained one: an untrained policy's early scores do not depend on its noise), on
    one torch thread: with several, CPU kernels split a batch's work by its size, so rows of batches of different
    sizes round differently (seen: scores 7e-7 apart at 2 threads); at a fixed thread count they are bitwise equal."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield load_policy("checkpoints/pusht")
    torch.set_num_threads(threads)


def scores(policy, noise="episode", **kw):
    return [e["score"] for e in evaluate(policy, "pusht", **{**SEEDS, **kw}, noise=noise)["per_episode"]]


def test_an_episode_is_the_same_in_any_batch_size_chunking_and_worker_count(policy):
    reference = scores(policy, batch_size=6)
    assert len(set(reference)) == 6  # six different episodes, not one trivial score
    assert scores(policy, batch_size=1) == reference
    assert scores(policy, batch_size=4) == reference
    assert scores(policy, batch_size=3, workers=2) == reference
    halves = scores(policy, n_episodes=3, batch_size=3) + scores(policy, n_episodes=3, seed_start=503, batch_size=2)
    assert halves == reference
    # the noise is in it: another noise seed plays other episodes
    assert scores(policy, batch_size=6, noise_seed=1) != reference


def test_the_paper_s_batch_noise_depends_on_the_batch(policy):
    """The check above can fail: with one noise stream per evaluation the same seeds play other episodes at
    another batch size."""
    assert scores(policy, noise="batch", batch_size=6) != scores(policy, noise="batch", batch_size=4)


def test_a_schedule_and_full_precision_see_the_same_noise(policy):
    """Under a schedule that refreshes every unit at every step (K = all: exact), the episodes equal full precision's."""
    everything = Schedule.uniform(policy.config.n_layer, policy.config.num_inference_steps,
                                  policy.config.num_inference_steps)
    assert scores(policy, schedule=everything, batch_size=4) == scores(policy, batch_size=6)


def test_an_interrupted_paired_evaluation_resumes_at_its_next_chunk_with_the_same_episodes(policy):
    protocol = Protocol(noise="episode", max_episode_steps=STEPS, batch_size=2)
    objective = RolloutObjective(policy, "pusht", 0, protocol)
    reference = scores(policy, batch_size=6)
    study = optuna.create_study()
    store = EpisodeStore(study, chunk=3)
    played = []
    original = objective.play

    def interrupted(schedule, first, n, desc):
        if played:
            raise KeyboardInterrupt
        played.append(first)
        return original(schedule, first, n, desc)

    objective.play = interrupted
    with pytest.raises(KeyboardInterrupt):
        store.scores(objective, None, 500, 6, "formal")
    objective.play = lambda schedule, first, n, desc: played.append(first) or original(schedule, first, n, desc)
    resumed = store.scores(objective, None, 500, 6, "formal")
    assert played == [500, 503]  # the first chunk was kept, only the second is played after the interruption
    assert np.allclose(resumed, reference, atol=1e-6)  # the store keeps scores to 6 decimals


# the paper's batch-noise scores of these episodes as the code before paired episodes (commit 9e2e567) played them,
# at one torch thread: `acceptance=paper` must go on reproducing every committed result. Another CPU's kernels round
# differently (CI's machine of 2026-12-24 played the uncached episodes 2.5e-7 apart); another noise stream moves
# them far more (noise_seed=1 moves three of the four uncached scores by 0.019 to 0.26)
CPU_ROUNDING = 1e-5
PAPER_SCORES = {"uncached": [0.4148903028708585, 0.0, 0.10061615525052466, 0.29971770321693664],
                "uniform:24": [0.36499636773928196, 0.0, 0.10061615525052466, 0.27475253801188776]}


def test_the_paper_s_batch_noise_plays_the_episodes_it_played_before(policy):
    for name, expected in PAPER_SCORES.items():
        schedule = None if name == "uncached" else Schedule.from_spec(name, 8, 100)
        got = scores(policy, noise="batch", n_episodes=4, seed_start=200000, batch_size=4, schedule=schedule)
        assert got == pytest.approx(expected, abs=CPU_ROUNDING), name
