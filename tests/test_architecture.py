"""The rooms' boundaries (pyproject.toml, [tool.importlinter]) hold, checked by import-linter on the installed
layout, and the check catches a breach. Every module of evo_opt belongs to exactly one room of the contracts."""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def stage(to: Path) -> Path:
    """The tree as it installs (pyproject's package-dir: samplers/ as evo_opt/samplers, ...), .py files only."""
    folders = {"evo_opt": "evo_opt", **PYPROJECT["tool"]["setuptools"]["package-dir"]}
    for package, folder in sorted(folders.items()):
        shutil.copytree(ROOT / folder, to / package.replace(".", "/"), dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.yaml", "conf"))
    shutil.copy(ROOT / "pyproject.toml", to)
    return to


def lint(tree: Path) -> subprocess.CompletedProcess:
    return subprocess.run([Path(sys.executable).with_name("lint-imports"), "--no-cache"], cwd=tree,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    return stage(tmp_path_factory.mktemp("tree"))


def test_the_tree_keeps_its_import_contracts(staged):
    proc = lint(staged)
    assert proc.returncode == 0, proc.stdout


def test_every_module_belongs_to_one_room(staged):
    """A new module must be placed: core and application are the two lists of the core contract."""
    core_contract = next(c for c in PYPROJECT["tool"]["importlinter"]["contracts"] if c["name"].startswith("the core"))
    rooms = {"core": set(core_contract["source_modules"]),
             "application": set(core_contract["forbidden_modules"]) - {"evo_opt.samplers", "evo_opt.objectives"},
             "samplers": {"evo_opt.samplers"}, "objectives": {"evo_opt.objectives"}, "studies": {"evo_opt.studies"}}
    top = {f"evo_opt.{p.stem}" for p in (staged / "evo_opt").glob("*.py") if p.stem != "__init__"}
    top |= {f"evo_opt.{p.name}" for p in (staged / "evo_opt").iterdir() if (p / "__init__.py").exists()}
    placed = {m: [room for room, members in rooms.items() if m in members] for m in sorted(top)}
    assert {m: r for m, r in placed.items() if len(r) != 1} == {}
    samplers_contract = next(c for c in PYPROJECT["tool"]["importlinter"]["contracts"] if c["name"].startswith("samplers"))
    assert set(samplers_contract["forbidden_modules"]) == top - {"evo_opt.samplers"}  # every other room


def test_a_sampler_importing_the_core_breaks_a_contract(tmp_path):
    tree = stage(tmp_path)
    sampler = tree / "evo_opt" / "samplers" / "fixed_cardinality.py"
    sampler.write_text(sampler.read_text() + "\nfrom evo_opt.schedule import Schedule  # a breach\n")
    proc = lint(tree)
    assert proc.returncode != 0
    assert "samplers are pure Optuna: they import no other part of evo_opt BROKEN" in proc.stdout
    assert "evo_opt.samplers.fixed_cardinality -> evo_opt.schedule" in proc.stdout


def test_samplers_and_objectives_use_only_public_optuna_apis():
    """The sampler-objective contract (evo_opt/trial_schedule.py) stands on Optuna's public APIs: no module of
    the samplers, the objectives or the contract reaches into a study's storage or a trial's private fields."""
    private = ("._storage", "._trial_id", "._get_trials", "._cached_frozen_trial")
    files = [*(ROOT / "samplers").glob("*.py"), *(ROOT / "objectives").glob("*.py"), ROOT / "evo_opt" / "trial_schedule.py"]
    found = {f"{f.relative_to(ROOT)}: {name}" for f in files for name in private if name in f.read_text()}
    assert found == set()
