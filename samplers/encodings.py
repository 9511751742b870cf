"""Encodings that let any Optuna sampler (Random, TPE, NSGA-II, ...) search k-of-n subsets.

Both decode *every* point of their search space to exactly ``k`` unique items (``required``
included), so stock samplers need no constraint handling:

* ``PriorityEncoding`` — one float in [0, 1] per free item; the ``k - |required|`` highest win.
  Expressive (any subset is reachable by any sampler) but one parameter per free item.
* ``IndexEncoding`` — one integer per free slot, naming a free item; collisions move to the next
  unused item (cyclically). ``k - |required|`` parameters only, much cheaper to store.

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


ENCODINGS = {"priority": PriorityEncoding, "index": IndexEncoding}
