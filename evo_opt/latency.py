"""``python -m evo_opt.latency [--checkpoint DIR] [--schedule SPEC | --ddim-steps N]``: wall-clock latency of
``predict_action`` by the paper's protocol (:mod:`evo_opt.analysis.latency`), uncached against cached, each timing in a
fresh process of this command."""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

import torch

from evo_opt.analysis.latency import policy_and_schedule, summarize, worker
from evo_opt.common.arguments import Parser, count, device, output_file, positive_int
from evo_opt.common.files import write_json
from evo_opt.policy.checkpoint import CheckpointError
from evo_opt.policy.schedule import ScheduleError


def main(argv=None) -> int:
    parser = Parser(description="Wall-clock latency of ``predict_action``, following the paper's protocol.")
    parser.add_argument("--checkpoint", help="policy folder (default: paper-size DP-T, random weights)")
    parser.add_argument("--schedule", help="schedule file (JSON or per-unit table), or a generated one as for evaluate: uniform:M, ...")
    parser.add_argument("--random-k", type=positive_int, default=192, help="K of a random valid schedule (if no --schedule)")
    parser.add_argument("--seed", type=count, default=0, help="seed of the random schedule")
    parser.add_argument("--ddim-steps", type=count, default=0,
                        help="time DDIM with this many steps instead (with --schedule: that schedule on its lattice)")
    parser.add_argument("--task", help="without --checkpoint: the paper-size DP-T observing this task (an image task's: "
                                       "the hybrid image DP-T, its encoder timed and counted)")
    parser.add_argument("--obs-dim", type=positive_int, default=18, help="without --checkpoint or --task")
    parser.add_argument("--action-dim", type=positive_int, default=2)
    parser.add_argument("--processes", type=positive_int, default=3)
    parser.add_argument("--warmup", type=count, default=10)
    parser.add_argument("--iters", type=positive_int, default=50)
    parser.add_argument("--threads", type=count, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--device", type=device, default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--json", type=output_file, help="write the summary here")
    parser.add_argument("--process-index", type=int, default=-1, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.process_index >= 0:  # a fresh worker process: print raw timings for the parent
        print(json.dumps(worker(args)))
        return 0
    try:  # validate inputs once, before spawning workers
        policy, schedule = policy_and_schedule(args)
    except (ScheduleError, CheckpointError, ValueError) as exc:  # ValueError: an unknown --task
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results = []
    passthrough = list(argv if argv is not None else sys.argv[1:])
    for i in range(args.processes):
        proc = subprocess.run([sys.executable, "-m", "evo_opt.latency", *passthrough, "--process-index", str(i)],
                              capture_output=True, text=True)
        if proc.returncode:
            sys.stderr.write(proc.stderr)
            return proc.returncode
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        print(f"process {i + 1}/{args.processes}: uncached {statistics.mean(results[-1]['uncached']):.1f} ms, "
              f"cached {statistics.mean(results[-1]['cached']):.1f} ms", flush=True)
    summary = summarize(results, policy.config, schedule, args.ddim_steps)
    summary.update(device=args.device, batch=1, warmup=args.warmup, iters=args.iters,
                   schedule_signature=None if schedule is None else schedule.signature())
    u, c = summary["uncached"], summary["cached"]
    print(f"device {args.device}, batch 1, {args.processes} processes x ({args.warmup} warm-up + {args.iters} timed), "
          f"torch threads {summary['threads']}")
    print(f"uncached: mean {u['mean_ms']:.1f} ms  median {u['median_ms']:.1f} ms  {u['hz']:.2f} Hz  "
          f"{summary['gflops_uncached']:.2f} GFLOP")
    fast_name = (f"DDIM {args.ddim_steps} steps" if schedule is None
                 else f"cached K={schedule.k} ({schedule.lattice_name(policy.config.num_inference_steps)})")
    print(f"{fast_name}: mean {c['mean_ms']:.1f} ms  median {c['median_ms']:.1f} ms  {c['hz']:.2f} Hz  "
          f"{summary['gflops_cached']:.2f} GFLOP")
    print(f"speedup: {summary['speedup_mean']:.2f}x (mean), {summary['speedup_median']:.2f}x (median); "
          f"FLOPs ratio {summary['flops_ratio']:.2f}x")
    if args.json:
        write_json(args.json, summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
