"""Wall-clock latency of ``predict_action``, following the paper's protocol.

Batch 1; per process 10 warm-up then 50 timed calls of the uncached policy and of the cached
one (same process, same observation, alternating which goes first per process); 3 fresh
processes; CUDA is synchronised around each call when the policy runs on a GPU. Prints mean
and median ms, Hz, and the speedup of the cached policy vs the uncached one.

    python -m evo_opt.latency --random-k 192            # paper-size DP-T, random K=192 schedule
    python -m evo_opt.latency --task pusht_image --schedule uniform:8   # the paper-size hybrid image DP-T
    python -m evo_opt.latency --checkpoint checkpoints/pusht --schedule best.json --json out.json
    python -m evo_opt.latency --checkpoint checkpoints/pusht --ddim-steps 8   # the "fewer steps" peer instead
    python -m evo_opt.latency --checkpoint checkpoints/lift --ddim-steps 16 \
        --schedule docs/results/lift_frontier/frontier.json#evo_ddim:M8     # a schedule on the DDIM-16 lattice
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from evo_opt.policy.cache import apply_schedule, remove_schedule
from evo_opt.policy.checkpoint import load_policy
from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
from evo_opt.policy.flops import encoder_flops, reference_flops, schedule_flops
from evo_opt.policy.schedule import Schedule, ScheduleError
from evo_opt.policy.vision import hybrid_fields
from evo_opt.sim.tasks import get_task


def time_calls(policy, obs: dict, warmup: int, iters: int, device: str) -> list[float]:
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    generator = torch.Generator(device=device).manual_seed(0)
    for _ in range(warmup):
        policy.predict_action(obs, generator=generator)
    times = []
    for _ in range(iters):
        sync()
        start = time.perf_counter()
        policy.predict_action(obs, generator=generator)
        sync()
        times.append((time.perf_counter() - start) * 1e3)
    return times


def policy_and_schedule(args):
    """The policy and schedule an invocation times (--checkpoint or the paper-size DP-T; --schedule, --ddim-steps or a
    random one), checked: a ScheduleError, CheckpointError or ValueError before any timing."""
    if args.checkpoint:
        policy = load_policy(args.checkpoint)
    else:
        torch.manual_seed(0)  # weights do not change the cost; fixed for repeatability
        task = get_task(args.task) if args.task else None  # an image task: the paper-size hybrid DP-T
        config = PolicyConfig(**hybrid_fields(task and task.obs_shapes, task.obs_dim if task else args.obs_dim),
                              action_dim=args.action_dim)
        policy = DiffusionPolicy.build(config).eval()
    c = policy.config
    if args.ddim_steps > c.num_inference_steps:
        raise ValueError(f"--ddim-steps {args.ddim_steps}: expected 0 to the policy's {c.num_inference_steps} steps")
    if args.schedule:  # a generated one on the DDIM lattice of --ddim-steps; a file or frontier point on its own
        schedule = Schedule.from_spec(args.schedule, c.n_layer, args.ddim_steps or c.num_inference_steps)
        if args.ddim_steps and schedule.n_steps != args.ddim_steps:
            raise ScheduleError(f"the schedule's lattice has {schedule.n_steps} steps, --ddim-steps {args.ddim_steps}")
        policy.lattice_scheduler(schedule)
    elif args.ddim_steps:
        return policy, None
    else:
        schedule = Schedule.random(args.random_k, np.random.default_rng(args.seed), c.n_layer, c.num_inference_steps)
    return policy, schedule


def worker(args) -> dict:
    if args.threads:
        torch.set_num_threads(args.threads)
    policy, schedule = policy_and_schedule(args)
    policy.to(args.device)
    obs = policy.example_observation(1, torch.Generator().manual_seed(1))  # a hybrid's images too: its encoder is timed
    runs = {}
    order = ["uncached", "cached"] if args.process_index % 2 == 0 else ["cached", "uncached"]
    for name in order:
        fast = policy.with_ddim(args.ddim_steps) if name == "cached" and args.ddim_steps and schedule is None else policy
        if name == "cached" and schedule is not None:
            apply_schedule(fast, schedule)
        runs[name] = time_calls(fast, obs, args.warmup, args.iters, args.device)
        remove_schedule(fast)
    return {"threads": torch.get_num_threads(), **runs}


def summarize(results: list[dict], policy_cfg, schedule, ddim_steps: int | None = None) -> dict:
    """Timings and FLOPs of the fast policy (a schedule, DDIM with fewer steps, or a schedule on a DDIM
    lattice) against full precision."""
    full = reference_flops(policy_cfg)
    if schedule is None:
        fast = reference_flops(replace(policy_cfg, num_inference_steps=ddim_steps) if ddim_steps else policy_cfg)
    else:
        fast = schedule_flops(policy_cfg, schedule)  # on the schedule's lattice
    costs = {"gflops_uncached": full / 1e9, "gflops_cached": fast / 1e9, "flops_ratio": full / fast,
             "gflops_encoder": encoder_flops(policy_cfg) / 1e9}  # in both: a hybrid's encoder, once per query
    if ddim_steps:
        costs["ddim_steps"] = ddim_steps
    if schedule is not None:
        costs.update(k=schedule.k, mean_refreshes=schedule.mean_refreshes, lattice=schedule.lattice_name(policy_cfg.num_inference_steps))
    out = {"processes": len(results), "threads": results[0]["threads"], **costs}
    for name in ("uncached", "cached"):
        per_process = [statistics.mean(r[name]) for r in results]
        all_calls = [t for r in results for t in r[name]]
        out[name] = {
            "mean_ms": statistics.mean(all_calls),
            "median_ms": statistics.median(all_calls),
            "per_process_mean_ms": per_process,
            "hz": 1e3 / statistics.mean(all_calls),
        }
    out["speedup_mean"] = out["uncached"]["mean_ms"] / out["cached"]["mean_ms"]
    out["speedup_median"] = out["uncached"]["median_ms"] / out["cached"]["median_ms"]
    out["speedup_per_process"] = [u / c for u, c in zip(out["uncached"]["per_process_mean_ms"], out["cached"]["per_process_mean_ms"])]
    return out
