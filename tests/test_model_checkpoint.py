import json

import pytest
import torch

from evo_opt.policy.checkpoint import (CheckpointError, load_diffusion_policy_ckpt, load_policy,
                                policy_from_diffusion_policy, save_policy)
from evo_opt.policy.model import DPTConfig, TransformerForDiffusion
from evo_opt.policy.diffusion import MinMaxNormalizer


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

    from evo_opt.policy.cache import apply_schedule
    from evo_opt.policy.schedule import Schedule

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


def test_a_dpm_solver_checkpoint_samples_with_it_on_its_own_lattice(tmp_path):
    """A DP-T whose noise_scheduler is DPM-Solver++ loads; it samples as the DPM-Solver++ peer of the DDPM policy
    (whose clip it names), the full schedule reproduces it, and a saved copy keeps it."""
    from evo_opt.policy.cache import apply_schedule
    from evo_opt.policy.schedule import Schedule

    dpm = {k: v for k, v in DP_DDIM_SCHEDULER.items() if k not in ("clip_sample", "set_alpha_to_one")}
    dpm |= {"_target_": "diffusers.DPMSolverMultistepScheduler", "algorithm_type": "dpmsolver++", "solver_order": 2,
            "thresholding": True, "sample_max_value": 1.0}
    cfg = {"policy": DP_POLICY_CFG | {"noise_scheduler": dpm, "num_inference_steps": 6}}
    policy = load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "dpm.ckpt", cfg), trust_pickle=True)
    assert type(policy.noise_scheduler).__name__ == "DPMSolverMultistepScheduler"
    obs = {"obs": torch.randn(2, 2, 18, generator=torch.Generator().manual_seed(1))}

    def act(p):
        return p.predict_action(obs, generator=torch.Generator().manual_seed(0))["action_pred"]

    reference = act(policy)
    ddpm = load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "ddpm.ckpt", {"policy": DP_POLICY_CFG}), trust_pickle=True)
    assert torch.allclose(act(ddpm.with_solver("dpm++2m", 6)), reference, atol=1e-6)
    assert (act(ddpm.with_ddim(6)) - reference).abs().max().item() > 1e-4  # not DDIM
    with apply_schedule(policy, Schedule.full(n_layers=2, n_steps=6)):
        assert (act(policy) - reference).abs().max().item() <= 1e-6
    save_policy(policy, tmp_path / "saved")
    assert torch.equal(act(load_policy(tmp_path / "saved")), reference)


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
    ({"_target_": "my.own.Policy"}, "policy class Policy cannot be cached here: only Diffusion Policy's DiffusionTransformerLowdimPolicy"),
    (DP_POLICY_CFG | {"noise_scheduler": {"_target_": "diffusers.EulerDiscreteScheduler"}},
     "noise scheduler EulerDiscreteScheduler: the cache reproduces DDPMScheduler, DDIMScheduler, "
     "DPMSolverMultistepScheduler, UniPCMultistepScheduler only"),
    (DP_POLICY_CFG | {"noise_scheduler": DP_DDIM_SCHEDULER | {"variance_type": "fixed_small"}},
     "noise scheduler DDIMScheduler takes no variance_type"),
    ({k: v for k, v in DP_POLICY_CFG.items() if k != "horizon"}, "its cfg.policy has no 'horizon'"),
])
def test_every_other_checkpoint_kind_is_refused_in_one_line(tmp_path, cfg, message):
    with pytest.raises(CheckpointError, match=message) as refused:
        load_diffusion_policy_ckpt(workspace_ckpt(tmp_path / "x.ckpt", {"policy": cfg}), trust_pickle=True)
    assert "\n" not in str(refused.value)


HYBRID = "diffusion_policy.policy.diffusion_transformer_hybrid_image_policy.DiffusionTransformerHybridImagePolicy"
PUSHT_IMAGE_META = {"obs": {"image": {"shape": [3, 96, 96], "type": "rgb"}, "agent_pos": {"shape": [2], "type": "low_dim"}},
                    "action": {"shape": [2]}}
