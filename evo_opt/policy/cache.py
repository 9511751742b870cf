"""Residual-cache plug-in: run a frozen policy under a cache schedule (paper Eq. 1).

At ``(b, t)`` in the schedule the residual branch ``b`` is computed from its input and its
residual cached; elsewhere the branch runs no computation and the unit's cached residual is
added instead. Caches live inside one ``denoise`` call, so they reset at every action query.

The executor also removes per-step work that is fixed per query or per model, each step
checked equal to the reference path in the tests:

* the time token's memory and its cross-attention keys/values depend only on the timestep:
  computed once per schedule for all timesteps;
* the observation tokens' memory and keys/values are computed once per query;
* the sampler update uses coefficients precomputed from diffusers' ``DDPMScheduler`` (or, for a
  policy sampled with DDIM, its ``DDIMScheduler``, eta 0) with the same float32 arithmetic, and
  draws its noise from the caller's generator (or one generator per row) in the same order; the
  multistep solvers (DPM-Solver++, UniPC) step through their own diffusers scheduler.

A schedule carries its lattice (``Schedule.solver`` and ``n_steps``): on a lattice of N steps the
executor samples with that solver (DDIM where a shorter schedule names none) and caches across its
steps exactly as across the policy's own, so ``apply_schedule(policy, schedule)`` runs any
frontier point on the policy as loaded.

Example:
    >>> from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
    >>> from evo_opt.policy.schedule import Schedule
    >>> policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=64)).eval()
    >>> with apply_schedule(policy, Schedule.uniform(n_layers=2, refreshes_per_unit=8)):
    ...     out = policy.predict_action({"obs": torch.zeros(1, 2, 18)})
    >>> policy.cache is None
    True
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from diffusers.utils.torch_utils import randn_tensor
from torch.nn import functional as F

from evo_opt.policy.diffusion import PREDICTION_TYPES, scheduler_step
from evo_opt.policy.schedule import Schedule

SA, CA, FFN = 0, 1, 2


@dataclass(frozen=True)
class DDPMCoefficients:
    """Per-step constants of ``DDPMScheduler.step`` in loop order (0-d float32 tensors)."""

    sqrt_beta_prod: tuple
    sqrt_alpha_prod: tuple
    orig_coeff: tuple
    sample_coeff: tuple
    noise_std: tuple  # None where the timestep is 0 (no noise is drawn there)
    clip_range: float | None
    prediction_type: str = "epsilon"  # what the model outputs: epsilon, sample or v_prediction

    @classmethod
    def from_scheduler(cls, scheduler, num_inference_steps: int) -> "DDPMCoefficients":
        cfg = scheduler.config
        if cfg.prediction_type not in PREDICTION_TYPES or cfg.thresholding or cfg.variance_type != "fixed_small":
            raise NotImplementedError("the cached sampler supports epsilon, sample or v prediction with fixed_small variance")
        scheduler.set_timesteps(num_inference_steps)
        rows = []
        for t in scheduler.timesteps.tolist():
            prev_t = scheduler.previous_timestep(t)
            alpha_prod = scheduler.alphas_cumprod[t]
            alpha_prod_prev = scheduler.alphas_cumprod[prev_t] if prev_t >= 0 else scheduler.one
            beta_prod, beta_prod_prev = 1 - alpha_prod, 1 - alpha_prod_prev
            alpha = alpha_prod / alpha_prod_prev
            rows.append((
                beta_prod ** 0.5, alpha_prod ** 0.5,
                alpha_prod_prev ** 0.5 * (1 - alpha) / beta_prod, alpha ** 0.5 * beta_prod_prev / beta_prod,
                scheduler._get_variance(t) ** 0.5 if t > 0 else None,
            ))
        return cls(*map(tuple, zip(*rows)), clip_range=cfg.clip_sample_range if cfg.clip_sample else None,
                   prediction_type=cfg.prediction_type)

    def step(self, k: int, out: torch.Tensor, sample: torch.Tensor, generator) -> torch.Tensor:
        x0 = _clean_estimate(self, k, out, sample)
        prev = self.orig_coeff[k] * x0 + self.sample_coeff[k] * sample
        if self.noise_std[k] is not None:
            prev = prev + self.noise_std[k] * randn_tensor(out.shape, generator=generator, device=out.device, dtype=out.dtype)
        return prev


@dataclass(frozen=True)
class DDIMCoefficients:
    """Per-step constants of ``DDIMScheduler.step`` with eta 0 (deterministic), in loop order."""

    sqrt_beta_prod: tuple
    sqrt_alpha_prod: tuple
    sqrt_alpha_prod_prev: tuple
    direction_coeff: tuple  # (1 - alpha_prod_prev - std**2) ** 0.5 with std = 0
    clip_range: float | None
    prediction_type: str = "epsilon"

    @classmethod
    def from_scheduler(cls, scheduler, num_inference_steps: int) -> "DDIMCoefficients":
        cfg = scheduler.config
        if cfg.prediction_type not in PREDICTION_TYPES or cfg.thresholding:
            raise NotImplementedError("the cached sampler supports epsilon, sample or v prediction without thresholding")
        scheduler.set_timesteps(num_inference_steps)
        rows = []
        for t in scheduler.timesteps.tolist():
            prev_t = t - cfg.num_train_timesteps // num_inference_steps
            alpha_prod = scheduler.alphas_cumprod[t]
            alpha_prod_prev = scheduler.alphas_cumprod[prev_t] if prev_t >= 0 else scheduler.final_alpha_cumprod
            std = 0.0 * scheduler._get_variance(t, prev_t) ** 0.5
            rows.append(((1 - alpha_prod) ** 0.5, alpha_prod ** 0.5, alpha_prod_prev ** 0.5,
                         (1 - alpha_prod_prev - std ** 2) ** 0.5))
        return cls(*map(tuple, zip(*rows)), clip_range=cfg.clip_sample_range if cfg.clip_sample else None,
                   prediction_type=cfg.prediction_type)

    def step(self, k: int, out: torch.Tensor, sample: torch.Tensor, generator) -> torch.Tensor:
        x0 = _clean_estimate(self, k, out, sample, clip=False)
        if self.prediction_type == "epsilon":
            eps = out
        elif self.prediction_type == "sample":
            eps = (sample - self.sqrt_alpha_prod[k] * x0) / self.sqrt_beta_prod[k]
        else:  # v_prediction
            eps = self.sqrt_alpha_prod[k] * out + self.sqrt_beta_prod[k] * sample
        if self.clip_range is not None:
            x0 = x0.clamp(-self.clip_range, self.clip_range)
        return self.sqrt_alpha_prod_prev[k] * x0 + self.direction_coeff[k] * eps


class SolverSteps:
    """A multistep solver's update through its own diffusers ``step``; its history of model outputs lives in the
    scheduler and is reset at each query's first step."""

    def __init__(self, scheduler, num_inference_steps: int):
        self.scheduler, self.n_steps = scheduler, num_inference_steps
        scheduler.set_timesteps(num_inference_steps)
        self.timesteps = scheduler.timesteps.clone()

    def step(self, k: int, out: torch.Tensor, sample: torch.Tensor, generator) -> torch.Tensor:
        if k == 0:
            self.scheduler.set_timesteps(self.n_steps)
        return scheduler_step(self.scheduler, out, self.timesteps[k], sample, generator)


