"""A Diffusion Policy low-dim DP-T checkpoint acts here exactly as Diffusion Policy's own code runs it.

``tests/fixtures/dp_lowdim`` holds a tiny ``DiffusionTransformerLowdimPolicy`` workspace checkpoint and the actions
Diffusion Policy's ``predict_action`` gave on 3 observations (real-stanford/diffusion_policy at the commit
``reference.json`` names; made by ``scripts/make_upstream_fixtures.py``, whose command it records). Both draw the
initial noise and every DDPM step's noise from the global generator in the same order, so the same
``torch.manual_seed`` before the call gives the same noise.
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from evo_opt.policy.cache import apply_schedule
from evo_opt.policy.checkpoint import load_any_policy
from evo_opt.policy.schedule import Schedule

FIXTURES = Path(__file__).parent / "fixtures" / "dp_lowdim"
TOLERANCE = 1e-5


def reference() -> dict:
    ref = json.loads((FIXTURES / "reference.json").read_text())
    assert hashlib.sha256((FIXTURES / ref["checkpoint"]).read_bytes()).hexdigest() == ref["checkpoint_sha256"]
    return ref


def act(policy, ref) -> dict:
    torch.manual_seed(ref["noise_seed"])
    return policy.predict_action({"obs": torch.tensor(ref["obs"], dtype=torch.float32)})


def worst(out, ref) -> float:
    return max((out[k] - torch.tensor(ref[k], dtype=torch.float32)).abs().max().item() for k in ("action", "action_pred"))


def test_a_diffusion_policy_lowdim_checkpoint_acts_as_diffusion_policy_does():
    ref = reference()
    policy = load_any_policy(FIXTURES / ref["checkpoint"], trust_pickle=True)
    c = policy.config
    assert (c.obs_dim, c.action_dim, c.horizon, c.n_layer, c.num_inference_steps) == (20, 2, 10, 2, 10)
    out = act(policy, ref)
    assert out["action"].shape == (3, 8, 2) and out["action_pred"].shape == (3, 10, 2)
    assert worst(out, ref) <= TOLERANCE


def test_the_full_schedule_reproduces_diffusion_policys_actions_and_a_sparse_one_caches():
    ref = reference()
    policy = load_any_policy(FIXTURES / ref["checkpoint"], trust_pickle=True)
    with apply_schedule(policy, Schedule.full(n_layers=2, n_steps=10)):
        assert worst(act(policy, ref), ref) <= TOLERANCE
    with apply_schedule(policy, Schedule.random(20, np.random.default_rng(0), n_layers=2, n_steps=10)):
        assert worst(act(policy, ref), ref) > TOLERANCE  # the cache is in the loop
