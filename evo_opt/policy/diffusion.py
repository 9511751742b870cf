"""DP-T policy: Diffusion Policy's normalizer, DDPM sampling and action interface.

``predict_action({"obs": (B, To, Do)}) -> {"action": (B, Ta, Da), "action_pred": (B, T, Da)}``
with actions in environment units (Diffusion Policy's low-dim DP-T). With ``PolicyConfig.obs_shapes`` it is
Diffusion Policy's hybrid image DP-T instead: ``predict_action({key: (B, To, *shape)})``, images as float CHW in
[0, 1], each observation step through :class:`evo_opt.policy.vision.ObsEncoder` (once per query, never cached) into
the transformer's condition. Sampling is DDPM as Diffusion Policy configures it
(100 steps, ``squaredcos_cap_v2``, epsilon prediction, ``clip_sample``; the model may instead
predict the clean actions, Diffusion Policy's other option, or diffusers' velocity), with diffusers'
``DDPMScheduler`` as the source of truth. A cache schedule is attached with
:func:`evo_opt.policy.cache.apply_schedule`; the weights, sampler and this interface are unchanged.

Example:
    >>> policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=64)).eval()
    >>> g = torch.Generator().manual_seed(0)
    >>> policy.predict_action({"obs": torch.zeros(1, 2, 18)}, generator=g)["action"].shape
    torch.Size([1, 8, 2])
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import torch
from diffusers import DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler, UniPCMultistepScheduler
from diffusers.utils.torch_utils import randn_tensor
from torch import nn
from torch.nn import functional as F

from evo_opt.policy.model import DPTConfig, TransformerForDiffusion
from evo_opt.policy.schedule import SOLVERS, ScheduleError
from evo_opt.policy.vision import ObsEncoder, encoder_output_dim

DP_SCHEDULER = dict(
    num_train_timesteps=100, beta_start=0.0001, beta_end=0.02, beta_schedule="squaredcos_cap_v2",
    variance_type="fixed_small", clip_sample=True, prediction_type="epsilon",
)

# what the model outputs: the noise, the clean actions, or the velocity (diffusers' v-prediction)
PREDICTION_TYPES = ("epsilon", "sample", "v_prediction")
# the diffusers schedulers a checkpoint may name: those whose update the cache reproduces exactly
MULTISTEP = (DPMSolverMultistepScheduler, UniPCMultistepScheduler)
SCHEDULERS = {c.__name__: c for c in (DDPMScheduler, DDIMScheduler, *MULTISTEP)}
# a schedule's solver (evo_opt.policy.schedule.SOLVERS): a scheduler class and its options, the rest of its config the policy's
SOLVER_SCHEDULERS = {
    "ddpm": (DDPMScheduler, {}),
    "ddim": (DDIMScheduler, {}),
    "dpm++2m": (DPMSolverMultistepScheduler, {"algorithm_type": "dpmsolver++", "solver_order": 2}),
    "dpm++3m": (DPMSolverMultistepScheduler, {"algorithm_type": "dpmsolver++", "solver_order": 3}),
    "unipc": (UniPCMultistepScheduler, {"solver_order": 2}),
}
assert tuple(SOLVER_SCHEDULERS) == SOLVERS


def solver_scheduler(base, solver: str):
    """The diffusers scheduler ``solver`` names, on ``base``'s noise schedule, prediction type and clip of the
    clean-action estimate: Diffusion Policy's ``clip_sample`` is, for the multistep solvers, diffusers' thresholding at
    a fixed maximum, which clamps to ``[-clip_sample_range, clip_sample_range]``."""
    cls, options = SOLVER_SCHEDULERS[solver]
    cfg = base.config
    if cls in MULTISTEP and not isinstance(base, MULTISTEP):
        options = options | {"thresholding": cfg.clip_sample, "sample_max_value": cfg.clip_sample_range}
    elif cls not in MULTISTEP and isinstance(base, MULTISTEP):
        options = options | {"clip_sample": cfg.thresholding, "clip_sample_range": cfg.sample_max_value}
    return cls.from_config(cfg, **options)


def scheduler_step(scheduler, out: torch.Tensor, t, sample: torch.Tensor, generator) -> torch.Tensor:
    """One diffusers update. Only DDPM draws noise: DDIM (eta 0) and the multistep solvers are deterministic."""
    if isinstance(scheduler, DDPMScheduler):
        return scheduler.step(out, t, sample, generator=generator).prev_sample
    return scheduler.step(out, t, sample).prev_sample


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
    # the hybrid image policy's observation keys in the checkpoint's order: (C, H, W) an image, (D,) a low-dim key;
    # obs_dim is then the encoder's feature size (None: one flat low-dim observation of obs_dim numbers)
    obs_shapes: dict | None = None
    crop_shape: tuple | None = None  # the images' eval-time centre crop (None: uncropped)

    def __post_init__(self):
        for name in ("obs_dim", "action_dim", "horizon", "n_obs_steps", "n_action_steps", "num_inference_steps",
                     "n_layer", "n_head", "n_emb"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r}: expected a positive integer")
        trained = self.scheduler.get("num_train_timesteps", DP_SCHEDULER["num_train_timesteps"])
        if self.num_inference_steps > trained:
            raise ValueError(f"num_inference_steps={self.num_inference_steps}: above the {trained} steps it was trained on")
        if self.obs_shapes is not None:
            shapes = {str(k): tuple(int(n) for n in v) for k, v in self.obs_shapes.items()}
            object.__setattr__(self, "obs_shapes", shapes)  # JSON gives lists: one canonical form
            object.__setattr__(self, "crop_shape", None if self.crop_shape is None else tuple(self.crop_shape))
            features = encoder_output_dim(shapes)
            if self.obs_dim != features:
                raise ValueError(f"obs_dim={self.obs_dim}: the encoder of obs_shapes {shapes} gives {features} features")
        elif self.crop_shape is not None:
            raise ValueError("crop_shape needs obs_shapes (images to crop)")
        if self.scheduler_class not in SCHEDULERS:
            raise ValueError(f"scheduler_class={self.scheduler_class!r}: the cache reproduces {', '.join(SCHEDULERS)} only")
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
    """Frozen-weight inference plus the training loss of Diffusion Policy's DP-T (low-dim, or hybrid image)."""

    def __init__(self, config: PolicyConfig, model: TransformerForDiffusion):
        super().__init__()
        self.config = config
        self.model = model
        if config.obs_shapes is None:
            self.obs_normalizer = MinMaxNormalizer(config.obs_dim)
        else:  # per key, as Diffusion Policy's normalizer: an image's one scale and offset maps [0, 1] to [-1, 1]
            self.obs_normalizers = nn.ModuleDict({k: MinMaxNormalizer(1 if len(shape) == 3 else shape[0])
                                                  for k, shape in config.obs_shapes.items()})
            self.obs_encoder = ObsEncoder(config.obs_shapes, config.crop_shape)
        self.action_normalizer = MinMaxNormalizer(config.action_dim)
        self.noise_scheduler = SCHEDULERS[config.scheduler_class](**config.scheduler)
        self.cache = None  # set by evo_opt.policy.cache.apply_schedule
        # what a schedule on this policy's lattice names as its solver: None for its own sampler or DDIM (a schedule
        # on a shorter lattice naming none is DDIM's), else the with_solver peer's
        self.schedule_solver = None
        self.source = None  # where it was loaded from (evo_opt.policy.checkpoint.PolicySource); None if built here

    @classmethod
    def build(cls, config: PolicyConfig) -> "DiffusionPolicy":
        return cls(config, TransformerForDiffusion(config.model))

    def with_ddim(self, num_inference_steps: int) -> "DiffusionPolicy":
        """The same weights sampled with diffusers' DDIM (eta 0) in fewer steps: the "fewer steps" peer."""
        return self.with_solver("ddim", num_inference_steps)

    def with_solver(self, solver: str, num_inference_steps: int) -> "DiffusionPolicy":
        """The same weights sampled with ``solver`` (a name of :data:`evo_opt.policy.schedule.SOLVERS`) in this many steps."""
        peer = DiffusionPolicy(replace(self.config, num_inference_steps=num_inference_steps), self.model)
        for name, module in self.named_children():  # the same modules, not copies
            setattr(peer, name, module)
        peer.noise_scheduler = solver_scheduler(self.noise_scheduler, solver)
        peer.schedule_solver = None if solver == "ddim" else solver
        peer.source = self.source
        return peer.train(self.training)

    def lattice_scheduler(self, schedule):
        """A fresh scheduler that samples on ``schedule``'s lattice (see :meth:`evo_opt.policy.schedule.Schedule.solver_on`),
        its timesteps set."""
        solver = schedule.solver_on(self.config.n_layer, self.config.num_inference_steps)
        own = self.noise_scheduler
        scheduler = type(own).from_config(own.config) if solver is None else solver_scheduler(own, solver)
        if schedule.n_steps > scheduler.config.num_train_timesteps:
            raise ScheduleError(f"a lattice of {schedule.n_steps} steps: the policy was trained on "
                             f"{scheduler.config.num_train_timesteps} timesteps")
        scheduler.set_timesteps(schedule.n_steps)
        return scheduler

    # ---- inference ---------------------------------------------------------------------
    @torch.no_grad()
    def predict_action(self, obs_dict: dict, generator: torch.Generator | list[torch.Generator] | None = None) -> dict:
        """``generator``: one for the batch, or a list of one per row, so that each row's noise depends on its own
        generator alone, whatever else is in the batch (the evaluator's per-episode noise)."""
        c = self.config
        device = self.action_normalizer.scale.device  # the policy's device; ``generator`` must live there too
        cond = self.condition(obs_dict["obs"] if "obs" in obs_dict else obs_dict)
        noise = randn_tensor((cond.shape[0], c.horizon, c.action_dim), generator=generator, device=device)
        sample = (self.cache or self).denoise(noise, cond, generator)
        action_pred = self.action_normalizer.unnormalize(sample)
        start = c.n_obs_steps - 1
        return {"action": action_pred[:, start : start + c.n_action_steps], "action_pred": action_pred}

    def condition(self, obs) -> torch.Tensor:
        """The transformer's condition ``(B, To, obs_dim)``: the first ``n_obs_steps`` of ``obs`` (a ``(B, >=To, Do)``
        tensor, or for the hybrid policy a dict of ``(B, >=To, *shape)``, or those packed key after key into one
        ``(B, >=To, sum of sizes)`` tensor as image tasks observe, see ``evo_opt.sim.tasks.wrappers.pack``) normalized,
        each step of the hybrid's through its encoder (one batch of ``B * To``, as Diffusion Policy does)."""
        c, to = self.config, self.config.n_obs_steps
        device = self.action_normalizer.scale.device
        if c.obs_shapes is not None and not isinstance(obs, dict):
            obs = self._unpacked(torch.as_tensor(obs, dtype=torch.float32, device=device))
        if c.obs_shapes is None:
            obs = torch.as_tensor(obs, dtype=torch.float32, device=device)
            if obs.ndim != 3 or obs.shape[1] < to or obs.shape[2] != c.obs_dim:
                raise ValueError(f"obs must be (B, >={to}, {c.obs_dim}), got {tuple(obs.shape)}")
            return self.obs_normalizer.normalize(obs[:, :to])
        missing = [k for k in c.obs_shapes if k not in obs]
        if missing:
            raise ValueError(f"the observation has no {', '.join(missing)} (the policy observes {', '.join(c.obs_shapes)})")
        steps = {}
        for key, shape in c.obs_shapes.items():
            x = torch.as_tensor(obs[key], dtype=torch.float32, device=device)
            if x.ndim != 2 + len(shape) or x.shape[1] < to or tuple(x.shape[2:]) != shape:
                raise ValueError(f"{key} must be (B, >={to}, {', '.join(map(str, shape))}), got {tuple(x.shape)}")
            steps[key] = self.obs_normalizers[key].normalize(x[:, :to]).flatten(0, 1)
        batch = next(iter(steps.values())).shape[0] // to
        return self.obs_encoder(steps).reshape(batch, to, -1)

    def _unpacked(self, packed: torch.Tensor) -> dict:
        sizes = [math.prod(shape) for shape in self.config.obs_shapes.values()]
        if packed.ndim != 3 or packed.shape[2] != sum(sizes):
            raise ValueError(f"a packed observation must be (B, >={self.config.n_obs_steps}, {sum(sizes)}), "
                             f"got {tuple(packed.shape)}")
        parts = torch.split(packed, sizes, dim=2)
        return {k: x.reshape(*packed.shape[:2], *shape) for (k, shape), x in zip(self.config.obs_shapes.items(), parts)}

    @torch.no_grad()
    def fit_normalizers(self, obs: torch.Tensor, action: torch.Tensor) -> "DiffusionPolicy":
        """Diffusion Policy's normalizer from demonstrations ``obs (N, Do)`` (an image task's packed) and
        ``action (N, Da)``: min-max per low-dim dimension, an image's [0, 1] to [-1, 1]."""
        self.action_normalizer.fit(action)
        if self.config.obs_shapes is None:
            self.obs_normalizer.fit(obs)
            return self
        for key, x in self._unpacked(torch.as_tensor(obs, dtype=torch.float32)[:, None]).items():
            norm = self.obs_normalizers[key]
            if x.ndim == 5:  # an image
                norm.scale.fill_(2.0), norm.offset.fill_(-1.0)
            else:
                norm.fit(x.flatten(0, 1))
        return self

    def trained_parameters(self) -> list[nn.Parameter]:
        """What training updates and EMA averages: the transformer's weights, and a hybrid's encoder's."""
        return [*self.model.parameters(), *(self.obs_encoder.parameters() if self.config.obs_shapes else ())]

    def example_observation(self, batch: int = 1, generator: torch.Generator | None = None) -> dict:
        """A random observation ``predict_action`` takes (e.g. to time or count one query)."""
        c = self.config
        if c.obs_shapes is None:
            return {"obs": torch.randn(batch, c.n_obs_steps, c.obs_dim, generator=generator)}
        return {k: torch.rand(batch, c.n_obs_steps, *shape, generator=generator) for k, shape in c.obs_shapes.items()}

    def denoise(self, sample: torch.Tensor, cond: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """The uncached reference loop, as Diffusion Policy's ``conditional_sample``."""
        scheduler = self.noise_scheduler
        scheduler.set_timesteps(self.config.num_inference_steps)
        for t in scheduler.timesteps:
            sample = scheduler_step(scheduler, self.model(sample, t, cond), t, sample, generator)
        return sample

    # ---- training ----------------------------------------------------------------------
    def compute_loss(self, obs: torch.Tensor, action: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Denoising MSE on a batch of windows ``obs (B, T, Do)`` (the hybrid's: a dict, see :meth:`condition`),
        ``action (B, T, Da)``.

        The target is the noise (``prediction_type`` epsilon, Diffusion Policy's default), the
        clean action chunk (``sample``) or the velocity (``v_prediction``)."""
        cond = self.condition(obs)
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
