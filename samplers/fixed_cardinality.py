"""A genetic sampler over subsets of exactly ``k`` of ``n_items`` (pure Optuna + numpy).

The sampler draws each trial's candidate in ``before_trial`` and records it in the study's storage, on the trial,
as the user attribute ``items_attr`` (the sorted chosen item indices) and its origin as ``origin_attr``, as Optuna's
GA samplers record a trial's generation: the objective reads it from ``trial.user_attrs``, and every worker sharing
the storage sees it at once.
No Optuna params are used: thousands of params per trial are slow to store. An enqueued trial that
carries ``items_attr`` is taken as the candidate, repaired to the constraints (seeds). Generations
and parent populations live in storage (``BaseGASampler``), so many workers and resumed runs share them.

Operators (EVO): tournament selection on fitness, set crossover (positions both parents share
are kept, the rest drawn from either parent), mutation that resamples a position from the whole
lattice with probability ``mutation_prob``, repair to exactly the required counts, elitism (the
``n_elites`` best trials so far stay in every parent population), and no candidate proposed twice
in a study (where an operator's draws are all seen, a random individual). The initial population mixes *guided* individuals drawn with
``p ∝ (prior_eps + prior)^prior_gamma`` and uniformly random ones (``random_fraction``).

``required`` items are in every candidate (e.g. step 0 of every cache unit). ``groups`` (a group id
per item) with ``group_quota`` (items per group, required ones included) makes the block-wise
variant: every group keeps exactly its quota.

Step-aligned operators, for items laid out as a lattice (``n_steps`` columns: item = row x n_steps + step,
as cache units x denoising steps): with probability ``aligned_rate`` a child is made by them instead of
the position-level ones: *column crossover* (whole step columns from either parent while they fit K),
then one *column shift* (the units refreshing at one step refresh at another, where none of them did)
or *group shift* (the same for a random group of them). A fraction ``aligned_fraction`` of generation 0
is *structured*: every row at the same steps, drawn from the prior's per-step profile (its sum over
rows), the rows left over by K at one more shared step. All of them keep exactly K unique positions.

Example:
    >>> import optuna
    >>> sampler = FixedCardinalityGASampler(n_items=20, k=5, required=[0], population_size=4, n_elites=2, seed=0)
    >>> study = optuna.create_study(direction="maximize", sampler=sampler)
    >>> study.optimize(lambda t: float(sum(t.user_attrs[sampler.items_attr])), n_trials=12)
    >>> key = sampler.items_attr
    >>> key, all(len(t.user_attrs[key]) == 5 and 0 in t.user_attrs[key] for t in study.trials)
    ('FixedCardinalityGASampler:items', True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import optuna
from optuna.samplers import BaseGASampler, RandomSampler
from optuna.trial import FrozenTrial, TrialState

class FixedCardinalityGASampler(BaseGASampler):
    def __init__(
        self,
        *,
        n_items: int,
        k: int,
        required: Sequence[int] = (),
        groups: Sequence[int] | None = None,
        group_quota: dict[int, int] | None = None,
        population_size: int = 30,
        n_elites: int = 10,
        tournament_size: int = 3,
        crossover_prob: float = 0.8,
        mutation_prob: float = 0.1,
        random_fraction: float = 0.3,
        prior: Sequence[float] | None = None,
        prior_eps: float = 0.005,
        prior_gamma: float = 1.0,
        n_steps: int | None = None,
        aligned_rate: float = 0.0,
        aligned_fraction: float = 0.0,
        max_retries: int = 200,
        items_attr: str = "FixedCardinalityGASampler:items",
        origin_attr: str = "FixedCardinalityGASampler:origin",
        seed: int | None = None,
    ):
        super().__init__(population_size=population_size)
        required = np.unique(np.asarray(required, dtype=int))
        if n_items < 1 or not 0 < k <= n_items:
            raise ValueError(f"need 0 < k <= n_items, got k={k}, n_items={n_items}")
        if required.size and (required.min() < 0 or required.max() >= n_items):
            raise ValueError("required items must lie in [0, n_items)")
        if groups is None:
            groups, group_quota = np.zeros(n_items, dtype=int), {0: k}
        groups = np.asarray(groups, dtype=int)
        if groups.shape != (n_items,) or group_quota is None:
            raise ValueError("groups needs one group id per item and a group_quota")
        if sum(group_quota.values()) != k:
            raise ValueError(f"group quotas sum to {sum(group_quota.values())}, expected k={k}")
        self._free, self._need = {}, {}
        for g, quota in sorted(group_quota.items()):
            members = np.flatnonzero(groups == g)
            n_req = np.isin(members, required).sum()
            self._free[g] = np.setdiff1d(members, required)
            self._need[g] = quota - n_req
            if not 0 <= self._need[g] <= len(self._free[g]):
                raise ValueError(f"group {g}: quota {quota} impossible with {len(members)} items, {n_req} required")
        if not 1 <= n_elites <= population_size or tournament_size < 1:
            raise ValueError(f"population_size={population_size}, n_elites={n_elites}, tournament_size={tournament_size}: "
                             "need 1 <= n_elites <= population_size and tournament_size >= 1")
        for name, p in (("crossover_prob", crossover_prob), ("mutation_prob", mutation_prob), ("random_fraction", random_fraction),
                        ("aligned_rate", aligned_rate), ("aligned_fraction", aligned_fraction)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {p}")
        if (aligned_rate or aligned_fraction) and (n_steps is None or n_items % n_steps or len(self._free) > 1):
            raise ValueError("step-aligned operators need n_steps dividing n_items, and no groups")
        if aligned_fraction + random_fraction > 1.0:
            raise ValueError(f"aligned_fraction + random_fraction must be at most 1, got {aligned_fraction + random_fraction}")
        self.n_steps, self.aligned_rate, self.aligned_fraction = n_steps, aligned_rate, aligned_fraction
        self.n_items, self.k, self.required = n_items, k, required
        self.n_elites, self.tournament_size = n_elites, tournament_size
        self.crossover_prob, self.mutation_prob, self.random_fraction = crossover_prob, mutation_prob, random_fraction
        self.max_retries, self._seed = max_retries, seed
        self.items_attr, self.origin_attr = items_attr, origin_attr
        if prior is not None:
            prior = np.asarray(prior, dtype=float)
            if prior.shape != (n_items,) or not np.all(np.isfinite(prior)) or prior.min() < 0:
                raise ValueError(f"prior must be {n_items} finite non-negative weights")
            prior = (prior_eps + prior) ** prior_gamma
        self.prior = prior
        self._fallback = RandomSampler(seed=seed)

    # ---- Optuna sampler interface ------------------------------------------------------
    def infer_relative_search_space(self, study, trial):
        return {}

    def sample_relative(self, study, trial, search_space):
        return {}

    def sample_independent(self, study, trial, param_name, param_distribution):
        return self._fallback.sample_independent(study, trial, param_name, param_distribution)

    def before_trial(self, study: optuna.Study, trial: FrozenTrial) -> None:
        generation = self.get_trial_generation(study, trial)  # tags enqueued trials too
        rng = self._rng(trial)
        if self.items_attr in trial.user_attrs:  # enqueued: the origin is the enqueuer's
            items, origin = self.repair(np.asarray(trial.user_attrs[self.items_attr], dtype=int), rng), None
        else:
            seen = self._seen(study, trial)
            # an operator's own space can be all seen (3 structured individuals on a 4-step lattice at M = 2), the
            # search space not: then a random individual
            for attempt in range(2 * self.max_retries):
                if attempt < self.max_retries:
                    items, origin = self._propose(study, generation, trial, rng)
                else:
                    items, origin = self.random_individual(rng), "random"
                if tuple(items) not in seen:
                    break
            else:
                raise RuntimeError(f"no unseen candidate after {2 * self.max_retries} tries; the search space may be exhausted")
        # in the storage, for every worker and a resumed run, and on the frozen trial the live trial reads its attributes from
        for key, value in ((self.items_attr, items.tolist()), (self.origin_attr, origin)):
            if value is not None:
                study._storage.set_trial_user_attr(trial._trial_id, key, value)
                trial.set_user_attr(key, value)

    def select_parent(self, study: optuna.Study, generation: int) -> list[FrozenTrial]:
        """Elites of everything so far, then the best of the newest generation."""
        previous = self.get_parent_population(study, generation - 1)
        newest = self.get_population(study, generation - 1)
        pool = {t.number: t for t in previous + newest if t.state == TrialState.COMPLETE}
        ranked = self._rank(study, list(pool.values()))
        elites = ranked[: self.n_elites]
        elite_numbers = {t.number for t in elites}
        rest = [t for t in self._rank(study, newest) if t.number not in elite_numbers]
        return (elites + rest)[: self.population_size]

    # ---- operators ---------------------------------------------------------------------
    def random_individual(self, rng: np.random.Generator, guided: bool = False) -> np.ndarray:
        parts = [self.required]
        for g, free in self._free.items():
            p = None
            if guided and self.prior is not None:
                p = self.prior[free] / self.prior[free].sum()
            parts.append(rng.choice(free, size=self._need[g], replace=False, p=p))
        return np.sort(np.concatenate(parts).astype(int))

    def crossover(self, a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Keep the positions both parents share; draw the rest from either parent."""
        parts = [self.required]
        for g, free in self._free.items():
            ga, gb = np.intersect1d(a, free), np.intersect1d(b, free)
            common = np.intersect1d(ga, gb)
            either = np.setxor1d(ga, gb)
            n = self._need[g] - len(common)
            parts += [common, rng.choice(either, size=min(n, len(either)), replace=False)]
        return self.repair(np.concatenate(parts).astype(int), rng)

    def mutate(self, items: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Each free position moves, with probability mutation_prob, to a random unused one of its group."""
        parts = [self.required]
        for g, free in self._free.items():
            mine = np.intersect1d(items, free)
            move = rng.random(len(mine)) < self.mutation_prob
            unused = np.setdiff1d(free, mine)
            n_move = min(int(move.sum()), len(unused))
            parts += [mine[~move], rng.choice(unused, size=n_move, replace=False), mine[move][n_move:]]
        return self.repair(np.concatenate(parts).astype(int), rng)

    def repair(self, items: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Exactly the required items plus each group's quota of unique free items."""
        items = np.unique(items[(items >= 0) & (items < self.n_items)])
        parts = [self.required]
        for g, free in self._free.items():
            mine = np.intersect1d(items, free)
            need = self._need[g]
            if len(mine) > need:
                mine = rng.choice(mine, size=need, replace=False)
            elif len(mine) < need:
                mine = np.concatenate([mine, rng.choice(np.setdiff1d(free, mine), size=need - len(mine), replace=False)])
            parts.append(mine)
        return np.sort(np.concatenate(parts).astype(int))

    # ---- step-aligned operators (items on a rows x n_steps lattice) ---------------------
    def structured_individual(self, rng: np.random.Generator) -> np.ndarray:
        """Every row at the same free steps, drawn by the prior's per-step profile; the rows K leaves over at one
        more shared step."""
        mask = self._mask(self.required)
        rows, free = mask.shape[0], self._need[0]
        open_steps = np.flatnonzero(~mask.any(axis=0))  # steps no required item takes
        profile = np.ones(self.n_steps) if self.prior is None else self.prior.reshape(rows, -1).sum(axis=0)
        p = profile[open_steps] / profile[open_steps].sum()
        shared, extra = divmod(free, rows)
        steps = rng.choice(open_steps, size=min(shared + (extra > 0), len(open_steps)), replace=False, p=p)
        mask[:, steps[:shared]] = True
        if extra:
            mask[rng.choice(rows, size=extra, replace=False), steps[shared]] = True
        return self.repair(self._flat(mask), rng)

    def column_crossover(self, a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Whole step columns of either parent, in random order, while they fit K; the rest repaired."""
        child, budget = self._mask(self.required), self._need[0]
        columns = [(s, col) for m in (self._mask(a), self._mask(b)) for s, col in enumerate(m.T) if (col & ~child[:, s]).any()]
        for i in rng.permutation(len(columns)):
            s, col = columns[i]
            new = col & ~child[:, s]
            if new.sum() <= budget:
                child[:, s] |= col
                budget -= int(new.sum())
        return self.repair(self._flat(child), rng)

    def shift_step(self, items: np.ndarray, rng: np.random.Generator, whole_column: bool = True) -> np.ndarray:
        """The rows refreshing at one step (all of them, or a random group of them) refresh at another step instead,
        where none of them did; required items stay."""
        mask, fixed = self._mask(items), self._mask(self.required)
        movable = mask & ~fixed
        steps = np.flatnonzero(movable.any(axis=0))
        if not len(steps):
            return items
        s = rng.choice(steps)
        rows = np.flatnonzero(movable[:, s])
        if not whole_column:
            rows = rng.choice(rows, size=rng.integers(1, len(rows) + 1), replace=False)
        targets = np.flatnonzero(~mask[rows].any(axis=0))
        if not len(targets):
            return items
        t = rng.choice(targets)
        mask[rows, s], mask[rows, t] = False, True
        return self._flat(mask)

    def _mask(self, items) -> np.ndarray:
        mask = np.zeros(self.n_items, dtype=bool)
        mask[np.asarray(items, dtype=int)] = True
        return mask.reshape(-1, self.n_steps)

    @staticmethod
    def _flat(mask: np.ndarray) -> np.ndarray:
        return np.flatnonzero(mask.ravel())

    # ---- helpers -----------------------------------------------------------------------
    def _propose(self, study, generation: int, trial: FrozenTrial, rng) -> tuple[np.ndarray, str]:
        if generation == 0:
            slot = trial.number % self.population_size
            n_random, n_aligned = round(self.random_fraction * self.population_size), round(self.aligned_fraction * self.population_size)
            if slot >= self.population_size - n_aligned:
                return self.structured_individual(rng), "structured"
            guided = self.prior is not None and slot >= n_random
            return self.random_individual(rng, guided=guided), "guided" if guided else "random"
        parents = self.get_parent_population(study, generation)
        if not parents:
            return self.random_individual(rng), "random"
        a, b = self._tournament(study, parents, rng), self._tournament(study, parents, rng)
        items, other = (np.asarray(t.user_attrs[self.items_attr], dtype=int) for t in (a, b))
        if self.aligned_rate and rng.random() < self.aligned_rate:
            origin = "aligned mutation"
            if rng.random() < self.crossover_prob:
                items, origin = self.column_crossover(items, other, rng), "aligned crossover+mutation"
            return self.shift_step(items, rng, whole_column=bool(rng.random() < 0.5)), origin
        origin = "mutation"
        if rng.random() < self.crossover_prob:
            items = self.crossover(items, other, rng)
            origin = "crossover+mutation"
        return self.mutate(items, rng), origin

    def _tournament(self, study, parents: list[FrozenTrial], rng) -> FrozenTrial:
        picks = rng.choice(len(parents), size=min(self.tournament_size, len(parents)), replace=False)
        return self._rank(study, [parents[i] for i in picks])[0]

    def _rank(self, study, trials: list[FrozenTrial]) -> list[FrozenTrial]:
        """Completed trials with a candidate, best first."""
        maximize = study.direction == optuna.study.StudyDirection.MAXIMIZE
        done = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None and self.items_attr in t.user_attrs]
        return sorted(done, key=lambda t: (-t.value if maximize else t.value, t.number))

    def _rng(self, trial: FrozenTrial) -> np.random.Generator:
        return np.random.default_rng(None if self._seed is None else [self._seed, trial.number])

    def _seen(self, study, trial: FrozenTrial) -> set[tuple]:
        return {tuple(t.user_attrs[self.items_attr]) for t in study.get_trials(deepcopy=False)
                if t.number != trial.number and self.items_attr in t.user_attrs and t.state != TrialState.FAIL}


def trial_generation(trial: FrozenTrial) -> int | None:
    """The generation a GA sampler (this one, Optuna's NSGA-II, ...) gave ``trial``; ``None`` for others."""
    return next((v for k, v in trial.system_attrs.items() if k.endswith(":generation")), None)
