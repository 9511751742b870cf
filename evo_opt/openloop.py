"""``python -m evo_opt.openloop --checkpoint DIR --json FILE``: does a schedule's open-loop error predict its quick score?
The Spearman table and the figure of :mod:`evo_opt.analysis.openloop`'s probe, drawn schedules or those searches evaluated."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tqdm import tqdm

from evo_opt.analysis.openloop import KINDS, QUICK, drawn_rows, searched_rows, spearman
from evo_opt.common.arguments import Parser, count, output_file, positive_int, threads
from evo_opt.common.files import write_json
from evo_opt.common.workers import use_threads
from evo_opt.policy.schedule import Schedule
from evo_opt.search.figures import openloop_figure, write_figure
from evo_opt.sim.tasks import get_task


def main(argv=None) -> int:
    parser = Parser(description="Does a schedule's open-loop error predict its quick-protocol score? (Spearman)")
    parser.add_argument("--checkpoint", default="checkpoints/pusht_v")
    parser.add_argument("--m", type=positive_int, default=8, help="refreshes per unit of every schedule (K = 3 x n_layer x M)")
    parser.add_argument("--schedules", type=positive_int, default=210, help="schedules in all, a third of each kind")
    parser.add_argument("--bank-episodes", type=positive_int, default=4)
    parser.add_argument("--quick-episodes", type=positive_int, default=QUICK["n_episodes"],
                        help="episodes of each drawn schedule's quick score (default: the study presets' quick protocol)")
    parser.add_argument("--seed", type=count, default=0)
    parser.add_argument("--threads", type=threads, default="auto")
    parser.add_argument("--workers", type=count, default=0, help="env worker processes of the quick evaluations (robosuite: 2)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="envs played at once (default: the task's)")
    parser.add_argument("--from-study", action="append", default=[], metavar="RUN_DIR",
                        help="take the schedules and quick scores a search of this checkpoint evaluated instead of drawing "
                             "and rolling out new ones (--m, --schedules and --seed are then unused); repeatable")
    parser.add_argument("--json", type=output_file, required=True)
    parser.add_argument("--figure-only", action="store_true",
                        help="draw the figure of the probe in --json again and exit (no checkpoint, no rollouts)")
    args = parser.parse_args(argv)
    if args.figure_only:
        return _figure_only(args.json)
    # imported once the options are parsed: --help, a bad option and --figure-only answer before torch loads
    from evo_opt.policy.checkpoint import CheckpointError, load_policy
    from evo_opt.search.fidelity import BANK_SEED_START, ObservationBank
    from evo_opt.search.redundancy import redundancy_prior
    from evo_opt.sim.evaluate import default_batch_size

    use_threads(args.threads)
    try:
        policy = load_policy(args.checkpoint)
        task = policy.source.task or "pusht"
        if not 1 <= args.m <= policy.config.num_inference_steps:
            raise ValueError(f"--m {args.m} is outside [1, {policy.config.num_inference_steps}]")
        searched = searched_rows(args.from_study, policy.source) if args.from_study else None
        protocol = QUICK | {"n_episodes": args.quick_episodes, "workers": args.workers,
                            "batch_size": args.batch_size or default_batch_size(get_task(task), args.quick_episodes)}
        kept = [] if args.from_study else _kept_rows(args, task, protocol)
    except (CheckpointError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    if kept:
        print(f"going on from {args.json}: {len(kept)} of {args.schedules} schedules kept")
    bank = ObservationBank.record(policy, task, args.bank_episodes, BANK_SEED_START)
    if searched is not None:
        for row in tqdm(searched, desc="open-loop errors", disable=None):  # each on its own lattice
            row["openloop_error"] = bank.error(policy, Schedule.from_items(row["items"], policy.config.n_layer, row["n_steps"]))
        result = _result(args, task, len(bank.obs), searched)
        write_json(args.json, result)
        _report(result, "searched schedules", args.json)
        return 0
    prior = redundancy_prior(policy, task, metrics=("cosine",), n_episodes=2, max_queries=16)["cosine"]
    save = lambda rows: write_json(args.json, _result(args, task, len(bank.obs), rows, protocol))  # a rerun goes on
    try:
        rows = drawn_rows(policy, task, bank, prior, protocol, args.m, args.schedules, args.seed, kept, save)
    except ValueError as exc:
        print(f"error: --json {args.json} {exc}", file=sys.stderr)
        return 2
    _report(_result(args, task, len(bank.obs), rows, protocol), f"schedules (K = {3 * policy.config.n_layer * args.m})", args.json)
    return 0


def _figure_only(path) -> int:
    try:
        result = json.loads(path.read_text())
        if not isinstance(result, dict) or not result.get("rows") or not {"task", "n", "spearman"} <= result.keys():
            raise ValueError("it holds no probe's schedules")
    except (OSError, ValueError) as exc:  # missing, not JSON, or empty
        print(f"error: --json {path} is not an open-loop probe ({exc})", file=sys.stderr)
        return 2
    _report(result, "schedules", path)
    return 0


def _kept_rows(args, task: str, protocol: dict) -> list[dict]:
    """The rows of an earlier run of this probe in ``--json`` (same checkpoint path, budget, seed, bank and quick
    protocol), to go on from; none if the file is absent. A file of another probe is an error: it is not overwritten."""
    path = Path(args.json)
    if not path.is_file():
        return []
    earlier = json.loads(path.read_text())
    same = {"checkpoint": args.checkpoint, "task": task, "m": args.m, "seed": args.seed, "bank_episodes": args.bank_episodes, "quick": protocol}
    differ = [k for k, v in same.items() if earlier.get(k) != v]
    if differ:
        raise ValueError(f"--json {path} holds a probe with other {', '.join(differ)}; give another file or remove it")
    return earlier["rows"]


def _report(result: dict, what: str, json_path) -> None:
    """The Spearman table on stdout and the figure beside the JSON."""
    print(f"| {what} | n | Spearman (open-loop error, quick score) |\n|---|---|---|")
    for name, value in result["spearman"].items():
        print(f"| {name} | {result['n'][name]} | {value:.3f} |" if value is not None else f"| {name} | {result['n'][name]} | - |")
    print("figure:", ", ".join(write_figure(openloop_figure(result), json_path.with_suffix(""))))


def _result(args, task: str, bank_size: int, rows: list[dict], quick: dict | None = None) -> dict:
    from evo_opt.search.fidelity import BANK_SEED_START  # here, not above: --help answers before torch loads

    kinds = KINDS if not args.from_study else dict.fromkeys(r["kind"] for r in rows)
    groups = {"all": rows} | {k: [r for r in rows if r["kind"] == k] for k in kinds}
    searched = ({"from_studies": args.from_study} if args.from_study else
                {"m": args.m, "seed": args.seed, "quick": quick})
    return {"checkpoint": args.checkpoint, "task": task, **searched, "bank_queries": bank_size,
            "bank_episodes": args.bank_episodes, "bank_seed_start": BANK_SEED_START,
            "n": {g: len(r) for g, r in groups.items()},
            "spearman": {g: spearman([x["openloop_error"] for x in r], [x["quick"] for x in r]) if len(r) > 2 else None
                         for g, r in groups.items()},
            "rows": rows}


if __name__ == "__main__":
    raise SystemExit(main())
