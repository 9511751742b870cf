"""The rooms' boundaries (pyproject.toml, [tool.importlinter]) are checked by import-linter, as .ci/run does,
and the check catches a breach: a copy of the tree where a sampler imports the core fails it."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("evo_opt", "samplers", "objectives")


def lint(tree: Path) -> subprocess.CompletedProcess:
    return subprocess.run([Path(sys.executable).with_name("lint-imports"), "--no-cache"], cwd=tree,
                          capture_output=True, text=True, timeout=300)


def copy_tree(to: Path) -> Path:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, to / package, ignore=shutil.ignore_patterns("__pycache__", "*.yaml"))
    shutil.copy(ROOT / "pyproject.toml", to)
    return to


def test_the_tree_keeps_its_import_contracts():
    proc = lint(ROOT)
    assert proc.returncode == 0, proc.stdout


def test_a_sampler_importing_the_core_breaks_a_contract(tmp_path):
    tree = copy_tree(tmp_path)
    assert lint(tree).returncode == 0  # the copy alone keeps them
    sampler = tree / "samplers" / "fixed_cardinality.py"
    sampler.write_text(sampler.read_text() + "\nfrom evo_opt.schedule import Schedule  # a breach\n")
    proc = lint(tree)
    assert proc.returncode != 0
    assert "samplers are pure Optuna: they import neither evo_opt nor objectives BROKEN" in proc.stdout
    assert "samplers.fixed_cardinality -> evo_opt.schedule" in proc.stdout
