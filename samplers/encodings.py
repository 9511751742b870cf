"""Encodings that let any Optuna sampler (Random, TPE, NSGA-II, ...) search k-of-n subsets.

Both decode *every* point of their search space to exactly ``k`` unique items (``required``
included), so stock samplers need no constraint handling:

* ``PriorityEncoding`` — one float in [0, 1] per free item; the ``k - |required|`` highest win.
  Expressive (any subset is reachable by any sampler) but one parameter per free item.
* ``IndexEncoding`` — one integer per free slot, naming a free item; collisions move to the next
  unused item (cyclically). ``k - |required|`` parameters only, much cheaper to store.

On a cache lattice (items ``unit * n_steps + step``, step 0 of every unit required, ``k = units * m``) three
encodings search where the structure is, the steps rather than single positions:

* ``StepSetEncoding`` — one shared step set: ``m - 1`` integers naming steps (collisions as in the index
  encoding); every unit refreshes at step 0 and those.
* ``StepWarpEncoding`` — the shared step set as the quantiles of a monotone warp of ``[0, 1]`` with two
  parameters (``warp_steps``), for continuous samplers (CMA-ES, TPE); ``a = b = 1`` is the uniform schedule.
* ``UnitWarpEncoding`` — the warp plus one integer deviation per unit from ``m`` refreshes, balanced to the
  same ``k``: units that can refresh less pay for those that need more, all on the same warp.

Example:
    >>> import optuna
    >>> enc = IndexEncoding(n_items=30, k=6, required=[0, 1])
    >>> study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    >>> items = enc.suggest(study.ask())
    >>> len(items), items[:2]
    (6, [0, 1])
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import optuna


class _Encoding:
    def __init__(self, n_items: int, k: int, required: Sequence[int] = ()):
        self.required = np.unique(np.asarray(required, dtype=int))
        self.free = np.setdiff1d(np.arange(n_items), self.required)
        self.need = k - len(self.required)
        if not 0 <= self.need <= len(self.free):
            raise ValueError(f"cannot choose k={k} of {n_items} items with {len(self.required)} required")
        self.n_items, self.k = n_items, k

    def _items(self, chosen_free: np.ndarray) -> list[int]:
        return sorted(int(i) for i in np.concatenate([self.required, self.free[chosen_free]]))


class PriorityEncoding(_Encoding):
    name = "priority"

    def suggest(self, trial: optuna.Trial) -> list[int]:
        scores = np.array([trial.suggest_float(f"p{i}", 0.0, 1.0) for i in range(len(self.free))])
        return self.decode(scores)

    def decode(self, scores: np.ndarray) -> list[int]:
        order = np.lexsort((np.arange(len(scores)), -scores))  # highest first, ties by index
        return self._items(order[: self.need])

    @property
    def n_params(self) -> int:
        return len(self.free)


class IndexEncoding(_Encoding):
    name = "index"

    def suggest(self, trial: optuna.Trial) -> list[int]:
        slots = [trial.suggest_int(f"slot{j}", 0, len(self.free) - 1) for j in range(self.need)]
        return self.decode(slots)

    def decode(self, slots: Sequence[int]) -> list[int]:
        taken = np.zeros(len(self.free), dtype=bool)
        for s in slots:
            s = int(s)
            while taken[s]:
                s = (s + 1) % len(self.free)
            taken[s] = True
        return self._items(np.flatnonzero(taken))

    @property
    def n_params(self) -> int:
        return self.need


def warp_steps(a: float, b: float, m: int, n_steps: int) -> list[int]:
    """``m`` distinct steps of ``0 .. n_steps - 1``, step 0 first, at ``floor(n_steps * F(i / m))`` for the
    Kumaraswamy CDF ``F(u) = 1 - (1 - u^a)^b`` (monotone, ``F(0) = 0``, ``F(1) = 1``), steps that coincide moved
    to the next free one; ``a = b = 1`` gives the uniform schedule's steps, ``a > 1`` crowds them into the early
    (noisiest) steps, ``b > 1`` into the late ones.

        >>> warp_steps(1, 1, 4, 100), warp_steps(2, 1, 4, 100)
        ([0, 25, 50, 75], [0, 6, 25, 56])
    """
    u = np.arange(m) / m
    raw = np.floor(n_steps * (1 - (1 - u ** a) ** b) + 1e-9).astype(int)
    steps: list[int] = []
    for i, t in enumerate(raw):
        low = steps[-1] + 1 if steps else 0
        steps.append(int(min(max(t, low), n_steps - (m - i))))
    return steps


class _StepEncoding:
    """A lattice of ``units x n_steps`` items read from ``required`` (step 0 of every unit), ``k = units * m``."""

    WARP_RANGE = (0.25, 4.0)  # each warp parameter, log-uniform: from a quarter to four times the uniform's density

    def __init__(self, n_items: int, k: int, required: Sequence[int] = ()):
        required = np.unique(np.asarray(required, dtype=int))
        self.n_units = len(required)
        if not self.n_units or n_items % self.n_units:
            raise ValueError(f"{self.name} encoding: expected step 0 of every unit required, got {self.n_units} of {n_items} items")
        self.n_steps = n_items // self.n_units
        if not np.array_equal(required, np.arange(self.n_units) * self.n_steps):
            raise ValueError(f"{self.name} encoding: the required items must be step 0 of every unit")
        if k % self.n_units or not 1 <= k // self.n_units <= self.n_steps:
            raise ValueError(f"{self.name} encoding: k={k} must be {self.n_units} units x m refreshes, m in [1, {self.n_steps}]")
        self.n_items, self.k, self.m = n_items, k, k // self.n_units

    def _items(self, steps_per_unit) -> list[int]:
        return sorted(int(u * self.n_steps + t) for u, steps in enumerate(steps_per_unit) for t in steps)

    def _suggest_warp(self, trial: optuna.Trial) -> tuple[float, float]:
        return tuple(trial.suggest_float(name, *self.WARP_RANGE, log=True) for name in ("warp_a", "warp_b"))


class StepSetEncoding(_StepEncoding):
    name = "steps"

    def suggest(self, trial: optuna.Trial) -> list[int]:
        return self.decode([trial.suggest_int(f"step{j}", 1, self.n_steps - 1) for j in range(self.m - 1)])

    def decode(self, steps: Sequence[int]) -> list[int]:
        # one unit's k-of-n choice of its m steps, step 0 required: the index encoding's, over steps 1 .. n_steps - 1
        shared = IndexEncoding(self.n_steps, self.m, required=[0]).decode([int(t) - 1 for t in steps])
        return self._items([shared] * self.n_units)

    @property
    def n_params(self) -> int:
        return self.m - 1


class StepWarpEncoding(_StepEncoding):
    name = "warp"

    def suggest(self, trial: optuna.Trial) -> list[int]:
        return self.decode(*self._suggest_warp(trial))

    def decode(self, a: float, b: float) -> list[int]:
        return self._items([warp_steps(a, b, self.m, self.n_steps)] * self.n_units)

    n_params = 2


class UnitWarpEncoding(_StepEncoding):
    name = "unit_warp"

    @property
    def max_deviation(self) -> int:
        """Each unit's refreshes within ``m +- max_deviation`` (half of m, at least one)."""
        return max(1, self.m // 2)

    def suggest(self, trial: optuna.Trial) -> list[int]:
        a, b = self._suggest_warp(trial)
        d = self.max_deviation
        return self.decode(a, b, [trial.suggest_int(f"dev{u}", -d, d) for u in range(self.n_units)])

    def decode(self, a: float, b: float, deviations: Sequence[int]) -> list[int]:
        return self._items([warp_steps(a, b, int(c), self.n_steps) for c in self.counts(deviations)])

    def counts(self, deviations: Sequence[int]) -> np.ndarray:
        """Refreshes per unit: ``m + deviation`` within ``[1, n_steps]``, balanced to sum ``k`` by taking one from the
        unit with the most (adding one to the unit with the fewest), ties by unit index."""
        counts = np.clip(self.m + np.asarray(deviations, dtype=int), 1, self.n_steps)
        while counts.sum() > self.k:
            counts[np.argmax(counts)] -= 1
        while counts.sum() < self.k:
            counts[np.argmin(counts)] += 1
        return counts

    @property
    def n_params(self) -> int:
        return 2 + self.n_units


ENCODINGS = {e.name: e for e in (PriorityEncoding, IndexEncoding, StepSetEncoding, StepWarpEncoding, UnitWarpEncoding)}
