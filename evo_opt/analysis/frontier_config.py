"""The ``frontier`` block of ``python -m evo_opt.frontier`` (``conf/frontier.yaml``, where each option is explained)
as types, each field saying what it accepts: ``validated(Frontier, cfg.frontier, "frontier.")`` tells the first bad
option in one line before any work (torch-free)."""

from __future__ import annotations

from dataclasses import dataclass, field

from evo_opt.analysis.frontier_outputs import METHODS, UNCACHED_METHODS
from evo_opt.common.typed import at_least, finite, list_of, one_of, setting
from evo_opt.policy.schedule_formats import SOLVERS

COUNTS = "a list of positive integers"


@dataclass(frozen=True)
class Auto:
    """evo_auto: per speed-up the solver, its steps and the schedule chosen together."""
    speedups: list[float] = setting([4, 8, 16, 32, 50], "a list of numbers above 1", list_of(lambda x: finite(x) and x > 1))
    solvers: list[str] = setting(["ddim", "dpm++2m", "unipc"], f"a list of {', '.join(UNCACHED_METHODS)}",
                                 list_of(one_of(*UNCACHED_METHODS)))
    steps: list[int] = setting([16, 8, 4], COUNTS, list_of(at_least(1)))
    lattices: int = setting(2, "a positive integer", at_least(1))
    screen: int = setting(100, "a positive integer", at_least(1))


@dataclass(frozen=True)
class Frontier:
    methods: list[str] = setting(["efficientvla", "bac", "ddim", "dpm++2m", "dpm++3m", "unipc", "evo", "evo_ddim"],
                                 f"a list of {', '.join(METHODS)}", list_of(one_of(*METHODS)))
    rungs: list[int] = setting([32, 24, 16, 12, 10, 8], COUNTS, list_of(at_least(1)))
    cap: int = setting(150, "a positive integer", at_least(1))
    descent: str = setting("thin", "thin or prior", one_of("thin", "prior"))
    descent_seeds: int = setting(10, "a positive integer", at_least(1))
    ddim_steps: list[int] = setting([32, 24, 16, 12, 10, 8, 6, 4, 3, 2], COUNTS, list_of(at_least(1)))
    lattice_steps: int = setting(16, "a positive integer", at_least(1))
    lattice_solver: str = setting("ddim", f"one of {', '.join(SOLVERS)}", one_of(*SOLVERS))
    lattice_rungs: list[int] = setting([12, 10, 8], COUNTS, list_of(at_least(1)))
    auto: Auto = field(default_factory=Auto)
    bubble_units: int = setting(3, "a positive integer", at_least(1))
    report_only: bool = setting(False, "true or false")
    resume_from: str | None = setting(None, "a frontier.json or null")
