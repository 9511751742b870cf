import numpy as np
import pytest
import torch

from evo_opt.policy.cache import CachedDenoiser, DDIMCoefficients, DDPMCoefficients, apply_schedule, remove_schedule
from evo_opt.policy.diffusion import scheduler_step, solver_scheduler
from evo_opt.policy.schedule import Schedule, ScheduleError

OBS = torch.randn(3, 2, 18, generator=torch.Generator().manual_seed(7))


def predict(policy, seed=1):
    return policy.predict_action({"obs": OBS}, generator=torch.Generator().manual_seed(seed))


def test_reference_path_is_reproducible(tiny_policy):
    a, b = predict(tiny_policy), predict(tiny_policy)
    assert torch.equal(a["action_pred"], b["action_pred"])
    assert a["action"].shape == (3, 8, 2)
    assert torch.equal(a["action"], a["action_pred"][:, 1:9])  # starts at n_obs_steps - 1
    assert not torch.equal(predict(tiny_policy, seed=2)["action"], a["action"])


def read_as(policy, prediction_type):
    """The same weights read as another kind of predictor (``prediction_type``)."""
    from evo_opt.policy.diffusion import DiffusionPolicy

    peer = DiffusionPolicy(policy.config.with_prediction_type(prediction_type), policy.model)
    peer.load_state_dict(policy.state_dict())
    return peer.eval()


EACH_PREDICTION_TYPE = pytest.mark.parametrize("prediction_type", ["epsilon", "sample", "v_prediction"])


@EACH_PREDICTION_TYPE
def test_full_schedule_reproduces_uncached_actions(tiny_policy, prediction_type):
    policy = read_as(tiny_policy, prediction_type)
    reference = predict(policy)["action_pred"]
    if prediction_type != "epsilon":  # the reading matters
        assert (reference - predict(tiny_policy)["action_pred"]).abs().max().item() > 1e-3
    with apply_schedule(policy, Schedule.full(n_layers=2, n_steps=10)):
        cached = predict(policy)["action_pred"]
        again = predict(policy)["action_pred"]
    assert torch.equal(cached, again)  # same code path, same generator: identical tensors
    assert (cached - reference).abs().max().item() <= 1e-6
    assert policy.cache is None  # the context manager removed the plug-in


def test_full_schedule_paper_size_matches_reference():
    from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig

    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2)).eval()
    obs = {"obs": OBS[:1]}
    reference = policy.predict_action(obs, generator=torch.Generator().manual_seed(3))["action_pred"]
    apply_schedule(policy, Schedule.full())
    cached = policy.predict_action(obs, generator=torch.Generator().manual_seed(3))["action_pred"]
    assert (cached - reference).abs().max().item() <= 1e-6


@EACH_PREDICTION_TYPE
def test_ddpm_coefficients_match_diffusers(tiny_policy, prediction_type):
    scheduler = read_as(tiny_policy, prediction_type).noise_scheduler
    coeffs = DDPMCoefficients.from_scheduler(scheduler, 10)
    sample, out = torch.randn(2, 16, 2), torch.randn(2, 16, 2)
    for k, t in enumerate(scheduler.timesteps):
        ours = coeffs.step(k, out, sample, torch.Generator().manual_seed(k))
        theirs = scheduler.step(out, t, sample, generator=torch.Generator().manual_seed(k)).prev_sample
        assert torch.equal(ours, theirs)


@EACH_PREDICTION_TYPE
def test_ddim_coefficients_match_diffusers(tiny_policy, prediction_type):
    scheduler = read_as(tiny_policy, prediction_type).with_ddim(4).noise_scheduler
    coeffs = DDIMCoefficients.from_scheduler(scheduler, 4)
    sample, out = torch.randn(2, 16, 2), 3 * torch.randn(2, 16, 2)  # large outputs: the clip matters
    for k, t in enumerate(scheduler.timesteps):
        ours = coeffs.step(k, out, sample, None)
        assert torch.equal(ours, scheduler.step(out, t, sample).prev_sample)


