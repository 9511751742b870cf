"""The rooms' boundaries (pyproject.toml, [tool.importlinter]) hold, checked by import-linter on the installed
layout, and the check catches a breach. The rooms are folders: the top of evo_opt holds only the commands."""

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


def test_the_rooms_are_folders_and_the_top_holds_the_commands(staged):
    """Every module of evo_opt's top is a command (``python -m evo_opt.<name>``, a layer of its own in the contract);
    everything else is in a room folder (the contract is exhaustive: a folder it does not name fails the lint)."""
    layers = next(c for c in PYPROJECT["tool"]["importlinter"]["contracts"] if c["type"] == "layers")["layers"]
    commands = {name.strip() for name in layers[0].split("|")}
    top = {p.stem for p in (staged / "evo_opt").glob("*.py") if p.stem != "__init__"}
    assert top == commands
    for name in top:  # each a command line: its options, their checks and the call into its room
        assert "if __name__ == \"__main__\":" in (staged / "evo_opt" / f"{name}.py").read_text()
    rooms = {p.name for p in (staged / "evo_opt").iterdir() if (p / "__init__.py").exists()}
    named = {room.strip() for layer in layers[1:] for room in layer.split("|")}
    assert rooms - {"studies", "conf"} == named


def test_the_commands_are_thin():
    """A command's functions read their options, check them and call into a room: none over 60 lines."""
    import ast

    long = [f"{p.name}: {f.name} ({f.end_lineno - f.lineno + 1} lines)" for p in sorted((ROOT / "evo_opt").glob("*.py"))
            for f in ast.walk(ast.parse(p.read_text())) if isinstance(f, ast.FunctionDef) and f.end_lineno - f.lineno >= 60]
    assert long == []


def test_no_module_is_over_350_lines():
    long = [f"{p.relative_to(ROOT)}: {n}" for folder in ("evo_opt", "objectives", "samplers") for p in sorted((ROOT / folder).rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > 350]
    assert long == []


def in_function_imports() -> dict[str, list[str]]:
    """The project's own imports inside functions, by the module (dotted, as installed) that holds them: each line
    with the comment above its group."""
    import ast

    found = {}
    for folder, package in (("evo_opt", "evo_opt"), ("objectives", "evo_opt.objectives"), ("samplers", "evo_opt.samplers")):
        for path in sorted((ROOT / folder).rglob("*.py")):
            lines = path.read_text().splitlines()
            module = ".".join((package, *path.relative_to(ROOT / folder).with_suffix("").parts)).removesuffix(".__init__")
            for f in ast.walk(ast.parse("\n".join(lines))):
                for node in ast.walk(f) if isinstance(f, ast.FunctionDef) else ():
                    if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("evo_opt"):
                        above = node.lineno - 2
                        while lines[above].lstrip().startswith("from "):
                            above -= 1
                        found.setdefault(module, []).append(f"{lines[above].strip()} / {lines[node.lineno - 1].strip()}")
    return found


def test_imports_inside_functions_keep_a_light_module_free_of_torch():
    """An import of the project's own modules inside a function is there only to keep its module from loading torch
    (so the commands that import it start fast), and says so; each such module does load without torch."""
    found = in_function_imports()
    unexplained = [line for lines in found.values() for line in lines if "loads without torch" not in line.split(" / ")[0]
                   and "before torch loads" not in line]
    assert unexplained == []
    code = f"import sys; import {', '.join(sorted(found))}; print('torch' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.stdout.strip() == "False", proc.stderr[-2000:]


@pytest.mark.parametrize("module, breach, contract", [
    ("policy.cache", "from evo_opt.search.storage import open_storage", "rooms are layers: each imports only the rooms below it"),
    ("sim.evaluate", "from evo_opt.common.arguments import Parser",
     "the commands parse the command lines: no room imports the argument checks"),
], ids=["a room importing a room above", "a room parsing a command line"])
def test_a_breaching_import_breaks_its_contract(tmp_path, module, breach, contract):
    tree = stage(tmp_path)
    path = tree / "evo_opt" / f"{module.replace('.', '/')}.py"
    path.write_text(path.read_text() + f"\n{breach}  # a breach\n")
    proc = lint(tree)
    assert proc.returncode != 0
    assert f"{contract} BROKEN" in proc.stdout
    assert f"evo_opt.{module} -> {breach.split()[1]}" in proc.stdout


# the one private call: the GA writes its proposal on the trial in storage as Optuna's BaseGASampler, its base class,
# writes the trial's generation (study._storage.set_trial_system_attr(trial._trial_id, ...) in get_trial_generation)
GA_HAND_OFF = ("samplers/fixed_cardinality.py", "study._storage.set_trial_user_attr(trial._trial_id, key, value)")


def test_samplers_and_objectives_use_only_public_optuna_apis():
    """The sampler-objective contract (objectives/trial_schedule.py) stands on Optuna's public APIs: no module of
    the samplers, the objectives or the contract reaches into a study's storage or a trial's private fields, but for
    the GA's one write of its proposal (GA_HAND_OFF), the idiom of Optuna's own GA samplers."""
    private = ("._storage", "._trial_id", "._get_trials", "._cached_frozen_trial")
    files = [*(ROOT / "samplers").glob("*.py"), *(ROOT / "objectives").glob("*.py")]
    found = {f"{f.relative_to(ROOT)}:{n}: {line.strip()}" for f in files for n, line in enumerate(f.read_text().splitlines(), 1)
             if any(name in line for name in private) and (str(f.relative_to(ROOT)), line.strip()) != GA_HAND_OFF}
    assert found == set()
    assert GA_HAND_OFF[1] in (ROOT / GA_HAND_OFF[0]).read_text()  # the exception names a line that exists
