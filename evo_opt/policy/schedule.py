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
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evo_opt.common.files import write_text

KINDS = ("SA", "CA", "FFN")
# the samplers a schedule's lattice may name (diffusers' schedulers, see evo_opt.policy.diffusion.SOLVER_SCHEDULERS); a schedule
# naming none samples with the policy's own sampler on its own lattice, or with DDIM on a shorter one
SOLVERS = ("ddpm", "ddim", "dpm++2m", "dpm++3m", "unipc")
GENERATED = ("full", "uniform", "steps", "random")  # the schedule specs made on a lattice (Schedule.from_spec)
FORMAT = "evo_opt.schedule/1"  # the format schedule files carry: it stays when the module moves
_UNIT_NAME = re.compile(r"^layers\.(\d+)\.(SA|CA|FFN)$")


class ScheduleError(ValueError):
    """A schedule that breaks the lattice, budget or step-0 rule."""


MAX_LAYERS, MAX_STEPS = 256, 10_000  # a lattice larger than any policy's is refused before anything is allocated


def _whole(value, what: str) -> int:
    """``value`` as an int, if it is one: a step ``7.9`` (or ``True``) is an error, not step 7."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ScheduleError(f"{what}: expected an integer, got {value!r}")
    return int(value)


def _check_fields(data: dict) -> None:
    """The schema of a schedule JSON in this project's format: field names, types and lattice bounds."""
    for field, high in (("n_layers", MAX_LAYERS), ("n_steps", MAX_STEPS)):
        if field not in data:
            raise ScheduleError(f"schedule JSON has no {field!r}")
        if not 1 <= _whole(data[field], field) <= high:
            raise ScheduleError(f"{field}={data[field]}: expected 1 to {high}")
    if not isinstance(data["units"], dict):
        raise ScheduleError(f"'units': expected an object of unit name -> list of steps, got {type(data['units']).__name__}")
    for name, steps in data["units"].items():
        if not isinstance(steps, list):
            raise ScheduleError(f"unit {name}: expected a list of steps, got {steps!r}")
        for t in steps:
            _whole(t, f"unit {name} step")
    if data.get("k") is not None:
        _whole(data["k"], "k")
    if data.get("solver") is not None and not isinstance(data["solver"], str):
        raise ScheduleError(f"solver: expected a name, got {data['solver']!r}")


def lattice_name(n_steps: int, solver: str | None) -> str:
    """E.g. ``100 steps`` (no solver named) or ``dpm++2m 8 steps``."""
    return f"{solver + ' ' if solver else ''}{n_steps} steps"


def unit_name(unit: int) -> str:
    return f"layers.{unit // 3}.{KINDS[unit % 3]}"


def unit_index(name: str, n_layers: int) -> int:
    match = _UNIT_NAME.match(name.strip())
    if not match:
        raise ScheduleError(f"unknown unit name {name!r}: expected 'layers.<i>.SA|CA|FFN'")
    layer = int(match.group(1))
    if layer >= n_layers:
        raise ScheduleError(f"unit {name!r}: layer {layer} out of range for {n_layers} layers")
    return 3 * layer + KINDS.index(match.group(2))