@EACH_PREDICTION_TYPE
def test_full_schedule_on_a_ddim_lattice_reproduces_plain_ddim(tiny_policy, prediction_type):
    """The lattice is B x N on a policy sampled with DDIM at N steps; the full schedule is plain DDIM-N."""
    policy = read_as(tiny_policy, prediction_type).with_ddim(4)
    reference = predict(policy)["action_pred"]
    assert (reference - predict(tiny_policy)["action_pred"]).abs().max().item() > 1e-3  # DDIM-4 is not DDPM-10
    for host in (policy, read_as(tiny_policy, prediction_type)):  # the DDIM peer, or the policy as loaded
        with apply_schedule(host, Schedule.full(n_layers=2, n_steps=4)):
            cached = predict(host)["action_pred"]
        assert (cached - reference).abs().max().item() <= 1e-6
    with pytest.raises(ScheduleError, match="2 layers x 10 steps names no solver and has more steps than the policy"):
        apply_schedule(policy, Schedule.full(n_layers=2, n_steps=10))


MULTISTEP_SOLVERS = pytest.mark.parametrize("solver", ["dpm++2m", "dpm++3m", "unipc"])


@MULTISTEP_SOLVERS
@EACH_PREDICTION_TYPE
def test_full_schedule_on_a_solver_lattice_reproduces_the_uncached_solver(tiny_policy, solver, prediction_type):
    """A schedule that names its solver runs on the policy as loaded; full, it is the uncached solver, query after
    query (the multistep history is reset at each)."""
    policy = read_as(tiny_policy, prediction_type)
    peer = policy.with_solver(solver, 6)
    reference = predict(peer)["action_pred"]
    assert torch.equal(predict(peer)["action_pred"], reference)
    assert (reference - predict(policy.with_ddim(6))["action_pred"]).abs().max().item() > 1e-4  # not DDIM
    for host in (policy, peer):
        with apply_schedule(host, Schedule.full(n_layers=2, n_steps=6, solver=solver)):
            for _ in range(2):
                assert (predict(host)["action_pred"] - reference).abs().max().item() <= 1e-6
    assert policy.cache is None and type(policy.noise_scheduler).__name__ == "DDPMScheduler"


@MULTISTEP_SOLVERS
def test_sparse_schedule_on_a_solver_lattice_follows_eq1(tiny_policy, solver):
    schedule = Schedule.random(17, np.random.default_rng(4), n_layers=2, n_steps=5, solver=solver)
    with torch.no_grad():
        expected = cached_by_definition(tiny_policy.with_solver(solver, 5), schedule, OBS, torch.Generator().manual_seed(5))
    with apply_schedule(tiny_policy, schedule):
        got = predict(tiny_policy, seed=5)["action_pred"]
    assert (got - expected).abs().max().item() <= 1e-5


@MULTISTEP_SOLVERS
def test_a_solver_keeps_the_policys_noise_schedule_and_clip(tiny_policy, solver):
    """Built from the policy's DDPM config: the same alphas and prediction type; its thresholding at a fixed maximum
    is Diffusion Policy's clip of the clean-action estimate to [-1, 1]."""
    base = tiny_policy.noise_scheduler
    scheduler = solver_scheduler(base, solver)
    assert torch.equal(scheduler.alphas_cumprod, base.alphas_cumprod)
    assert scheduler.config.prediction_type == base.config.prediction_type
    x0 = 3 * torch.randn(4, 16, 2, generator=torch.Generator().manual_seed(0))
    assert torch.equal(scheduler._threshold_sample(x0), x0.clamp(-1, 1))
    unclipped = solver_scheduler(type(base).from_config(base.config, clip_sample=False), solver)
    assert not unclipped.config.thresholding


def test_sparse_schedule_on_a_ddim_lattice_follows_eq1(tiny_policy):
    policy = tiny_policy.with_ddim(5)
    schedule = Schedule.random(17, np.random.default_rng(3), n_layers=2, n_steps=5)
    with torch.no_grad():
        expected = cached_by_definition(policy, schedule, OBS, torch.Generator().manual_seed(5))
    with apply_schedule(policy, schedule):
        got = predict(policy, seed=5)["action_pred"]
    assert (got - expected).abs().max().item() <= 1e-5


