import json

import pytest
import torch

from evo_opt.checkpoint import (CheckpointError, load_diffusion_policy_ckpt, load_policy,
                                policy_from_diffusion_policy, save_policy)
from evo_opt.model import DPTConfig, TransformerForDiffusion
from evo_opt.policy import MinMaxNormalizer


def diffusion_policy_keys(n_layer: int) -> set[str]:
    """Diffusion Policy's TransformerForDiffusion state-dict keys (obs_as_cond, causal, MLP encoder)."""
    keys = {"_dummy_variable", "pos_emb", "cond_pos_emb", "mask", "memory_mask",
            "input_emb.weight", "input_emb.bias", "cond_obs_emb.weight", "cond_obs_emb.bias",
            "encoder.0.weight", "encoder.0.bias", "encoder.2.weight", "encoder.2.bias",
            "ln_f.weight", "ln_f.bias", "head.weight", "head.bias"}
    for i in range(n_layer):
        for attn in ("self_attn", "multihead_attn"):
            keys |= {f"decoder.layers.{i}.{attn}.{p}" for p in ("in_proj_weight", "in_proj_bias", "out_proj.weight", "out_proj.bias")}
        for p in ("linear1", "linear2", "norm1", "norm2", "norm3"):
            keys |= {f"decoder.layers.{i}.{p}.weight", f"decoder.layers.{i}.{p}.bias"}
    return keys


def diffusion_policy_state(n_layer=2, E=32, Da=2, Do=18, T=16, To=2, seed=0) -> dict:
    """A state dict written in Diffusion Policy's layout and shapes (not produced by our model)."""
    g = torch.Generator().manual_seed(seed)
    shapes = {"_dummy_variable": (0,), "pos_emb": (1, T, E), "cond_pos_emb": (1, 1 + To, E),
              "input_emb.weight": (E, Da), "input_emb.bias": (E,), "cond_obs_emb.weight": (E, Do), "cond_obs_emb.bias": (E,),
              "encoder.0.weight": (4 * E, E), "encoder.0.bias": (4 * E,), "encoder.2.weight": (E, 4 * E), "encoder.2.bias": (E,),
              "ln_f.weight": (E,), "ln_f.bias": (E,), "head.weight": (Da, E), "head.bias": (Da,)}
    for i in range(n_layer):
        for attn in ("self_attn", "multihead_attn"):
            shapes |= {f"decoder.layers.{i}.{attn}.in_proj_weight": (3 * E, E), f"decoder.layers.{i}.{attn}.in_proj_bias": (3 * E,),
                       f"decoder.layers.{i}.{attn}.out_proj.weight": (E, E), f"decoder.layers.{i}.{attn}.out_proj.bias": (E,)}
        shapes |= {f"decoder.layers.{i}.linear1.weight": (4 * E, E), f"decoder.layers.{i}.linear1.bias": (4 * E,),
                   f"decoder.layers.{i}.linear2.weight": (E, 4 * E), f"decoder.layers.{i}.linear2.bias": (E,)}
        for n in ("norm1", "norm2", "norm3"):
            shapes |= {f"decoder.layers.{i}.{n}.weight": (E,), f"decoder.layers.{i}.{n}.bias": (E,)}
    state = {k: 0.02 * torch.randn(s, generator=g) for k, s in shapes.items()}
    causal = torch.tril(torch.ones(T, T)).bool()
    state["mask"] = torch.zeros(T, T).masked_fill(~causal, float("-inf"))
    t, s = torch.meshgrid(torch.arange(T), torch.arange(1 + To), indexing="ij")
    state["memory_mask"] = torch.zeros(T, 1 + To).masked_fill(~(t >= s - 1), float("-inf"))
    return state


def test_state_dict_layout_is_diffusion_policys():
    model = TransformerForDiffusion(DPTConfig(input_dim=2, output_dim=2, cond_dim=18, n_layer=8))
    assert set(model.state_dict()) == diffusion_policy_keys(8)
    assert sum(p.numel() for p in model.parameters()) == pytest.approx(9.0e6, rel=0.02)  # paper-size DP-T


def test_diffusion_policy_state_dict_loads_without_remapping():
    model = TransformerForDiffusion(DPTConfig(input_dim=2, output_dim=2, cond_dim=18, n_layer=2, n_emb=32))
    state = diffusion_policy_state()
    model.load_state_dict(state, strict=True)
    assert torch.equal(model.decoder.layers[1].linear1.weight, state["decoder.layers.1.linear1.weight"])
    assert torch.equal(model.memory_mask, state["memory_mask"])


DP_POLICY_CFG = {
    "obs_dim": 18, "action_dim": 2, "horizon": 16, "n_obs_steps": 2, "n_action_steps": 8, "num_inference_steps": 100,
    "model": {"n_layer": 2, "n_head": 4, "n_emb": 32, "p_drop_emb": 0.0, "p_drop_attn": 0.3, "causal_attn": True,
              "time_as_cond": True, "obs_as_cond": True, "n_cond_layers": 0},
    "noise_scheduler": {"num_train_timesteps": 100, "beta_start": 0.0001, "beta_end": 0.02, "beta_schedule": "squaredcos_cap_v2",
                        "variance_type": "fixed_small", "clip_sample": True, "prediction_type": "epsilon"},
}


