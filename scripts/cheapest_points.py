"""Every policy's cheapest accepted point of every method, over all its committed frontiers, and whether EVO (on any
lattice) is the cheapest by the factor issue 43 asks for (1.2x over the best other method).

    python scripts/cheapest_points.py --out docs/results/cheapest_points.md

Reads each ``docs/results/<policy>_frontier/**/frontier.json`` (the ladders on the policy's own lattice, on DDIM lattices
and the solver peers, each decided by the frontier's rule: one formal draw of 50 episodes against q_base - delta_acc).
A point evaluated in several of them (adopted by ``frontier.resume_from``) counts once.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

EVO = ("evo", "evo_ddim", "evo_auto")  # a cache schedule searched by EVO, on whichever lattice
GOAL = 1.2
POLICIES = ("pusht_v", "pusht", "lift", "can", "square")


def rank(p: dict) -> tuple:
    """The cheapest first; of equal points, one with its final."""
    return p["gflops"], p.get("final") is None


def cheapest(folder: Path) -> tuple[dict, dict]:
    """Per method the cheapest accepted point over every frontier.json under ``folder``, and full precision."""
    best, full = {}, None
    for path in sorted(folder.rglob("frontier.json")):
        result = json.loads(path.read_text())
        full = full or result["full"]
        for p in result["points"]:
            if p["accepted"] and (p["method"] not in best or rank(p) < rank(best[p["method"]])):
                best[p["method"]] = p | {"file": str(path)}
    return best, full


def cell(p: dict | None, full: dict) -> str:
    if p is None:
        return "none"
    where = p["key"] + (f" ({p['lattice']})" if p.get("lattice") and p["method"] != "evo" else "")
    final = p.get("final")
    return (f"{where}: {p['gflops']:.4f} GFLOP ({full['gflops'] / p['gflops']:.1f}x), formal {p['formal']:.3f}"
            + (f", final {final['mean_score']:.3f} ± {final['std_across_groups']:.3f}" if final else ""))


def table(results: Path, policies) -> tuple[str, list[str], dict]:
    """The Markdown table (a row per method, a column per policy), a verdict line per policy, and per policy the
    cheapest EVO point against the best other method's ({policy: (evo, other, ratio)})."""
    methods = ("evo", "evo_ddim", "evo_auto", "efficientvla", "bac", "ddim", "dpm++2m", "dpm++3m", "unipc")
    rows, verdicts, ratios = [], [], {}
    tables = {name: cheapest(results / f"{name}_frontier") for name in policies}
    for method in methods:
        if any(method in best for best, _ in tables.values()):
            rows.append(f"| {method} | " + " | ".join(cell(best.get(method), full) for best, full in tables.values()) + " |")
    for name, (best, full) in tables.items():
        evo = min((best[m] for m in EVO if m in best), key=lambda p: p["gflops"], default=None)
        other = min((p for m, p in best.items() if m not in EVO), key=lambda p: p["gflops"], default=None)
        if evo is None or other is None:
            verdicts.append(f"- `{name}`: EVO {'none' if evo is None else evo['key']}, others "
                            f"{'none' if other is None else other['key']}: no ratio")
            continue
        ratio = ratios[name] = other["gflops"] / evo["gflops"]
        found = f", found in {evo['evaluations']} evaluated schedules" if evo.get("evaluations") is not None else ""
        verdicts.append(f"- `{name}`: EVO's cheapest {evo['key']} ({evo['gflops']:.4f} GFLOP{found}) against {other['key']} "
                        f"({other['gflops']:.4f}): {ratio:.2f}x, goal >= {GOAL}x {'met' if ratio >= GOAL else 'not met'}")
    head = "| method | " + " | ".join(f"`{n}`" for n in tables) + " |"
    return "\n".join([head, "|---" * (len(tables) + 1) + "|", *rows]) + "\n", verdicts, ratios


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default="docs/results")
    parser.add_argument("--policies", nargs="+", default=list(POLICIES))
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    markdown, verdicts, _ = table(Path(args.results), args.policies)
    text = "\n".join([markdown, *verdicts]) + "\n"
    Path(args.out).write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
