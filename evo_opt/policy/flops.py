"""Analytic FLOPs of one action query, uncached and under a cache schedule.

Counted as ``torch.utils.flop_counter.FlopCounterMode`` counts: 2 FLOPs per multiply-add of
every matrix product (linear layers, the two products of attention and, in a hybrid image policy's
encoder, the convolutions); element-wise work
(norms, softmax, activations, the DDPM update) is not counted. The test suite checks these
formulas against FlopCounterMode on both the reference path and the cached path.

Example:
    >>> from evo_opt.policy.diffusion import PolicyConfig
    >>> from evo_opt.policy.schedule import Schedule
    >>> cfg = PolicyConfig(obs_dim=18, action_dim=2)
    >>> round(reference_flops(cfg) / 1e9, 1), round(schedule_flops(cfg, Schedule.full()) / 1e9, 1)
    (24.7, 23.7)
"""

from __future__ import annotations

from dataclasses import dataclass

from evo_opt.policy.schedule import Schedule


@dataclass(frozen=True)
class UnitFlops:
    """FLOPs of one branch evaluation at batch ``batch``."""

    sa: int
    ca: int  # cached path: query, attention and output only (memory keys/values are per query)
    ffn: int

    def of(self, unit: int) -> int:
        return (self.sa, self.ca, self.ffn)[unit % 3]


def unit_flops(cfg, batch: int = 1) -> UnitFlops:
    m = cfg.model
    T, E, S = m.horizon, m.n_emb, m.n_cond_tokens
    sa = 2 * batch * T * E * 3 * E + 4 * batch * T * T * E + 2 * batch * T * E * E
    ca = 2 * batch * T * E * E + 4 * batch * T * S * E + 2 * batch * T * E * E
    ffn = 2 * 2 * batch * T * E * m.ff_dim
    return UnitFlops(sa, ca, ffn)


def _obs_memory(cfg, batch: int) -> int:
    """Observation tokens through ``cond_obs_emb`` and the MLP cond encoder."""
    m = cfg.model
    tokens = m.n_obs_steps
    return 2 * batch * tokens * m.cond_dim * m.n_emb + 2 * 2 * batch * tokens * m.n_emb * 4 * m.n_emb


def _io_per_step(cfg, batch: int) -> int:
    """Action-token embedding and output head."""
    m = cfg.model
    return 2 * batch * m.horizon * m.input_dim * m.n_emb + 2 * batch * m.horizon * m.n_emb * m.output_dim


def _conv(in_channels: int, out_channels: int, kernel: int, side: tuple[int, int]) -> int:
    """A bias-free-or-not convolution onto a ``side`` output map (the bias is element-wise work)."""
    return 2 * in_channels * out_channels * kernel * kernel * side[0] * side[1]


def _half(side: tuple[int, int]) -> tuple[int, int]:
    return tuple((n - 1) // 2 + 1 for n in side)


def _visual_core(channels: int, side: tuple[int, int], feature_dim: int = 64, num_kp: int = 32) -> int:
    """One image through the hybrid encoder's ResNet-18 trunk (GroupNorm), spatial softmax and linear."""
    side = _half(side)
    flops = _conv(channels, 64, 7, side)
    side, width = _half(side), 64  # the max pool
    for i, out in enumerate((64, 128, 256, 512)):
        if i:
            side = _half(side)
        flops += _conv(width, out, 3, side) + 3 * _conv(out, out, 3, side)  # two basic blocks
        flops += _conv(width, out, 1, side) if width != out else 0  # the first block's downsample
        width = out
    return flops + _conv(512, num_kp, 1, side) + 2 * 2 * num_kp * feature_dim


def encoder_flops(cfg, batch: int = 1) -> int:
    """The hybrid image policy's observation encoder, once per query: every image of every observation step
    (0 for a low-dim policy). It is never cached."""
    if cfg.obs_shapes is None:
        return 0
    images = [shape for shape in cfg.obs_shapes.values() if len(shape) == 3]
    return batch * cfg.n_obs_steps * sum(_visual_core(c, tuple(cfg.crop_shape or (h, w))) for c, h, w in images)


def reference_flops(cfg, batch: int = 1) -> int:
    """Uncached Diffusion Policy loop: the whole transformer at every step (and a hybrid's encoder once)."""
    m = cfg.model
    u = unit_flops(cfg, batch)
    kv = 2 * batch * m.n_cond_tokens * m.n_emb * 2 * m.n_emb
    obs_emb = 2 * batch * m.n_obs_steps * m.cond_dim * m.n_emb
    encoder = 2 * 2 * batch * m.n_cond_tokens * m.n_emb * 4 * m.n_emb
    per_step = m.n_layer * (u.sa + u.ca + kv + u.ffn) + obs_emb + encoder + _io_per_step(cfg, batch)
    return cfg.num_inference_steps * per_step + encoder_flops(cfg, batch)


def _layers_with_cross_attention(schedule: Schedule) -> int:
    """Layers whose CA unit runs at least once: only they need the memory's keys/values."""
    return int(schedule.mask()[1::3].any(axis=1).sum())


def schedule_flops(cfg, schedule: Schedule, batch: int = 1) -> int:
    """Cached loop: executed branches, plus per-query observation memory and its keys/values (and a hybrid's
    encoder)."""
    m = cfg.model
    u = unit_flops(cfg, batch)
    counts = schedule.mask().sum(axis=1)
    branches = sum(int(n) * u.of(b) for b, n in enumerate(counts))
    ca_layers = _layers_with_cross_attention(schedule)
    obs_kv = ca_layers * 2 * batch * m.n_obs_steps * m.n_emb * 2 * m.n_emb
    return (branches + _obs_memory(cfg, batch) + obs_kv + schedule.n_steps * _io_per_step(cfg, batch)
            + encoder_flops(cfg, batch))


def schedule_setup_flops(cfg, schedule: Schedule) -> int:
    """One-off work when a schedule is attached: time-token memory and keys/values for all steps."""
    m = cfg.model
    ca_layers = _layers_with_cross_attention(schedule)
    steps = schedule.n_steps
    encoder = 2 * 2 * steps * m.n_emb * 4 * m.n_emb
    return encoder + ca_layers * 2 * steps * m.n_emb * 2 * m.n_emb


def flops_report(cfg, schedule: Schedule, batch: int = 1) -> dict:
    """GFLOPs per action query for the uncached policy and for ``schedule``."""
    full = reference_flops(cfg, batch)
    cached = schedule_flops(cfg, schedule, batch)
    return {
        "k": schedule.k,
        "mean_refreshes": schedule.mean_refreshes,
        "gflops_uncached": full / 1e9,
        "gflops_cached": cached / 1e9,
        "flops_ratio": full / cached,
    }
