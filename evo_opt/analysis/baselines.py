"""Baseline cache schedules under the same budget, as first-class schedule generators.

* ``efficientvla`` — every unit refreshes together at a fixed interval (M refreshes each).
* ``bac`` — Block-wise Adaptive Caching: per unit, M refresh steps chosen by dynamic
  programming over that unit's step-similarity matrix (split 0..T-1 into M contiguous segments
  maximising the similarity of every step to its segment's first step, where the cache is
  refreshed), plus the "bubbling union" repair: for the ``bubble_units`` most volatile units
  (lowest mean similarity), the FFN downstream in the same layer also refreshes at their steps.
  Its effective K therefore exceeds M·B.
* ``ddim_steps_matching`` — the number of DDIM steps (``DiffusionPolicy.with_ddim``) whose
  uncached cost matches a schedule's FLOPs, for the "fewer denoising steps" comparison.

Example:
    >>> import numpy as np
    >>> sim = np.ones((10, 10)); sim[:, 5:] = 0.0; sim[5:, 5:] = 1.0   # two regimes: 0..4 and 5..9
    >>> bac_segments(sim, 2)
    [0, 5]
"""

from __future__ import annotations

import numpy as np

from evo_opt.policy.flops import reference_flops, schedule_flops
from evo_opt.policy.schedule import Schedule


def efficientvla(n_layers: int, n_steps: int, refreshes_per_unit: int) -> Schedule:
    return Schedule.uniform(n_layers, n_steps, refreshes_per_unit)


def bac_segments(similarity: np.ndarray, m: int) -> list[int]:
    """Starts of the ``m`` contiguous segments of 0..T-1 maximising sum_t similarity[start(t), t]."""
    T = similarity.shape[0]
    if not 1 <= m <= T:
        raise ValueError(f"m={m} must be in [1, {T}]")
    # gain[s, e] = sum of similarity[s, s:e]: the value of one segment [s, e) refreshed at s
    cum = np.concatenate([np.zeros((T, 1)), np.cumsum(similarity, axis=1)], axis=1)
    gain = cum - cum[np.arange(T), np.arange(T)][:, None]
    best = np.full((m + 1, T + 1), -np.inf)
    arg = np.zeros((m + 1, T + 1), dtype=int)
    best[0, 0] = 0.0
    for j in range(1, m + 1):
        for e in range(j, T + 1):
            starts = np.arange(j - 1, e)
            values = best[j - 1, starts] + gain[starts, e]
            i = int(np.argmax(values))
            best[j, e], arg[j, e] = values[i], starts[i]
    cuts, e = [], T
    for j in range(m, 0, -1):
        e = arg[j, e]
        cuts.append(int(e))
    return sorted(cuts)


def bac(similarity: np.ndarray, refreshes_per_unit: int, bubble_units: int = 0) -> Schedule:
    """``similarity (B, T, T)`` per unit (e.g. 1 - pairwise cosine dissimilarity, query-averaged)."""
    B, T, _ = similarity.shape
    steps = {b: bac_segments(similarity[b], refreshes_per_unit) for b in range(B)}
    volatile = np.argsort([similarity[b].mean() for b in range(B)])[:bubble_units]
    positions = {(b, t) for b, ts in steps.items() for t in ts}
    for b in volatile:
        ffn = 3 * (int(b) // 3) + 2
        positions |= {(ffn, t) for t in steps[int(b)]}
    return Schedule(sorted(positions), n_layers=B // 3, n_steps=T)


def ddim_steps_matching(policy_cfg, schedule: Schedule) -> int:
    """DDIM steps whose uncached FLOPs are closest to ``schedule``'s (the matched "fewer steps" peer)."""
    from dataclasses import replace


    target = schedule_flops(policy_cfg, schedule)
    per_step = reference_flops(replace(policy_cfg, num_inference_steps=1))
    return max(1, round(target / per_step))


def unit_similarity(activations: np.ndarray) -> np.ndarray:
    """``activations (R, B, T, F) -> (B, T, T)`` cosine similarity of a unit's steps, query-averaged."""
    # imported here: baselines loads without torch, so the commands importing it start fast
    from evo_opt.search.redundancy import pairwise

    return 1.0 - pairwise(activations, "cosine").mean(0)