def dp_ema_state():
    state = {f"model.{k}": v for k, v in diffusion_policy_state().items()}
    for name, dim in (("obs", 18), ("action", 2)):
        state[f"normalizer.params_dict.{name}.scale"] = torch.full((dim,), 0.5)
        state[f"normalizer.params_dict.{name}.offset"] = torch.full((dim,), 0.1)
    state["mask_generator._dummy_variable"] = torch.empty(0)
    return state


def test_diffusion_policy_workspace_checkpoint_needs_trust(tmp_path):
    path = tmp_path / "latest.ckpt"
    torch.save({"cfg": {"policy": DP_POLICY_CFG}, "state_dicts": {"ema_model": dp_ema_state()}}, path)
    with pytest.raises(CheckpointError, match="pass trust_pickle=True"):
        load_diffusion_policy_ckpt(path)
    policy = load_diffusion_policy_ckpt(path, trust_pickle=True)
    assert policy.config.n_layer == 2 and policy.config.num_inference_steps == 100
    assert torch.equal(policy.obs_normalizer.scale, torch.full((18,), 0.5))
    out = policy.predict_action({"obs": torch.zeros(1, 2, 18)})
    assert out["action"].shape == (1, 8, 2)


def test_mismatched_diffusion_policy_state_is_one_clear_error():
    state = dp_ema_state()
    del state["model.decoder.layers.1.linear2.bias"]
    with pytest.raises(CheckpointError, match=r"1 keys missing \(e.g. decoder.layers.1.linear2.bias\)"):
        policy_from_diffusion_policy(DP_POLICY_CFG, state)
    state = dp_ema_state()
    state["model.head.weight"] = torch.zeros(3, 32)
    with pytest.raises(CheckpointError, match=r"keys with wrong shape \(e.g. head.weight \(3, 32\) != \(2, 32\)\)"):
        policy_from_diffusion_policy(DP_POLICY_CFG, state)


def test_safetensors_round_trip(tiny_policy, tmp_path):
    save_policy(tiny_policy, tmp_path / "ckpt", metadata={"task": "test"})
    assert not list((tmp_path / "ckpt").glob("*.pt"))
    loaded = load_policy(tmp_path / "ckpt")
    assert loaded.config == tiny_policy.config
    assert all(torch.equal(v, loaded.state_dict()[k]) for k, v in tiny_policy.state_dict().items())
    assert json.loads((tmp_path / "ckpt" / "config.json").read_text())["metadata"] == {"task": "test"}


def test_checkpoint_not_matching_config(tiny_policy, tmp_path):
    save_policy(tiny_policy, tmp_path / "ckpt")
    cfg = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    cfg["policy"]["n_emb"] = 64
    (tmp_path / "ckpt" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="does not match its config"):
        load_policy(tmp_path / "ckpt")
    (tmp_path / "ckpt" / "model.safetensors").write_bytes(b"\x00" * 7)
    with pytest.raises(CheckpointError, match="unreadable safetensors"):
        load_policy(tmp_path / "ckpt")
    with pytest.raises(CheckpointError, match="no config.json"):
        load_policy(tmp_path / "missing")


def test_min_max_normalizer_semantics():
    data = torch.tensor([[0.0, 5.0, 2.0], [10.0, 5.0, 4.0]])
    norm = MinMaxNormalizer(3).fit(data)
    out = norm.normalize(data)
    assert torch.allclose(out[:, 0], torch.tensor([-1.0, 1.0]))
    assert torch.allclose(out[:, 1], torch.tensor([0.0, 0.0]))  # constant dim maps to 0
    assert torch.allclose(norm.unnormalize(out), data)


DP_DDIM_SCHEDULER = {"_target_": "diffusers.schedulers.scheduling_ddim.DDIMScheduler", "num_train_timesteps": 100,
                     "beta_start": 0.0001, "beta_end": 0.02, "beta_schedule": "squaredcos_cap_v2", "clip_sample": True,
                     "set_alpha_to_one": True, "steps_offset": 0, "prediction_type": "epsilon"}


def workspace_ckpt(path, cfg, **state_dicts):
    torch.save({"cfg": cfg, "state_dicts": state_dicts or {"ema_model": dp_ema_state()}}, path)
    return path


