"""Cache schedules: exactly K unique (unit, step) positions on the B x T lattice.

Units are the residual branches of the decoder, ``b = 3 * layer + kind`` with kind
0 = self-attention (``layers.{i}.SA``), 1 = cross-attention (``CA``), 2 = feed-forward
(``FFN``). Steps are denoising iterations in loop order: step 0 is the first call of the
denoiser (the noisiest timestep). At a position in the schedule the branch is computed and its
residual cached; elsewhere the unit's last cached residual is reused (paper Eq. 1).

Budget semantics: every executed branch counts toward K, and caches are empty at the start of
each action query, so ``(b, 0)`` is in every valid schedule and K ranges over
``[B, B * T]``.

Example:
    >>> s = Schedule.uniform(n_layers=8, n_steps=100, refreshes_per_unit=8)
    >>> s.k, s.unit_counts()["layers.0.SA"]
    (192, 8)
    >>> Schedule.from_dict(s.to_dict()) == s
    True
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from evo_opt.policy.schedule_formats import MAX_LAYERS, MAX_STEPS, SOLVERS, ScheduleError, ScheduleFormats, unit_name, whole


def lattice_name(n_steps: int, solver: str | None) -> str:
    """E.g. ``100 steps`` (no solver named) or ``dpm++2m 8 steps``."""
    return f"{solver + ' ' if solver else ''}{n_steps} steps"


@dataclass(frozen=True)
class Schedule(ScheduleFormats):
    """An immutable, validated set of refresh positions (sorted tuple of ``(unit, step)``)."""

    positions: tuple[tuple[int, int], ...]
    n_layers: int = 8
    n_steps: int = 100
    solver: str | None = None  # the lattice's sampler, a name of SOLVERS (None: see solver_on)

    def __init__(self, positions, n_layers: int = 8, n_steps: int = 100, k: int | None = None, solver: str | None = None):
        n_layers, n_steps = whole(n_layers, "n_layers"), whole(n_steps, "n_steps")
        if not (1 <= n_layers <= MAX_LAYERS and 1 <= n_steps <= MAX_STEPS):
            raise ScheduleError(f"lattice must be 1x1 to {MAX_LAYERS}x{MAX_STEPS}, got n_layers={n_layers}, n_steps={n_steps}")
        if solver is not None and solver not in SOLVERS:
            raise ScheduleError(f"unknown solver {solver!r}: expected one of {', '.join(SOLVERS)}")
        pairs = [(whole(b, "unit"), whole(t, "step")) for b, t in positions]
        n_units = 3 * n_layers
        for b, t in pairs:
            if not 0 <= b < n_units:
                raise ScheduleError(f"unit {b} out of range [0, {n_units})")
            if not 0 <= t < n_steps:
                raise ScheduleError(f"step {t} of unit {unit_name(b)} out of range [0, {n_steps})")
        unique = sorted(set(pairs))
        if len(unique) != len(pairs):
            seen, dup = set(), None
            for p in pairs:
                if p in seen:
                    dup = p
                    break
                seen.add(p)
            raise ScheduleError(f"duplicate position {unit_name(dup[0])} step {dup[1]}")
        missing = sorted(set(range(n_units)) - {b for b, t in unique if t == 0})
        if missing:
            raise ScheduleError(
                f"step 0 missing for {len(missing)} unit(s), e.g. {unit_name(missing[0])}: "
                "caches are empty at each query, so every unit computes at step 0"
            )
        if k is not None and len(unique) != k:
            raise ScheduleError(f"schedule has K={len(unique)} positions, expected K={k}")
        object.__setattr__(self, "positions", tuple(unique))
        object.__setattr__(self, "n_layers", n_layers)
        object.__setattr__(self, "n_steps", n_steps)
        object.__setattr__(self, "solver", solver)

    # ---- views -------------------------------------------------------------------------
    @property
    def n_units(self) -> int:
        return 3 * self.n_layers

    @property
    def k(self) -> int:
        return len(self.positions)

    @property
    def mean_refreshes(self) -> float:
        """M = K / B."""
        return self.k / self.n_units

    def mask(self) -> np.ndarray:
        """Boolean ``(n_units, n_steps)`` lattice, True where the branch is computed."""
        grid = np.zeros((self.n_units, self.n_steps), dtype=bool)
        b, t = np.array(self.positions).T
        grid[b, t] = True
        return grid

    def steps_of(self, unit: int) -> list[int]:
        return [t for b, t in self.positions if b == unit]

    def unit_counts(self) -> dict[str, int]:
        counts = self.mask().sum(axis=1)
        return {unit_name(b): int(counts[b]) for b in range(self.n_units)}

    def signature(self) -> str:
        """Stable identity of the canonical form (lattice size and a named solver included)."""
        text = (f"{self.solver}:" if self.solver else "") + f"{self.n_layers}x{self.n_steps}:" + ";".join(f"{b},{t}" for b, t in self.positions)
        return hashlib.sha1(text.encode()).hexdigest()

    def items(self) -> list[int]:
        """Flat lattice indices ``unit * n_steps + step`` (the k-of-n view the samplers search)."""
        return [b * self.n_steps + t for b, t in self.positions]

    @classmethod
    def from_items(cls, items, n_layers: int = 8, n_steps: int = 100, k: int | None = None,
                   solver: str | None = None) -> "Schedule":
        return cls([divmod(int(i), n_steps) for i in items], n_layers, n_steps, k=k, solver=solver)

    @staticmethod
    def required_items(n_layers: int = 8, n_steps: int = 100) -> list[int]:
        """Step 0 of every unit: in every valid schedule."""
        return [b * n_steps for b in range(3 * n_layers)]

    def require_lattice(self, n_layers: int, n_steps: int) -> "Schedule":
        """Raise unless this schedule is for a policy of ``n_layers`` layers and ``n_steps`` steps."""
        if (self.n_layers, self.n_steps) != (n_layers, n_steps):
            raise ScheduleError(
                f"schedule lattice {self.n_layers} layers x {self.n_steps} steps does not match the policy "
                f"({n_layers} layers x {n_steps} steps)"
            )
        return self

    def solver_on(self, n_layers: int, n_steps: int) -> str | None:
        """The sampler this schedule runs with on a policy of ``n_layers`` layers sampling ``n_steps`` steps: None
        (the policy's own, on its own lattice) or a name of SOLVERS; DDIM where it names none on a shorter lattice.

            >>> Schedule.uniform(n_layers=1, n_steps=4, refreshes_per_unit=2).solver_on(1, 100)
            'ddim'
        """
        if self.n_layers != n_layers:
            raise ScheduleError(f"schedule lattice {self.n_layers} layers x {self.n_steps} steps does not match the policy "
                                f"({n_layers} layers)")
        if self.solver is not None or self.n_steps < n_steps:
            return self.solver or "ddim"
        if self.n_steps > n_steps:
            raise ScheduleError(f"schedule lattice {self.n_layers} layers x {self.n_steps} steps names no solver and "
                                f"has more steps than the policy samples ({n_steps}): say its solver (one of {', '.join(SOLVERS)})")
        return None

    def lattice_name(self, policy_steps: int | None = None) -> str:
        """E.g. ``100 steps`` (the policy's own sampler) or ``dpm++2m 8 steps``; given the steps the policy samples, the
        solver it runs with there (``ddim 4 steps``)."""
        return lattice_name(self.n_steps, self.solver if policy_steps is None else self.solver_on(self.n_layers, policy_steps))

    def is_full(self) -> bool:
        return self.k == self.n_units * self.n_steps

    # ---- constructors ------------------------------------------------------------------
    @classmethod
    def full(cls, n_layers: int = 8, n_steps: int = 100, solver: str | None = None) -> "Schedule":
        return cls([(b, t) for b in range(3 * n_layers) for t in range(n_steps)], n_layers, n_steps, solver=solver)

    @classmethod
    def uniform(cls, n_layers: int = 8, n_steps: int = 100, refreshes_per_unit: int = 8,
                solver: str | None = None) -> "Schedule":
        """Every unit refreshes together every ``n_steps / M`` steps (EfficientVLA-style)."""
        if not 1 <= refreshes_per_unit <= n_steps:
            raise ScheduleError(f"refreshes_per_unit must be in [1, {n_steps}], got {refreshes_per_unit}")
        steps = sorted({int(s) for s in np.floor(np.arange(refreshes_per_unit) * n_steps / refreshes_per_unit)})
        return cls.together(steps, n_layers, n_steps, solver)

    @classmethod
    def together(cls, steps, n_layers: int = 8, n_steps: int = 100, solver: str | None = None) -> "Schedule":
        """Every unit refreshes at the same ``steps`` (step 0 is added if missing)."""
        return cls([(b, int(t)) for b in range(3 * n_layers) for t in sorted({0, *steps})], n_layers, n_steps,
                   solver=solver)

    @classmethod
    def random(cls, k: int, rng: np.random.Generator, n_layers: int = 8, n_steps: int = 100,
               solver: str | None = None) -> "Schedule":
        """Step 0 of every unit plus ``k - B`` positions drawn uniformly from the rest."""
        n_units = 3 * n_layers
        if not n_units <= k <= n_units * n_steps:
            raise ScheduleError(f"K={k} outside its valid range [{n_units}, {n_units * n_steps}]")
        free = np.array([(b, t) for b in range(n_units) for t in range(1, n_steps)])
        chosen = free[rng.choice(len(free), size=k - n_units, replace=False)]
        return cls([(b, 0) for b in range(n_units)] + [tuple(p) for p in chosen], n_layers, n_steps, solver=solver)

    def cut_to(self, k: int, weights=None) -> "Schedule":
        """This schedule with ``k`` of its positions (step 0 of every unit kept): the next rung of a
        budget ladder, seeded from the schedule accepted on the rung above.

        Without ``weights`` each unit keeps its share of the positions beyond step 0 (largest
        remainder), evenly spread over its own steps, so the schedule's density profile is kept;
        with ``weights`` (a lattice-shaped redundancy prior) the least informative positions go.

            >>> s = Schedule.together([0, 10, 20, 30, 40, 50], n_layers=1, n_steps=60)
            >>> s.cut_to(9).steps_of(0), s.cut_to(9).k
            ([0, 20, 40], 9)
        """
        B = self.n_units
        if not B <= k <= self.k:
            raise ScheduleError(f"cannot cut a K={self.k} schedule to K={k}: K must be in [{B}, {self.k}]")
        later = [[t for t in self.steps_of(b) if t > 0] for b in range(B)]
        if weights is not None:
            w = np.asarray(weights, dtype=float).reshape(B, self.n_steps)
            ranked = sorted(((w[b, t], b, t) for b in range(B) for t in later[b]), reverse=True)
            kept = [(b, t) for _, b, t in ranked[: k - B]]
        else:
            share = np.array([len(steps) for steps in later], dtype=float) * (k - B) / max(self.k - B, 1)
            keep = np.floor(share).astype(int)
            for b in sorted(range(B), key=lambda b: (keep[b] - share[b], b))[: k - B - int(keep.sum())]:
                keep[b] += 1
            kept = [(b, later[b][(2 * i + 1) * len(later[b]) // (2 * n)]) for b, n in enumerate(keep) for i in range(n)]
        return Schedule([(b, 0) for b in range(B)] + kept, self.n_layers, self.n_steps, k=k, solver=self.solver)

    def random_subset(self, k: int, rng: np.random.Generator) -> "Schedule":
        """``k`` of this schedule's positions: step 0 of every unit plus a uniform draw of the rest."""
        if not self.n_units <= k <= self.k:
            raise ScheduleError(f"cannot cut a K={self.k} schedule to K={k}: K must be in [{self.n_units}, {self.k}]")
        later = [p for p in self.positions if p[1] > 0]
        kept = [later[i] for i in rng.choice(len(later), size=k - self.n_units, replace=False)]
        return Schedule([(b, 0) for b in range(self.n_units)] + kept, self.n_layers, self.n_steps, k=k, solver=self.solver)