@dataclass(frozen=True)
class Schedule:
    """An immutable, validated set of refresh positions (sorted tuple of ``(unit, step)``)."""

    positions: tuple[tuple[int, int], ...]
    n_layers: int = 8
    n_steps: int = 100
    solver: str | None = None  # the lattice's sampler, a name of SOLVERS (None: see solver_on)

    def __init__(self, positions, n_layers: int = 8, n_steps: int = 100, k: int | None = None, solver: str | None = None):
        n_layers, n_steps = _whole(n_layers, "n_layers"), _whole(n_steps, "n_steps")
        if not (1 <= n_layers <= MAX_LAYERS and 1 <= n_steps <= MAX_STEPS):
            raise ScheduleError(f"lattice must be 1x1 to {MAX_LAYERS}x{MAX_STEPS}, got n_layers={n_layers}, n_steps={n_steps}")
        if solver is not None and solver not in SOLVERS:
            raise ScheduleError(f"unknown solver {solver!r}: expected one of {', '.join(SOLVERS)}")
        pairs = [(_whole(b, "unit"), _whole(t, "step")) for b, t in positions]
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

    # ---- formats -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "n_layers": self.n_layers,
            "n_steps": self.n_steps,
            **({"solver": self.solver} if self.solver else {}),
            "k": self.k,
            "signature": self.signature(),
            "units": {unit_name(b): self.steps_of(b) for b in range(self.n_units)},
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Schedule":
        """Read this project's format or the reference EVO JSON (``selected_block_timestep_pairs``)."""
        if not isinstance(data, dict):
            raise ScheduleError(f"schedule must be a JSON object, got {type(data).__name__}")
        if "selected_block_timestep_pairs" in data:
            return cls.from_reference_pairs(data["selected_block_timestep_pairs"], n_layers=data.get("n_layers", 8),
                                            n_steps=data.get("n_steps", data.get("num_inference_steps", 100)))
        if data.get("format") != FORMAT or "units" not in data:
            raise ScheduleError(f"not a schedule: expected format {FORMAT!r} with 'units', or 'selected_block_timestep_pairs'")
        _check_fields(data)
        n_layers, n_steps = data["n_layers"], data["n_steps"]
        positions = [(unit_index(name, n_layers), t) for name, steps in data["units"].items() for t in steps]
        schedule = cls(positions, n_layers, n_steps, k=data.get("k"), solver=data.get("solver"))
        if "signature" in data and data["signature"] != schedule.signature():
            raise ScheduleError("schedule signature does not match its positions (file edited or corrupted)")
        return schedule

    @classmethod
    def from_reference_pairs(cls, pairs, n_layers: int = 8, n_steps: int = 100) -> "Schedule":
        """``[[block_idx, step], ...]`` with block = 3 * layer + {0 SA, 1 CA, 2 FFN}."""
        if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
            raise ScheduleError("selected_block_timestep_pairs: expected a list of [block, step] pairs")
        positions = [(_whole(b, "block"), _whole(t, "step")) for b, t in pairs]
        return cls(positions, n_layers, n_steps)

    @classmethod
    def from_table(cls, text: str, n_layers: int = 8, n_steps: int = 100) -> "Schedule":
        """Per-unit step table, one line per unit: ``layers.0.SA: 0, 12, 22, ...``."""
        positions = []
        for line_no, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            if ":" not in line:
                raise ScheduleError(f"line {line_no}: expected 'layers.<i>.<SA|CA|FFN>: step, step, ...'")
            name, steps = line.split(":", 1)
            unit = unit_index(name, n_layers)
            try:
                positions += [(unit, int(s)) for s in steps.replace(",", " ").split()]
            except ValueError:
                raise ScheduleError(f"line {line_no}: steps must be integers, got {steps.strip()!r}") from None
        if not positions:
            raise ScheduleError("no schedule in it (expected lines 'layers.<i>.<SA|CA|FFN>: step, step, ...')")
        return cls(positions, n_layers, n_steps)

    def to_table(self) -> str:
        return "\n".join(f"{unit_name(b)}: " + ", ".join(map(str, self.steps_of(b))) for b in range(self.n_units))

    def save(self, path: str | Path) -> None:
        write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_spec(cls, text: str, n_layers: int = 8, n_steps: int = 100) -> "Schedule":
        """A schedule file, a point of a frontier (``frontier.json#evo:M8``), or one generated on the lattice:
        ``uniform:M``, ``steps:t1,t2,...`` (every unit refreshes at these steps, step 0 included),
        ``random:K[:seed]`` or ``full`` (the CLIs' ``--schedule``), each on another lattice with ``@solver:N``
        (e.g. ``full@dpm++2m:8``: DPM-Solver++ 2M in 8 steps, uncached).

            >>> Schedule.from_spec("uniform:2@unipc:4", n_layers=1).lattice_name()
            'unipc 4 steps'
        """
        path, hashed, key = text.rpartition("#")
        if hashed:
            return cls.from_frontier(path, key)
        kind, _, rest = text.partition(":")
        solver = None
        if kind.partition("@")[0] in GENERATED and "@" in text:
            text, _, lattice = text.partition("@")
            solver, _, steps = lattice.rpartition(":")
            if not steps.isdigit() or solver not in SOLVERS:
                raise ScheduleError(f"@{lattice}: expected @<solver>:<steps> with a solver of {', '.join(SOLVERS)}, "
                                    "e.g. @dpm++2m:8")
            n_steps = int(steps)
            kind, _, rest = text.partition(":")
        if kind == "full":
            return cls.full(n_layers, n_steps, solver)
        if kind == "uniform" and rest:
            return cls.uniform(n_layers, n_steps, int(rest), solver)
        if kind == "steps" and rest:
            try:
                steps = [int(t) for t in rest.split(",")]
            except ValueError:
                raise ScheduleError(f"steps:{rest}: expected comma-separated step indices, e.g. steps:0,45,68") from None
            return cls.together(steps, n_layers, n_steps, solver)
        if kind == "random" and rest:
            k, _, seed = rest.partition(":")
            return cls.random(int(k), np.random.default_rng(int(seed or 0)), n_layers, n_steps, solver)
        return cls.load(text, n_layers=n_layers, n_steps=n_steps)

    @classmethod
    def from_frontier(cls, path: str | Path, key: str) -> "Schedule":
        """The schedule of point ``key`` (e.g. ``evo:M8``) of a ``frontier.json`` (``python -m evo_opt.frontier``)."""
        try:
            points = {p["key"]: p for p in json.loads(Path(path).read_text())["points"]}
        except OSError as exc:
            raise ScheduleError(f"cannot read frontier {path}: {exc.strerror}") from None
        except (ValueError, KeyError, TypeError):
            raise ScheduleError(f"{path}: not a frontier.json (no list of points with keys)") from None
        if key not in points:
            raise ScheduleError(f"{path} has no point {key!r}; its points: {', '.join(points)}")
        if not points[key].get("schedule"):
            raise ScheduleError(f"{path}: point {key!r} has no cache schedule (DDIM points are step counts)")
        return cls.from_dict(points[key]["schedule"])

    @classmethod
    def load(cls, path: str | Path, n_layers: int = 8, n_steps: int = 100) -> "Schedule":
        """JSON (lattice size inside) or a per-unit table (``.txt``, lattice given here)."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ScheduleError(f"cannot read schedule {path}: {exc.strerror}") from None
        except UnicodeDecodeError:
            raise ScheduleError(f"cannot read schedule {path}: not UTF-8 text") from None
        if path.suffix in (".txt", ".table"):
            try:
                return cls.from_table(text, n_layers, n_steps)
            except ScheduleError as exc:
                raise ScheduleError(f"{path}: {exc}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ScheduleError(f"{path}: malformed JSON ({exc.msg} at line {exc.lineno})") from None
        try:
            return cls.from_dict(data)
        except ScheduleError as exc:
            raise ScheduleError(f"{path}: {exc}") from None


SPEC_HELP = "schedule file, a frontier point (frontier.json#evo:M8), or generated: full, uniform:M, steps:t1,t2,... (every unit at these steps), random:K[:seed]"
