"""scripts/expert_predictability.py: an action the state determines scores near 0, one it does not near 1."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1] / "scripts"))
from expert_predictability import predictability  # noqa: E402


def demos(action_of, n_episodes=50, steps=40, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n_episodes * steps, 3)).astype(np.float32)
    return {"obs": obs, "action": action_of(obs, rng), "episode_ends": np.arange(1, n_episodes + 1) * steps}


def test_a_function_of_the_state_is_predictable_and_noise_is_not():
    told = predictability(demos(lambda o, rng: np.stack([np.sin(3 * o[:, 0]), o[:, 1] * o[:, 2]], 1)))
    untold = predictability(demos(lambda o, rng: rng.normal(size=(len(o), 2))))
    assert told["ratio"] < 0.25 and untold["ratio"] > 0.9
    # a dimension the state does not enter is left out of the features: the action is unpredictable again
    assert predictability(demos(lambda o, rng: o[:, :2] * 1.0), features=[2])["ratio"] > 0.9
    # relative to an observation dimension: an action equal to it has nothing left to predict but zero
    relative = predictability(demos(lambda o, rng: np.stack([o[:, 0] + 0.1 * o[:, 1], o[:, 1]], 1)), relative_to=0)
    assert relative["error"][0] < 0.02
