"""The settings of the Hydra commands (run, frontier): the ``study`` and ``sampler`` groups registered from
``studies/`` and ``samplers/``, the presets as the command lines compose them, and every check of a run's and a
study's settings before any work (one line naming the key, the value and what was expected)."""

from __future__ import annotations

import sys
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from evo_opt.common.arguments import folder_to_make
from evo_opt.common.typed import validated
import evo_opt.samplers as samplers_pkg
from evo_opt.search.config import Study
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


def check_study_settings(study: DictConfig) -> Study:
    """The preset as a :class:`~evo_opt.search.config.Study`, before any work or any study is created: ValueError (one
    line) naming the first bad setting, by its type or, for what depends on the task, by the task."""
    typed = validated(Study, study, "study.")
    task = get_task(typed.task)  # an unknown task is told as such, outside the protocol's prefix
    try:
        check_episode_steps(task, typed.protocol.max_episode_steps)
    except ValueError as exc:
        raise ValueError(f"study.protocol.{exc}") from None
    return typed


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
