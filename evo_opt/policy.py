"""Low-dim DP-T policy: Diffusion Policy's normalizer, DDPM sampling and action interface.

``predict_action({"obs": (B, To, Do)}) -> {"action": (B, Ta, Da), "action_pred": (B, T, Da)}``
with actions in environment units. Sampling is DDPM as Diffusion Policy configures it
(100 steps, ``squaredcos_cap_v2``, epsilon prediction, ``clip_sample``; the model may instead
predict the clean actions, Diffusion Policy's other option, or diffusers' velocity), with diffusers'
``DDPMScheduler`` as the source of truth. A cache schedule is attached with
:func:`evo_opt.cache.apply_schedule`; the weights, sampler and this interface are unchanged.

Example:
    >>> policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=64)).eval()
    >>> g = torch.Generator().manual_seed(0)
    >>> policy.predict_action({"obs": torch.zeros(1, 2, 18)}, generator=g)["action"].shape
    torch.Size([1, 8, 2])
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn
from torch.nn import functional as F

from evo_opt.model import DPTConfig, TransformerForDiffusion

DP_SCHEDULER = dict(
    num_train_timesteps=100, beta_start=0.0001, beta_end=0.02, beta_schedule="squaredcos_cap_v2",
    variance_type="fixed_small", clip_sample=True, prediction_type="epsilon",
)

# what the model outputs: the noise, the clean actions, or the velocity (diffusers' v-prediction)
PREDICTION_TYPES = ("epsilon", "sample", "v_prediction")
# the diffusers schedulers a policy samples with: those whose update the cache reproduces exactly
SCHEDULERS = {"DDPMScheduler": DDPMScheduler, "DDIMScheduler": DDIMScheduler}


@dataclass(frozen=True)
class PolicyConfig:
    """Everything needed to rebuild a policy. The model sizes default to the paper's DP-T."""

    obs_dim: int
    action_dim: int
    horizon: int = 16
    n_obs_steps: int = 2
    n_action_steps: int = 8
    num_inference_steps: int = 100
    n_layer: int = 8
    n_head: int = 4
    n_emb: int = 256
    n_ff: int | None = None
    p_drop_emb: float = 0.0
    p_drop_attn: float = 0.3
    scheduler: dict = field(default_factory=lambda: dict(DP_SCHEDULER))
    scheduler_class: str = "DDPMScheduler"  # a key of SCHEDULERS; ``scheduler`` holds its arguments

    def __post_init__(self):
        if self.scheduler_class not in SCHEDULERS:
            raise ValueError(f"scheduler_class={self.scheduler_class!r}: the cache reproduces {' and '.join(SCHEDULERS)} only")
        if not 1 <= self.n_action_steps <= self.horizon - self.n_obs_steps + 1:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} must be in [1, horizon - n_obs_steps + 1 = "
                f"{self.horizon - self.n_obs_steps + 1}]"
            )

    @property
    def model(self) -> DPTConfig:
        return DPTConfig(
            input_dim=self.action_dim, output_dim=self.action_dim, cond_dim=self.obs_dim,
            horizon=self.horizon, n_obs_steps=self.n_obs_steps, n_layer=self.n_layer,
            n_head=self.n_head, n_emb=self.n_emb, n_ff=self.n_ff,
            p_drop_emb=self.p_drop_emb, p_drop_attn=self.p_drop_attn,
        )

    def with_prediction_type(self, prediction_type: str | None) -> "PolicyConfig":
        """This config with the model's target set (``None``: unchanged), e.g. to re-target a fine-tune."""
        if prediction_type is None:
            return self
        return replace(self, scheduler=self.scheduler | {"prediction_type": prediction_type})

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "PolicyConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown policy config keys: {', '.join(unknown)}")
        return cls(**data)


