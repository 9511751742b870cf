"""The docs stay true to the tree: docs/RESULTS.md is what its generator makes of the stored results, and every
relative link of the docs and the README reaches its file and heading."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "scripts" / "results_page.py"


def results_page(*options: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(PAGE), *options], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_the_results_page_is_generated_from_the_stored_results(tmp_path):
    assert results_page("--check").returncode == 0, "docs/RESULTS.md is stale: run python scripts/results_page.py"
    # a stored result that changes makes the page stale: the check reads the results, it does not compare to itself
    results = shutil.copytree(ROOT / "docs" / "results", tmp_path / "results",
                              ignore=shutil.ignore_patterns("*.png", "*.journal", "*.db"))
    for frontier in (results / "lift_frontier").rglob("frontier.json"):  # no accepted point left on Lift's frontiers
        data = json.loads(frontier.read_text())
        frontier.write_text(json.dumps(data | {"points": [p | {"accepted": False} for p in data["points"]]}))
    proc = results_page("--check", "--results", str(results))
    assert proc.returncode == 1


def anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.lstrip("#").strip().lower()).replace(" ", "-")


def test_every_relative_link_of_the_docs_reaches_its_file_and_heading():
    files = [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md"]
    headings = {p: {anchor(line) for line in p.read_text().splitlines() if line.startswith("#")} for p in files}
    broken = []
    for page in files:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, heading = target.partition("#")
            linked = (page.parent / path).resolve() if path else page
            if not linked.exists():
                broken.append(f"{page.name}: {target} (no such file)")
            elif heading and linked in headings and heading not in headings[linked]:
                broken.append(f"{page.name}: {target} (no such heading)")
    assert broken == []