def test_a_ddim_checkpoint_samples_with_ddim_on_its_own_lattice(tmp_path):
    """A DP-T whose noise_scheduler is DDIM: that scheduler, its num_inference_steps as the lattice; the full
    schedule reproduces it, and a saved copy keeps it."""
    import numpy as np

    from evo_opt.cache import apply_schedule
    from evo_opt.schedule import Schedule

    cfg = {"policy": DP_POLICY_CFG | {"noise_scheduler": DP_DDIM_SCHEDULER, "num_inference_steps": 8}}
    policy = load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "ddim.ckpt", cfg), trust_pickle=True)
    assert type(policy.noise_scheduler).__name__ == "DDIMScheduler" and policy.config.num_inference_steps == 8
    obs = {"obs": torch.randn(2, 2, 18, generator=torch.Generator().manual_seed(1))}

    def act(p):
        return p.predict_action(obs, generator=torch.Generator().manual_seed(0))["action_pred"]

    reference = act(policy)
    ddpm = load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "ddpm.ckpt", {"policy": DP_POLICY_CFG}), trust_pickle=True)
    assert torch.allclose(act(ddpm.with_ddim(8)), reference, atol=1e-6)  # the same sampler as the DDIM peer of DDPM
    with apply_schedule(policy, Schedule.full(n_layers=2, n_steps=8)):
        assert (act(policy) - reference).abs().max().item() <= 1e-6
    with apply_schedule(policy, Schedule.random(20, np.random.default_rng(0), n_layers=2, n_steps=8)):
        assert (act(policy) - reference).abs().max().item() > 1e-6  # a sparse schedule does cache
    save_policy(policy, tmp_path / "saved")
    again = load_policy(tmp_path / "saved")
    assert again.config.scheduler_class == "DDIMScheduler" and torch.equal(act(again), reference)


def test_a_checkpoint_trained_without_ema_loads_its_model(tmp_path):
    cfg = {"policy": DP_POLICY_CFG, "training": {"use_ema": False}}
    state = dp_ema_state()
    policy = load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "a.ckpt", cfg, model=state), trust_pickle=True)
    assert torch.equal(policy.model.head.weight, state["model.head.weight"])
    with pytest.raises(CheckpointError, match=r"training.use_ema is True but state_dicts holds no 'ema_model' \(it holds 'model'\)"):
        load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "b.ckpt", {"policy": DP_POLICY_CFG}, model=state), trust_pickle=True)


def test_an_unresolved_cfg_resolves_as_diffusion_policys_training_script_does(tmp_path):
    """Interpolations and Diffusion Policy's ${eval:...} (arithmetic only), against the whole cfg; the rest of
    the cfg (here a ${now:...} that needs Hydra) is left alone."""
    from omegaconf import OmegaConf

    policy_cfg = DP_POLICY_CFG | {"obs_dim": "${task.obs_dim}", "horizon": "${horizon}",
                                  "n_action_steps": "${eval:'${n_action_steps}+${n_latency_steps}'}"}
    cfg = OmegaConf.create({"task": {"obs_dim": 18}, "horizon": 16, "n_action_steps": 6, "n_latency_steps": 2,
                            "logging": {"name": "${now:%Y.%m.%d}"}, "policy": policy_cfg})
    policy = load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "a.ckpt", cfg), trust_pickle=True)
    assert (policy.config.obs_dim, policy.config.horizon, policy.config.n_action_steps) == (18, 16, 8)
    bad = OmegaConf.create({"policy": DP_POLICY_CFG | {"horizon": "${eval:'__import__(\"os\").getpid()'}"}})
    with pytest.raises(CheckpointError, match="its cfg does not resolve"):
        load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "b.ckpt", bad), trust_pickle=True)
    missing = OmegaConf.create({"policy": DP_POLICY_CFG | {"horizon": "${no_such_key}"}})
    with pytest.raises(CheckpointError, match="its cfg does not resolve"):
        load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "c.ckpt", missing), trust_pickle=True)


@pytest.mark.parametrize("cfg, message", [
    ({"_target_": "diffusion_policy.policy.diffusion_unet_lowdim_policy.DiffusionUnetLowdimPolicy", "model": {}},
     "policy class DiffusionUnetLowdimPolicy cannot be cached here: a UNet"),
    ({"_target_": "diffusion_policy.policy.diffusion_transformer_hybrid_image_policy.DiffusionTransformerHybridImagePolicy"},
     "policy class DiffusionTransformerHybridImagePolicy cannot be cached here: image observations"),
    ({"_target_": "my.own.Policy"}, "policy class Policy cannot be cached here: only Diffusion Policy's DiffusionTransformerLowdimPolicy"),
    (DP_POLICY_CFG | {"noise_scheduler": {"_target_": "diffusers.DPMSolverMultistepScheduler"}},
     "noise scheduler DPMSolverMultistepScheduler: the cache reproduces DDPMScheduler and DDIMScheduler only"),
    (DP_POLICY_CFG | {"noise_scheduler": DP_DDIM_SCHEDULER | {"variance_type": "fixed_small"}},
     "noise scheduler DDIMScheduler takes no variance_type"),
    ({k: v for k, v in DP_POLICY_CFG.items() if k != "horizon"}, "its cfg.policy has no 'horizon'"),
])
def test_every_other_checkpoint_kind_is_refused_in_one_line(tmp_path, cfg, message):
    with pytest.raises(CheckpointError, match=message) as refused:
        load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "x.ckpt", {"policy": cfg}), trust_pickle=True)
    assert "\n" not in str(refused.value)
