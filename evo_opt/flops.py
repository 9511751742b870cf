"""``python -m evo_opt.flops [--checkpoint DIR | --task NAME] [--schedule SPEC]``: GFLOPs per action query, uncached
and under a cache schedule (:mod:`evo_opt.policy.flops`)."""

from evo_opt.common.arguments import Parser, positive_int
from evo_opt.policy.flops import encoder_flops, flops_report
from evo_opt.policy.schedule import Schedule, ScheduleError
from evo_opt.policy.schedule_formats import SPEC_HELP
from evo_opt.sim.tasks import get_task


def main(argv=None) -> int:
    """``python -m evo_opt.flops [--checkpoint DIR | --task NAME] [--schedule SPEC]`` (SPEC as ``evaluate --schedule``)"""
    import json
    import sys

    # imported here: flops loads without torch, so the commands importing it start fast
    from evo_opt.policy.checkpoint import CheckpointError, load_policy
    from evo_opt.policy.diffusion import PolicyConfig
    from evo_opt.policy.vision import hybrid_fields

    parser = Parser(description="GFLOPs per action query, uncached vs a cache schedule.")
    parser.add_argument("--checkpoint", help="policy folder (default: paper-size DP-T)")
    parser.add_argument("--task", help="without --checkpoint: the paper-size DP-T observing this task (an image task's: "
                                       "the hybrid image DP-T at Diffusion Policy's crop)")
    parser.add_argument("--action-dim", type=positive_int, default=2, help="without --checkpoint")
    parser.add_argument("--schedule", default="uniform:8", help=SPEC_HELP + " (default uniform:8)")
    parser.add_argument("--batch", type=positive_int, default=1)
    args = parser.parse_args(argv)
    try:
        if args.checkpoint:
            cfg = load_policy(args.checkpoint).config
        else:
            task = get_task(args.task) if args.task else None
            cfg = PolicyConfig(**hybrid_fields(task and task.obs_shapes, task.obs_dim if task else 18), action_dim=args.action_dim)
        schedule = Schedule.from_spec(args.schedule, cfg.n_layer, cfg.num_inference_steps)
        schedule.solver_on(cfg.n_layer, cfg.num_inference_steps)  # it runs on the policy as loaded
    except (CheckpointError, ScheduleError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report = flops_report(cfg, schedule, args.batch) | {"gflops_encoder": encoder_flops(cfg, args.batch) / 1e9}
    print(json.dumps(report | {"lattice": schedule.lattice_name(cfg.num_inference_steps), "unit_counts": schedule.unit_counts()}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