def sampler_coefficients(scheduler, num_inference_steps: int):
    """The cached loop's update for a lattice's scheduler: DDPM, DDIM (eta 0), or a multistep solver's own."""
    if isinstance(scheduler, DDIMScheduler):
        return DDIMCoefficients.from_scheduler(scheduler, num_inference_steps)
    if isinstance(scheduler, DDPMScheduler):
        return DDPMCoefficients.from_scheduler(scheduler, num_inference_steps)
    return SolverSteps(scheduler, num_inference_steps)


def _clean_estimate(coeffs, k: int, out: torch.Tensor, sample: torch.Tensor, clip: bool = True) -> torch.Tensor:
    """The clean-action estimate x0 from the model output, as diffusers' schedulers compute it."""
    if coeffs.prediction_type == "epsilon":
        x0 = (sample - coeffs.sqrt_beta_prod[k] * out) / coeffs.sqrt_alpha_prod[k]
    elif coeffs.prediction_type == "sample":
        x0 = out
    else:  # v_prediction
        x0 = coeffs.sqrt_alpha_prod[k] * sample - coeffs.sqrt_beta_prod[k] * out
    if clip and coeffs.clip_range is not None:
        x0 = x0.clamp(-coeffs.clip_range, coeffs.clip_range)
    return x0


