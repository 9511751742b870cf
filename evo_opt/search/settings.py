"""The settings of the Hydra commands (run, frontier): the ``study`` and ``sampler`` groups registered from
``studies/`` and ``samplers/``, the presets as the command lines compose them, and every check of a run's and a
study's settings before any work (one line naming the key, the value and what was expected)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from evo_opt.common.arguments import MAX_EPISODES, folder_to_make
import evo_opt.samplers as samplers_pkg
from evo_opt.sim.env_groups import check_episode_steps
from evo_opt.sim.tasks import get_task
import evo_opt.studies as studies_pkg

CONF = Path(__file__).parents[1] / "conf"  # Hydra's primary configs (config, frontier) and the acceptance group


def _register_groups() -> None:
    """``studies/*.yaml`` become the ``study`` group, ``samplers/*.yaml`` the ``sampler`` group (a name starting with
    ``_`` is a base that presets compose from through their defaults list, not a choice)."""
    store = ConfigStore.instance()
    for group, package in (("study", studies_pkg), ("sampler", samplers_pkg)):
        for path in sorted(Path(package.__path__[0]).glob("*.yaml")):
            store.store(group=group, name=path.stem, node=OmegaConf.load(path))


_register_groups()


def choices(folder: Path) -> list[str]:
    """The names a group's folder offers (its bases, ``_*.yaml``, left out)."""
    return sorted(p.stem for p in folder.glob("*.yaml") if not p.stem.startswith("_"))


def study_preset(name: str, acceptance: str = "paper") -> DictConfig:
    """Study preset ``name`` as the command lines compose it (its defaults list applied, ``acceptance``'s protocol
    noise set)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=[f"study={name}", f"acceptance={acceptance}"]).study


def check_run_settings(cfg: DictConfig) -> None:
    """The run's own numbers (outside the preset), before any work: ValueError (one line) naming the first bad one."""
    for name, value, expected, ok in (
            ("n_jobs", cfg.n_jobs, "a positive integer or -1 (one thread per core)",
             isinstance(cfg.n_jobs, int) and not isinstance(cfg.n_jobs, bool) and (cfg.n_jobs >= 1 or cfg.n_jobs == -1)),
            ("seed", cfg.seed, "an integer >= 0", isinstance(cfg.seed, int) and not isinstance(cfg.seed, bool) and cfg.seed >= 0)):
        if not ok:
            raise ValueError(f"{name}={value!r}: expected {expected}")
    check_runs_dir(cfg.runs_dir)


def check_runs_dir(runs_dir) -> None:
    """``runs_dir`` can hold the run's folder (made where missing): ValueError (one line) if not."""
    from argparse import ArgumentTypeError


    try:
        folder_to_make(str(runs_dir))
    except ArgumentTypeError as exc:
        raise ValueError(f"runs_dir={runs_dir}: {exc}") from None


def check_study_settings(study: DictConfig) -> None:
    """The preset's numbers, before any work or any study is created: ValueError (one line) naming the first bad one."""
    def integer(value, low: int) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= low

    checks = [("max_evaluations", study.max_evaluations, "a positive integer or null",
               study.max_evaluations is None or integer(study.max_evaluations, 1)),
              ("delta_acc", study.delta_acc, "a finite number",
               isinstance(study.delta_acc, (int, float)) and not isinstance(study.delta_acc, bool) and math.isfinite(study.delta_acc)),
              ("verify_seeds", study.get("verify_seeds", 0), "an integer >= 0", integer(study.get("verify_seeds", 0), 0))]
    prior = study.get("prior") or {}
    for name in ("episodes", "max_queries"):
        if name in prior:
            checks.append((f"prior.{name}", prior[name], "a positive integer", integer(prior[name], 1)))
    if "metric" in prior:
        # imported here: settings loads without torch, so the commands importing it start fast
        from evo_opt.search.redundancy import METRICS

        checks.append(("prior.metric", prior["metric"], f"one of {', '.join(METRICS)}", prior["metric"] in METRICS))
    p = study.protocol

    for name in ("quick_episodes", "formal_episodes", "final_groups", "final_episodes"):
        checks.append((f"protocol.{name}", p[name], f"a positive integer up to {MAX_EPISODES}",
                       integer(p[name], 1) and p[name] <= MAX_EPISODES))
    for name in ("quick_seed_start", "formal_seed_start", "noise_seed", "env_workers", "confirm_episodes", "confirm_seed_start"):
        value = p.get(name, 0)
        checks.append((f"protocol.{name}", value, "an integer >= 0", integer(value, 0)))
    noise = p.get("noise", "batch")
    checks.append(("protocol.noise", noise, "batch or episode", noise in ("batch", "episode")))
    batch = p.get("batch_size")
    checks.append(("protocol.batch_size", batch, "a positive integer or null", batch is None or integer(batch, 1)))
    top = p.get("confirm_top", 3)
    checks.append(("protocol.confirm_top", top, "a positive integer", integer(top, 1)))
    chunks = p.get("formal_chunks", 1)
    checks.append(("protocol.formal_chunks", chunks, f"a positive integer that divides formal_episodes ({p.formal_episodes})",
                   integer(chunks, 1) and integer(p.formal_episodes, 1) and p.formal_episodes % chunks == 0))
    for name, value, expected, ok in checks:
        if not ok:
            raise ValueError(f"study.{name}={value!r}: expected {expected}")

    task = get_task(study.task)  # an unknown task is told as such, outside the protocol's prefix
    try:
        check_episode_steps(task, p.get("max_episode_steps"))
    except ValueError as exc:
        raise ValueError(f"study.protocol.{exc}") from None


def check_groups(argv: list[str]) -> None:
    """One-line errors for unknown presets or samplers, before Hydra's multi-line ones."""
    known = {"study": studies_pkg, "sampler": samplers_pkg, "acceptance": CONF / "acceptance"}
    for arg in argv:
        group, _, name = arg.partition("=")
        if group in known and name:
            folder = known[group] if isinstance(known[group], Path) else Path(known[group].__path__[0])
            names = choices(folder)
            if name not in names:
                sys.exit(f"error: unknown {group} {name!r}; choose one of: {', '.join(names)}")
