"""Transformer denoiser with Diffusion Policy's ``TransformerForDiffusion`` layout.

Only the variant DP-T uses for low-dim tasks is built: the time step and the observations are
the *memory* of a pre-norm ``nn.TransformerDecoder`` (``time_as_cond=True``, ``obs_as_cond``),
the memory goes through the per-token MLP cond encoder (``n_cond_layers=0``), and the action
tokens attend causally. Parameter and buffer names and shapes are identical to Diffusion
Policy's, so its ``state_dict`` loads without remapping (``_dummy_variable`` included: Diffusion
Policy's ``ModuleAttrMixin`` registers it and its checkpoints carry it).

Example:
    >>> cfg = DPTConfig(input_dim=2, output_dim=2, cond_dim=18, n_layer=2, n_emb=64)
    >>> model = TransformerForDiffusion(cfg).eval()
    >>> model(torch.zeros(1, 16, 2), torch.tensor(99), torch.zeros(1, 2, 18)).shape
    torch.Size([1, 16, 2])
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class DPTConfig:
    """Sizes of the denoiser. Defaults are Diffusion Policy's DP-T (the paper's model)."""

    input_dim: int
    output_dim: int
    cond_dim: int
    horizon: int = 16
    n_obs_steps: int = 2
    n_layer: int = 8
    n_head: int = 4
    n_emb: int = 256
    n_ff: int | None = None  # Diffusion Policy hard-codes 4 * n_emb
    p_drop_emb: float = 0.0
    p_drop_attn: float = 0.3
    causal_attn: bool = True

    def __post_init__(self):
        for name in ("input_dim", "output_dim", "cond_dim", "horizon", "n_obs_steps", "n_layer", "n_head", "n_emb"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"DPTConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.n_emb % self.n_head:
            raise ValueError(f"DPTConfig.n_emb={self.n_emb} is not divisible by n_head={self.n_head}")

    @property
    def ff_dim(self) -> int:
        return self.n_ff or 4 * self.n_emb

    @property
    def n_cond_tokens(self) -> int:
        """Memory length: one time token plus one token per observation step."""
        return 1 + self.n_obs_steps

    def to_dict(self) -> dict:
        return asdict(self)


def sinusoidal_embedding(timesteps: torch.Tensor, dim: int) -> torch.Tensor:
    """Diffusion Policy's ``SinusoidalPosEmb``: ``(N,) -> (N, dim)``."""
    half = dim // 2
    freq = torch.exp(torch.arange(half, device=timesteps.device) * -(math.log(10000) / (half - 1)))
    angle = timesteps[:, None] * freq[None, :]
    return torch.cat((angle.sin(), angle.cos()), dim=-1)


class TransformerForDiffusion(nn.Module):
    """``forward(sample (B,T,Da), timestep, cond (B,To,Do)) -> (B,T,Da)``: noise, clean actions or velocity (``prediction_type``)."""

    def __init__(self, config: DPTConfig):
        super().__init__()
        self.config = c = config
        self._dummy_variable = nn.Parameter()
        self.input_emb = nn.Linear(c.input_dim, c.n_emb)
        self.pos_emb = nn.Parameter(torch.zeros(1, c.horizon, c.n_emb))
        self.drop = nn.Dropout(c.p_drop_emb)
        self.cond_obs_emb = nn.Linear(c.cond_dim, c.n_emb)
        self.cond_pos_emb = nn.Parameter(torch.zeros(1, c.n_cond_tokens, c.n_emb))
        self.encoder = nn.Sequential(nn.Linear(c.n_emb, 4 * c.n_emb), nn.Mish(), nn.Linear(4 * c.n_emb, c.n_emb))
        layer = nn.TransformerDecoderLayer(
            d_model=c.n_emb, nhead=c.n_head, dim_feedforward=c.ff_dim, dropout=c.p_drop_attn,
            activation="gelu", batch_first=True, norm_first=True,
        )
        self.decoder = nn.TransformerDecoder(layer, num_layers=c.n_layer)
        if c.causal_attn:
            causal = torch.tril(torch.ones(c.horizon, c.horizon, dtype=torch.bool))
            self.register_buffer("mask", _additive(causal))
            t, s = torch.meshgrid(torch.arange(c.horizon), torch.arange(c.n_cond_tokens), indexing="ij")
            # action token t sees the time token and observation tokens up to t (time is token 0)
            self.register_buffer("memory_mask", _additive(t >= (s - 1)))
        else:
            self.mask = None
            self.memory_mask = None
        self.ln_f = nn.LayerNorm(c.n_emb)
        self.head = nn.Linear(c.n_emb, c.output_dim)
        self.apply(_init_weights)
        nn.init.normal_(self.pos_emb, mean=0.0, std=0.02)
        nn.init.normal_(self.cond_pos_emb, mean=0.0, std=0.02)

    def time_embedding(self, timesteps: torch.Tensor) -> torch.Tensor:
        return sinusoidal_embedding(timesteps, self.config.n_emb)

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int, cond: torch.Tensor) -> torch.Tensor:
        timesteps = torch.as_tensor(timestep, device=sample.device)
        if timesteps.ndim == 0:
            timesteps = timesteps[None]
        timesteps = timesteps.expand(sample.shape[0])
        time_emb = self.time_embedding(timesteps).unsqueeze(1)
        cond_emb = torch.cat([time_emb, self.cond_obs_emb(cond)], dim=1)
        memory = self.encoder(self.drop(cond_emb + self.cond_pos_emb[:, : cond_emb.shape[1]]))
        x = self.drop(self.input_emb(sample) + self.pos_emb[:, : sample.shape[1]])
        x = self.decoder(tgt=x, memory=memory, tgt_mask=self.mask, memory_mask=self.memory_mask)
        return self.head(self.ln_f(x))


def _additive(allowed: torch.Tensor) -> torch.Tensor:
    return torch.zeros(allowed.shape).masked_fill(~allowed, float("-inf"))


def _init_weights(module: nn.Module) -> None:
    """Diffusion Policy's initialisation (normal(0, 0.02) linears, unit LayerNorms)."""
    if isinstance(module, nn.Linear):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.MultiheadAttention):
        for name in ("in_proj_weight", "q_proj_weight", "k_proj_weight", "v_proj_weight"):
            if getattr(module, name) is not None:
                nn.init.normal_(getattr(module, name), mean=0.0, std=0.02)
        for name in ("in_proj_bias", "bias_k", "bias_v"):
            if getattr(module, name) is not None:
                nn.init.zeros_(getattr(module, name))
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