# a hybrid image DP-T cfg as Diffusion Policy's image Push-T config writes it (small sizes)
HYBRID_CFG = {"_target_": HYBRID, "shape_meta": "${shape_meta}", "horizon": 10, "n_action_steps": 8, "n_obs_steps": 2,
              "num_inference_steps": 100, "crop_shape": [84, 84], "obs_encoder_group_norm": True, "eval_fixed_crop": True,
              "n_layer": 2, "n_cond_layers": 0, "n_head": 4, "n_emb": 32, "p_drop_emb": 0.0, "p_drop_attn": 0.3,
              "causal_attn": True, "time_as_cond": True, "obs_as_cond": True, "pred_action_steps_only": False,
              "noise_scheduler": {"_target_": "diffusers.schedulers.scheduling_ddpm.DDPMScheduler"} | DP_POLICY_CFG["noise_scheduler"]}


def hybrid_state(seed=0) -> dict:
    """A hybrid image DP-T state dict in Diffusion Policy's layout: the transformer's keys written by hand
    (conditioned on the encoder's 66 features), the encoder's from ObsEncoder (its layout is checked in
    tests/test_vision.py) with random weights, and the normalizer's keys, input statistics included."""
    from evo_opt.policy.vision import ObsEncoder

    g = torch.Generator().manual_seed(seed)
    encoder = ObsEncoder({"image": (3, 96, 96), "agent_pos": (2,)}, crop_shape=(84, 84))
    state = {f"model.{k}": v for k, v in diffusion_policy_state(E=32, Do=66, T=10, seed=seed).items()}
    state |= {f"obs_encoder.{k}": v + 0.05 * torch.randn(v.shape, generator=g) if v.is_floating_point() and "pos_" not in k
              and "temperature" not in k else v for k, v in encoder.state_dict().items()}
    for name, scale, offset in (("image", [2.0], [-1.0]), ("agent_pos", [0.004, 0.005], [-1.0, -1.2]), ("action", [0.004, 0.004], [-1.0, -1.0])):
        state[f"normalizer.params_dict.{name}.scale"] = torch.tensor(scale)
        state[f"normalizer.params_dict.{name}.offset"] = torch.tensor(offset)
        for stat in ("min", "max", "mean", "std"):
            state[f"normalizer.params_dict.{name}.input_stats.{stat}"] = torch.zeros(len(scale))
    state["mask_generator._dummy_variable"] = torch.empty(0)
    return state


def hybrid_ckpt(path, policy_cfg=None, state=None):
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({"shape_meta": PUSHT_IMAGE_META, "policy": policy_cfg or HYBRID_CFG})
    return workspace_ckpt(path, cfg, ema_model=state or hybrid_state())


def image_obs(batch=3, seed=1):
    g = torch.Generator().manual_seed(seed)
    return {"image": torch.rand(batch, 2, 3, 96, 96, generator=g), "agent_pos": 400 * torch.rand(batch, 2, 2, generator=g)}


def test_a_hybrid_image_checkpoint_conditions_on_each_observation_step_s_features(tmp_path):
    """Each step's image mapped [0, 1] -> [-1, 1] and its agent position normalized by the checkpoint's own
    normalizer, through the encoder (its centre crop, ResNet-18, spatial softmax; the low-dim key after the image)."""
    from evo_opt.policy.vision import ObsEncoder

    state = hybrid_state()
    policy = load_diffusion_policy_ckpt(hybrid_ckpt(tmp_path / "image.ckpt", state=state), trust_pickle=True)
    c = policy.config
    assert c.obs_shapes == {"image": (3, 96, 96), "agent_pos": (2,)} and c.crop_shape == (84, 84) and c.obs_dim == 66
    assert torch.equal(policy.model.head.weight, state["model.head.weight"])
    encoder = ObsEncoder({"image": (3, 96, 96), "agent_pos": (2,)}, crop_shape=(84, 84)).eval()
    encoder.load_state_dict({k[len("obs_encoder."):]: v for k, v in state.items() if k.startswith("obs_encoder.")})
    obs = image_obs()
    with torch.no_grad():
        cond = policy.condition(obs)
        for b in range(3):
            for t in range(2):
                one = {"image": 2 * obs["image"][b:b + 1, t] - 1,
                       "agent_pos": obs["agent_pos"][b:b + 1, t] * torch.tensor([0.004, 0.005]) - torch.tensor([1.0, 1.2])}
                assert torch.allclose(cond[b, t], encoder(one)[0], atol=1e-5)
    assert policy.predict_action(obs)["action"].shape == (3, 8, 2)
    with pytest.raises(ValueError, match=r"image must be \(B, >=2, 3, 96, 96\), got \(3, 2, 96, 96, 3\)"):
        policy.predict_action(obs | {"image": obs["image"].permute(0, 1, 3, 4, 2)})
    with pytest.raises(ValueError, match="the observation has no agent_pos"):
        policy.predict_action({"image": obs["image"]})