@EACH_PREDICTION_TYPE
def test_training_target_follows_the_prediction_type(tiny_policy, prediction_type):
    policy = read_as(tiny_policy, prediction_type)  # eval mode: no dropout, so the model call below repeats
    obs, action = torch.randn(4, 16, 18), torch.randn(4, 16, 2)
    loss = policy.compute_loss(obs, action, generator=torch.Generator().manual_seed(0))
    # redo the loss by hand with the same random draws
    g = torch.Generator().manual_seed(0)
    clean = policy.action_normalizer.normalize(action)
    noise = torch.randn(clean.shape, generator=g)
    steps = torch.randint(0, 100, (4,), generator=g)
    noisy = policy.noise_scheduler.add_noise(clean, noise, steps)
    out = policy.model(noisy, steps, policy.obs_normalizer.normalize(obs[:, :2]))
    a = policy.noise_scheduler.alphas_cumprod[steps].sqrt()[:, None, None]
    s = (1 - policy.noise_scheduler.alphas_cumprod[steps]).sqrt()[:, None, None]
    targets = {"epsilon": noise, "sample": clean, "v_prediction": a * noise - s * clean}
    for kind, target in targets.items():
        matches = torch.allclose(loss, torch.nn.functional.mse_loss(out, target), atol=1e-6)
        assert matches == (kind == prediction_type), kind


def cached_by_definition(policy, schedule, obs, generator):
    """Eq. 1 written out on the reference modules: a slow, independent re-implementation."""
    model, grid = policy.model, schedule.mask()
    scheduler = policy.noise_scheduler
    scheduler.set_timesteps(schedule.n_steps)
    cond = policy.obs_normalizer.normalize(obs)
    sample = torch.randn((obs.shape[0], 16, 2), generator=generator)
    cache = {}
    for k, t in enumerate(scheduler.timesteps):
        time_emb = model.time_embedding(t[None].expand(obs.shape[0])).unsqueeze(1)
        memory = model.encoder(torch.cat([time_emb, model.cond_obs_emb(cond)], 1) + model.cond_pos_emb)
        x = model.input_emb(sample) + model.pos_emb
        for layer_idx, layer in enumerate(model.decoder.layers):
            branches = (
                lambda h: layer._sa_block(layer.norm1(h), model.mask, None, is_causal=True),
                lambda h: layer._mha_block(layer.norm2(h), memory, model.memory_mask, None),
                lambda h: layer._ff_block(layer.norm3(h)),
            )
            for kind, branch in enumerate(branches):
                b = 3 * layer_idx + kind
                if grid[b, k]:
                    cache[b] = branch(x)
                x = x + cache[b]
        eps = model.head(model.ln_f(x))
        sample = scheduler_step(scheduler, eps, t, sample, generator)
    return policy.action_normalizer.unnormalize(sample)


def test_sparse_schedule_follows_eq1(tiny_policy):
    schedule = Schedule.random(14, np.random.default_rng(0), n_layers=2, n_steps=10)
    with torch.no_grad():
        expected = cached_by_definition(tiny_policy, schedule, OBS, torch.Generator().manual_seed(1))
    apply_schedule(tiny_policy, schedule)
    got = predict(tiny_policy)["action_pred"]
    assert (got - expected).abs().max().item() <= 1e-5
    # and the cache matters: a different sparse schedule gives different actions
    apply_schedule(tiny_policy, Schedule.random(14, np.random.default_rng(1), n_layers=2, n_steps=10))
    assert (predict(tiny_policy)["action_pred"] - got).abs().max().item() > 1e-4


def test_skipped_branches_run_no_computation(tiny_policy):
    calls = []
    schedule = Schedule.random(9, np.random.default_rng(0), n_layers=2, n_steps=10)
    denoiser = CachedDenoiser(tiny_policy, schedule)
    original = denoiser._branch
    denoiser._branch = lambda b, h, k, kv: calls.append((b, k)) or original(b, h, k, kv)
    tiny_policy.cache = denoiser
    predict(tiny_policy)
    assert sorted(calls) == sorted((b, t) for b, t in schedule.positions)


def test_caches_reset_per_query(tiny_policy):
    apply_schedule(tiny_policy, Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2))
    first = predict(tiny_policy)["action"]
    predict(tiny_policy, seed=5)  # a different query in between must not leak into the next
    assert torch.equal(predict(tiny_policy)["action"], first)


def test_plugin_leaves_policy_unchanged(tiny_policy):
    before = {k: v.clone() for k, v in tiny_policy.state_dict().items()}
    reference = predict(tiny_policy)["action"]
    apply_schedule(tiny_policy, Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=3))
    predict(tiny_policy)
    remove_schedule(tiny_policy)
    assert all(torch.equal(v, tiny_policy.state_dict()[k]) for k, v in before.items())
    assert torch.equal(predict(tiny_policy)["action"], reference)


def test_lattice_mismatch_is_rejected(tiny_policy):
    with pytest.raises(ScheduleError, match=r"schedule lattice 8 layers x 100 steps does not match the policy \(2 layers\)"):
        apply_schedule(tiny_policy, Schedule.uniform())