class MinMaxNormalizer(nn.Module):
    """Diffusion Policy's ``LinearNormalizer`` in ``limits`` mode: each dim maps to [-1, 1]."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("scale", torch.ones(dim))
        self.register_buffer("offset", torch.zeros(dim))

    @torch.no_grad()
    def fit(self, data: torch.Tensor, range_eps: float = 1e-4) -> "MinMaxNormalizer":
        data = torch.as_tensor(data, dtype=torch.float32).reshape(-1, self.scale.shape[0])
        lo, hi = data.min(0).values, data.max(0).values
        span = hi - lo
        flat = span < range_eps  # constant dims: shift to 0, keep unit scale
        span[flat] = 2.0
        scale = 2.0 / span
        offset = -1.0 - scale * lo
        offset[flat] = -lo[flat]
        self.scale.copy_(scale)
        self.offset.copy_(offset)
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.scale + self.offset

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.offset) / self.scale


class DiffusionPolicy(nn.Module):
    """Frozen-weight inference plus the training loss of Diffusion Policy's low-dim DP-T."""

    def __init__(self, config: PolicyConfig, model: TransformerForDiffusion):
        super().__init__()
        self.config = config
        self.model = model
        self.obs_normalizer = MinMaxNormalizer(config.obs_dim)
        self.action_normalizer = MinMaxNormalizer(config.action_dim)
        self.noise_scheduler = SCHEDULERS[config.scheduler_class](**config.scheduler)
        self.cache = None  # set by evo_opt.cache.apply_schedule

    @classmethod
    def build(cls, config: PolicyConfig) -> "DiffusionPolicy":
        return cls(config, TransformerForDiffusion(config.model))

    def with_ddim(self, num_inference_steps: int) -> "DiffusionPolicy":
        """The same weights sampled with diffusers' DDIM (eta 0) in fewer steps: the "fewer steps" peer."""
        peer = DiffusionPolicy(replace(self.config, num_inference_steps=num_inference_steps), self.model)
        peer.obs_normalizer, peer.action_normalizer = self.obs_normalizer, self.action_normalizer
        peer.noise_scheduler = DDIMScheduler.from_config(self.noise_scheduler.config)
        return peer.train(self.training)

    # ---- inference ---------------------------------------------------------------------
    @torch.no_grad()
    def predict_action(self, obs_dict: dict, generator: torch.Generator | None = None) -> dict:
        c = self.config
        device = self.obs_normalizer.scale.device  # the policy's device; ``generator`` must live there too
        obs = torch.as_tensor(obs_dict["obs"], dtype=torch.float32, device=device)
        if obs.ndim != 3 or obs.shape[1] < c.n_obs_steps or obs.shape[2] != c.obs_dim:
            raise ValueError(f"obs must be (B, >={c.n_obs_steps}, {c.obs_dim}), got {tuple(obs.shape)}")
        cond = self.obs_normalizer.normalize(obs[:, : c.n_obs_steps])
        noise = torch.randn((obs.shape[0], c.horizon, c.action_dim), generator=generator, device=device)
        sample = (self.cache or self).denoise(noise, cond, generator)
        action_pred = self.action_normalizer.unnormalize(sample)
        start = c.n_obs_steps - 1
        return {"action": action_pred[:, start : start + c.n_action_steps], "action_pred": action_pred}

    def denoise(self, sample: torch.Tensor, cond: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """The uncached reference loop, as Diffusion Policy's ``conditional_sample``."""
        scheduler = self.noise_scheduler
        scheduler.set_timesteps(self.config.num_inference_steps)
        for t in scheduler.timesteps:
            eps = self.model(sample, t, cond)
            sample = scheduler.step(eps, t, sample, generator=generator).prev_sample
        return sample

    # ---- training ----------------------------------------------------------------------
    def compute_loss(self, obs: torch.Tensor, action: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Denoising MSE on a batch of windows ``obs (B, T, Do)``, ``action (B, T, Da)``.

        The target is the noise (``prediction_type`` epsilon, Diffusion Policy's default), the
        clean action chunk (``sample``) or the velocity (``v_prediction``)."""
        cond = self.obs_normalizer.normalize(obs[:, : self.config.n_obs_steps])
        target = self.action_normalizer.normalize(action)
        noise = torch.randn(target.shape, generator=generator, device=target.device)
        steps = torch.randint(0, self.noise_scheduler.config.num_train_timesteps, (target.shape[0],), generator=generator,
                              device=target.device)
        noisy = self.noise_scheduler.add_noise(target, noise, steps)
        kind = self.noise_scheduler.config.prediction_type
        if kind == "epsilon":
            goal = noise
        elif kind == "sample":
            goal = target
        elif kind == "v_prediction":
            goal = self.noise_scheduler.get_velocity(target, noise, steps)
        else:
            raise ValueError(f"prediction_type {kind!r}: supported are {', '.join(PREDICTION_TYPES)}")
        return F.mse_loss(self.model(noisy, steps, cond), goal)