def test_the_cache_on_a_hybrid_image_policy_is_exact_and_its_flops_count_the_encoder_once(tmp_path):
    import numpy as np
    from torch.nn.attention import SDPBackend, sdpa_kernel
    from torch.utils.flop_counter import FlopCounterMode

    from evo_opt.policy.cache import apply_schedule
    from evo_opt.policy.flops import encoder_flops, reference_flops, schedule_flops
    from evo_opt.policy.schedule import Schedule

    policy = load_diffusion_policy_ckpt(hybrid_ckpt(tmp_path / "image.ckpt"), trust_pickle=True).with_ddim(6)
    obs = image_obs(batch=2)

    def act():
        return policy.predict_action(obs, generator=torch.Generator().manual_seed(0))["action_pred"]

    def counted() -> int:
        with sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
            act()
        return counter.get_total_flops()

    reference = act()
    assert counted() == reference_flops(policy.config, 2)
    with apply_schedule(policy, Schedule.full(n_layers=2, n_steps=6)):
        assert (act() - reference).abs().max().item() <= 1e-6
    sparse = Schedule.random(14, np.random.default_rng(0), n_layers=2, n_steps=6)
    with apply_schedule(policy, sparse):
        assert (act() - reference).abs().max().item() > 1e-6
        assert counted() == schedule_flops(policy.config, sparse, 2)
    # the encoder's share: two 84 x 84 crops per query through ResNet-18, whatever the schedule
    assert encoder_flops(policy.config, 2) == 2 * encoder_flops(policy.config) > 0.5 * schedule_flops(policy.config, sparse, 2)


def test_a_hybrid_policy_saved_as_safetensors_writes_its_shared_trunk_once_and_loads_back_equal(tmp_path):
    from safetensors.torch import load_file

    policy = load_diffusion_policy_ckpt(hybrid_ckpt(tmp_path / "image.ckpt"), trust_pickle=True)
    save_policy(policy, tmp_path / "saved")
    written = load_file(tmp_path / "saved" / "model.safetensors")
    assert len(written) < len(policy.state_dict())  # each tensor of the trunk and pool once
    again = load_policy(tmp_path / "saved")
    assert again.config == policy.config
    assert all(torch.equal(v, again.state_dict()[k]) for k, v in policy.state_dict().items())
    net = again.obs_encoder.obs_nets["image"]
    assert net.nets[0].nets[0].weight is net.backbone.nets[0].weight  # still one tensor under two names
    obs = image_obs()
    same = [p.predict_action(obs, generator=torch.Generator().manual_seed(0))["action"] for p in (policy, again)]
    assert torch.equal(*same)


@pytest.mark.parametrize("change, message", [
    ({"obs_encoder_group_norm": False}, "with obs_encoder_group_norm=False cannot be loaded here: its ResNet-18 keeps BatchNorm"),
    ({"eval_fixed_crop": None}, "with eval_fixed_crop=False cannot be loaded here: it crops at random at evaluation"),
    ({"pred_action_steps_only": True}, "with pred_action_steps_only=True cannot be loaded here"),
    ({"shape_meta": {"obs": {"depth": {"shape": [1, 96, 96], "type": "depth"}}, "action": {"shape": [2]}}},
     "observation depth of type depth and shape \\[1, 96, 96\\]: only rgb"),
])
def test_a_hybrid_checkpoint_this_project_cannot_reproduce_is_refused_in_one_line(tmp_path, change, message):
    cfg = {k: v for k, v in (HYBRID_CFG | change).items() if v is not None}  # None: the option left to its default
    with pytest.raises(CheckpointError, match=message) as refused:
        load_diffusion_policy_ckpt(hybrid_ckpt(tmp_path / "x.ckpt", cfg), trust_pickle=True)
    assert "\n" not in str(refused.value)
