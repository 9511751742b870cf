"""The study preset as types (torch-free: the commands check a preset in seconds): ``study`` of every preset
(``studies/_base.yaml``), its ``protocol`` (:class:`~evo_opt.objectives.protocol.Protocol`) and redundancy ``prior``,
and the run's ``openloop`` block (``conf/config.yaml``), each field saying what it accepts. ``validated(Study,
cfg.study, "study.")`` builds one or tells the first bad setting in one line; the study stores its settings as
composed (``OmegaConf.to_container``), so these types change nothing a resumed study compares."""

from __future__ import annotations

from dataclasses import dataclass, field

from evo_opt.common.typed import at_least, finite, one_of, optional, setting
from evo_opt.objectives.protocol import Protocol
from evo_opt.policy.schedule_formats import SOLVERS

METRICS = ("cosine", "mse", "l1", "wasserstein")  # the prior's dissimilarities (evo_opt.search.redundancy)


@dataclass(frozen=True)
class Prior:
    """The redundancy prior's rollouts: the uncached policy's residuals over ``episodes`` episodes, at most
    ``max_queries`` action queries, compared by ``metric``."""
    metric: str = setting("cosine", f"one of {', '.join(METRICS)}", one_of(*METRICS))
    episodes: int = setting(2, "a positive integer", at_least(1))
    max_queries: int = setting(16, "a positive integer", at_least(1))


@dataclass(frozen=True)
class Study:
    """A study preset: the policy, its budget M (refreshes per unit; its range is the policy's, checked once it is
    loaded), the acceptance margin, the cap and seeds, the protocol and the prior."""
    name: str = setting("???", "a name")
    task: str = setting("???", "a task name")
    checkpoint: str = setting("???", "a policy folder or .ckpt")
    ddim_steps: int | None = setting(None, "a positive integer or null", optional(at_least(1)))
    lattice_solver: str = setting("ddim", f"one of {', '.join(SOLVERS)}", one_of(*SOLVERS))
    refreshes_per_unit: int = setting(8, "a positive integer", at_least(1))
    delta_acc: float = setting(0.02, "a finite number", finite)
    max_evaluations: int | None = setting(300, "a positive integer or null", optional(at_least(1)))
    seed_schedules: list[str] = setting(["uniform"], "a list of schedules (uniform, uniform:M, a file, ...)")
    verify_seeds: int = setting(0, "an integer >= 0", at_least(0))
    protocol: Protocol = field(default_factory=Protocol)
    prior: Prior = field(default_factory=Prior)


@dataclass(frozen=True)
class Openloop:
    """Open-loop pruning and the multi-fidelity screen (docs/search.md)."""
    prune: bool = setting(False, "true or false")
    bank_episodes: int = setting(4, "a positive integer", at_least(1))
    parents: int = setting(10, "a positive integer", at_least(1))
    ratio: float = setting(1.5, "a finite number above 0", lambda v: finite(v) and v > 0)
    screen: int = setting(0, "an integer >= 0", at_least(0))
    screen_keep: int = setting(10, "a positive integer", at_least(1))