class CachedDenoiser:
    """Runs the denoising loop of ``policy`` under ``schedule``. Built by :func:`apply_schedule`."""

    def __init__(self, policy, schedule: Schedule):
        model = policy.model
        c = model.config
        scheduler = policy.lattice_scheduler(schedule)
        if model.training:
            raise RuntimeError("apply_schedule needs the policy in eval mode (call policy.eval())")
        self.model, self.schedule = model, schedule
        self.coeffs = sampler_coefficients(scheduler, schedule.n_steps)
        self.timesteps = scheduler.timesteps.clone()
        grid = schedule.mask()
        self.computed = [tuple(int(b) for b in grid[:, k].nonzero()[0]) for k in range(schedule.n_steps)]
        self.n_heads, self.n_emb = c.n_head, c.n_emb
        layers = model.decoder.layers
        self.layers = layers
        self.ca_layers = [l for l in range(c.n_layer) if grid[3 * l + CA].any()]
        with torch.no_grad():  # on the model's device: move the policy before applying a schedule
            time_emb = model.time_embedding(self.timesteps.float().to(model.pos_emb.device))[:, None]  # (T, 1, E)
            time_memory = model.encoder(time_emb + model.cond_pos_emb[:, :1])  # (T, 1, E)
            # cross-attention keys/values of the time token, per layer: (T, 1, 2E)
            self.time_kv = {l: self._kv(l, time_memory) for l in self.ca_layers}

    def _kv(self, layer: int, memory: torch.Tensor) -> torch.Tensor:
        attn = self.layers[layer].multihead_attn
        E = self.n_emb
        return F.linear(memory, attn.in_proj_weight[E:], attn.in_proj_bias[E:])

    def _heads(self, x: torch.Tensor, parts: int) -> torch.Tensor:
        """``(B, N, parts*E) -> (parts, B, H, N, E/H)``."""
        B, N, _ = x.shape
        return x.view(B, N, parts, self.n_heads, self.n_emb // self.n_heads).permute(2, 0, 3, 1, 4)

    def _merge(self, x: torch.Tensor) -> torch.Tensor:
        B, H, N, D = x.shape
        return x.transpose(1, 2).reshape(B, N, H * D)

    def _branch(self, unit: int, h: torch.Tensor, k: int, obs_kv: dict) -> torch.Tensor:
        layer, kind = divmod(unit, 3)
        mod = self.layers[layer]
        if kind == SA:
            attn = mod.self_attn
            x = F.layer_norm(h, mod.norm1.normalized_shape, mod.norm1.weight, mod.norm1.bias, mod.norm1.eps)
            q, kk, v = self._heads(F.linear(x, attn.in_proj_weight, attn.in_proj_bias), 3)
            out = F.scaled_dot_product_attention(q, kk, v, is_causal=self.model.mask is not None)
            return F.linear(self._merge(out), attn.out_proj.weight, attn.out_proj.bias)
        if kind == CA:
            attn = mod.multihead_attn
            E = self.n_emb
            x = F.layer_norm(h, mod.norm2.normalized_shape, mod.norm2.weight, mod.norm2.bias, mod.norm2.eps)
            q = self._heads(F.linear(x, attn.in_proj_weight[:E], attn.in_proj_bias[:E]), 1)[0]
            kv = torch.cat([self.time_kv[layer][k].expand(h.shape[0], 1, 2 * E), obs_kv[layer]], dim=1)
            kk, v = self._heads(kv, 2)
            out = F.scaled_dot_product_attention(q, kk, v, attn_mask=self.model.memory_mask)
            return F.linear(self._merge(out), attn.out_proj.weight, attn.out_proj.bias)
        x = F.layer_norm(h, mod.norm3.normalized_shape, mod.norm3.weight, mod.norm3.bias, mod.norm3.eps)
        return F.linear(F.gelu(F.linear(x, mod.linear1.weight, mod.linear1.bias)), mod.linear2.weight, mod.linear2.bias)

    @torch.no_grad()
    def denoise(self, sample: torch.Tensor, cond: torch.Tensor, generator) -> torch.Tensor:
        model, n_units = self.model, self.schedule.n_units
        obs_memory = model.encoder(model.cond_obs_emb(cond) + model.cond_pos_emb[:, 1 : 1 + cond.shape[1]])
        obs_kv = {l: self._kv(l, obs_memory) for l in self.ca_layers}
        pos_emb = model.pos_emb[:, : sample.shape[1]]
        cache = sample.new_empty((n_units, *sample.shape[:2], self.n_emb))
        for k, computed in enumerate(self.computed):
            h = model.input_emb(sample) + pos_emb
            nxt = 0  # first unit whose residual is not yet added to h
            for b in computed:
                h = _add_cached(h, cache, nxt, b)
                cache[b] = self._branch(b, h, k, obs_kv)
                h = h + cache[b]
                nxt = b + 1
            h = _add_cached(h, cache, nxt, n_units)
            out = model.head(model.ln_f(h))
            sample = self.coeffs.step(k, out, sample, generator)
        return sample


def _add_cached(h: torch.Tensor, cache: torch.Tensor, start: int, stop: int) -> torch.Tensor:
    """Add the cached residuals of units ``start..stop-1`` (skipped branches) to ``h``."""
    if stop - start == 1:
        return h + cache[start]
    if stop > start:
        return h + cache[start:stop].sum(0)
    return h


def apply_schedule(policy, schedule: Schedule) -> "_Handle":
    """Attach ``schedule`` to ``policy`` (``predict_action`` then uses it); undo with ``remove_schedule``.

    Also a context manager: ``with apply_schedule(policy, s): ...`` removes it on exit.
    """
    policy.cache = CachedDenoiser(policy, schedule)
    return _Handle(policy)


def remove_schedule(policy) -> None:
    policy.cache = None


class _Handle:
    def __init__(self, policy):
        self.policy = policy

    def __enter__(self):
        return self.policy

    def __exit__(self, *exc):
        remove_schedule(self.policy)
