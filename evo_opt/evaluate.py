"""``python -m evo_opt.evaluate --checkpoint DIR [--schedule SPEC]``: closed-loop evaluation of a policy, uncached or
under a cache schedule on its lattice (:mod:`evo_opt.sim.evaluate`), as JSON in the style of LeRobot's eval."""

from __future__ import annotations

import sys

from evo_opt.common.arguments import MAX_EPISODE_STEPS_HELP, Parser, count, episodes, output_file, positive_int, threads
from evo_opt.common.files import write_json
from evo_opt.common.workers import use_threads
from evo_opt.policy.checkpoint import CheckpointError, load_any_policy
from evo_opt.policy.schedule import Schedule, ScheduleError
from evo_opt.policy.schedule_formats import SPEC_HELP
from evo_opt.sim.evaluate import NOISE_KINDS, evaluate, record_gif
from evo_opt.sim.tasks import check_policy_fits, get_task


def main(argv=None) -> int:
    parser = Parser(description="Closed-loop evaluation of a policy, optionally under a cache schedule.")
    parser.add_argument("--checkpoint", required=True, help="policy folder (safetensors + config.json) or a Diffusion Policy .ckpt")
    parser.add_argument("--trust-pickle", action="store_true", help="allow loading a pickled .ckpt (runs code from the file)")
    parser.add_argument("--task", default=None, help="task name (default: the checkpoint's)")
    parser.add_argument("--schedule", help=SPEC_HELP)
    parser.add_argument("--episodes", type=episodes, default=50, help="episodes per seed group")
    parser.add_argument("--groups", type=episodes, default=3, help="seed groups (mean ± std across groups)")
    parser.add_argument("--seed-start", type=count, default=None, help="first reset seed (default: task's test seeds)")
    parser.add_argument("--noise-seed", type=count, default=0)
    parser.add_argument("--noise", choices=NOISE_KINDS, default="batch",
                        help="batch: one noise stream per evaluation (the paper's); episode: each episode's from its seed "
                             "(the same episode in any batch, paired with other evaluations)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="envs in lockstep (default: the task's, e.g. 10 for robosuite; else --episodes)")
    parser.add_argument("--workers", type=count, default=0,
                        help="env worker processes (0: step the envs in this process); changes the noise batches")
    parser.add_argument("--max-episode-steps", type=positive_int, default=None, help=MAX_EPISODE_STEPS_HELP)
    parser.add_argument("--threads", type=threads, default="auto",
                        help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    parser.add_argument("--out", type=output_file, help="write the JSON result here")
    parser.add_argument("--gif", type=output_file, help="also write an animated GIF of the first --gif-episodes episodes")
    parser.add_argument("--gif-episodes", type=positive_int, default=3)
    args = parser.parse_args(argv)
    use_threads(args.threads)
    try:
        policy = load_any_policy(args.checkpoint, trust_pickle=args.trust_pickle)
        schedule = Schedule.from_spec(args.schedule, policy.config.n_layer, policy.config.num_inference_steps) if args.schedule else None
        if schedule is not None:
            policy.lattice_scheduler(schedule)  # it runs on the policy as loaded, on its own lattice
        task = args.task or policy.source.task
        if task is None:
            raise ValueError("the checkpoint names no task; pass --task")
        check_policy_fits(get_task(task), policy.config)
        result = evaluate(policy, task, args.episodes, args.groups, args.seed_start, schedule,
                          args.batch_size, args.noise_seed, workers=args.workers, max_episode_steps=args.max_episode_steps,
                          noise=args.noise)
    except (CheckpointError, ScheduleError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{result['task']}: mean score {result['mean_score']:.3f} ± {result['std_across_groups']:.3f} "
          f"(std across {args.groups} groups × {args.episodes}), success {result['success_rate']:.3f}, "
          f"K={result['schedule_k'] or 'full'}, {result['wall_time_s']:.1f} s")
    if args.out:
        result.update(checkpoint=args.checkpoint, weights_sha256=policy.source.weights_sha256)
        write_json(args.out, result)
    if args.gif:
        seeds = [e["seed"] for e in result["per_episode"][: args.gif_episodes]]
        n, gif = record_gif(policy, task, seeds, args.gif, schedule, args.noise_seed)
        print(f"wrote {gif} ({n} frames, seeds {seeds})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
