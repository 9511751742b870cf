"""How a schedule is written and read: this project's JSON (``evo_opt.schedule/1``, the lattice inside), the reference
EVO JSON (``selected_block_timestep_pairs``), a per-unit step table, a point of a ``frontier.json``, and the specs the
commands' ``--schedule`` takes (a file, or one generated on a lattice); the unit names and the one-line
:class:`ScheduleError` they raise. :class:`evo_opt.policy.schedule.Schedule` carries these as its methods."""

from __future__ import annotations

import json
import re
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


def whole(value, what: str) -> int:
    """``value`` as an int, if it is one: a step ``7.9`` (or ``True``) is an error, not step 7."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ScheduleError(f"{what}: expected an integer, got {value!r}")
    return int(value)


def _check_fields(data: dict) -> None:
    """The schema of a schedule JSON in this project's format: field names, types and lattice bounds."""
    for field, high in (("n_layers", MAX_LAYERS), ("n_steps", MAX_STEPS)):
        if field not in data:
            raise ScheduleError(f"schedule JSON has no {field!r}")
        if not 1 <= whole(data[field], field) <= high:
            raise ScheduleError(f"{field}={data[field]}: expected 1 to {high}")
    if not isinstance(data["units"], dict):
        raise ScheduleError(f"'units': expected an object of unit name -> list of steps, got {type(data['units']).__name__}")
    for name, steps in data["units"].items():
        if not isinstance(steps, list):
            raise ScheduleError(f"unit {name}: expected a list of steps, got {steps!r}")
        for t in steps:
            whole(t, f"unit {name} step")
    if data.get("k") is not None:
        whole(data["k"], "k")
    if data.get("solver") is not None and not isinstance(data["solver"], str):
        raise ScheduleError(f"solver: expected a name, got {data['solver']!r}")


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


SPEC_HELP = "schedule file, a frontier point (frontier.json#evo:M8), or generated: full, uniform:M, steps:t1,t2,... (every unit at these steps), random:K[:seed]"


class ScheduleFormats:
    """The readers and writers of :class:`~evo_opt.policy.schedule.Schedule` (its base: every method builds the
    schedule through ``cls``)."""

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
        positions = [(whole(b, "block"), whole(t, "step")) for b, t in pairs]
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

            >>> from evo_opt.policy.schedule import Schedule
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
