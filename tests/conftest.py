import json

import numpy as np
import pytest
import torch

from evo_opt.policy import DiffusionPolicy, PolicyConfig

# Small enough for fast tests, same architecture as the paper's DP-T (24 units at n_layer=8).
TINY = dict(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, n_head=4, num_inference_steps=10)


@pytest.fixture
def tiny_policy():
    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(**TINY)).eval()
    # random (not DP-initialised) normalizers and embeddings so nothing is trivially zero
    policy.action_normalizer.scale.uniform_(0.5, 2.0)
    policy.action_normalizer.offset.uniform_(-0.5, 0.5)
    for p in policy.model.parameters():
        if p.numel():
            p.data.add_(0.05 * torch.randn_like(p))
    return policy


@pytest.fixture
def toy_demos(tmp_path):
    """A learnable demonstration file (action a fixed linear function of the observation), 3 episodes."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 512, size=(600, 18)).astype(np.float32)
    action = (obs[:, :2] * 0.5 + 50).astype(np.float32)
    path = tmp_path / "demos.npz"
    np.savez(path, obs=obs, action=action, episode_ends=np.array([200, 400, 600]), seeds=np.arange(3),
             meta=json.dumps({"task": "pusht"}))
    return path


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A saved tiny Push-T policy (2 layers, 10 steps, untrained) for the CLI tests."""
    from evo_opt.checkpoint import save_policy

    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, num_inference_steps=10))
    folder = tmp_path_factory.mktemp("ckpt") / "tiny"
    save_policy(policy.eval(), folder, metadata={"task": "pusht"})
    return folder
