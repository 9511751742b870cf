"""``python -m evo_opt.train --demos FILE... --out DIR``: train a DP-T policy on demonstrations with Diffusion Policy's
recipe (:mod:`evo_opt.sim.train`); a run folder resumes, a recipe (conf/train/) gives its defaults."""

from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import OmegaConf

from evo_opt.common.arguments import Parser, count, device, positive_int, threads
from evo_opt.policy.diffusion import PREDICTION_TYPES, PolicyConfig
from evo_opt.sim.train import PRESETS, RECIPES, budget_steps, train


def recipe_defaults(parser, name: str) -> dict:
    """The option defaults of recipe ``name``; a name or key the parser does not know is refused in one line."""
    path = RECIPES / f"{name}.yaml"
    if not path.is_file():
        parser.error(f"argument --recipe: no recipe {name!r}; known: {', '.join(sorted(p.stem for p in RECIPES.glob('*.yaml')))}")
    values = OmegaConf.to_container(OmegaConf.load(path))
    unknown = set(values) - {a.dest for a in parser._actions}
    if unknown:
        parser.error(f"recipe {name!r} sets unknown options: {', '.join(sorted(unknown))}")
    return values


def parse_args(argv=None):
    parser = Parser(description="Train a DP-T policy on demonstrations with Diffusion Policy's recipe (on an image task's demos: "
                             "its hybrid image DP-T, encoder trained with it).")
    parser.add_argument("--recipe", help=f"a training recipe of {RECIPES.relative_to(Path(__file__).parents[1])}/: "
                                          "defaults for the options it sets")
    parser.add_argument("--demos", required=True, nargs="+", help="npz file(s) written by python -m evo_opt.demos")
    parser.add_argument("--out", required=True, help="run folder (resumes if it holds state.pt)")
    parser.add_argument("--task", default=None, help="task name if the demos do not record it")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    parser.add_argument("--crop", type=positive_int, default=None,
                        help="an image task's square centre crop (default: Diffusion Policy's, 84 of 96 and 76 of 84)")
    parser.add_argument("--steps", type=positive_int, default=20000)
    parser.add_argument("--batch-size", type=positive_int, default=256)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--weight-decay", type=float, default=1e-3)
    parser.add_argument("--p-drop-attn", type=float, default=0.3, help="decoder dropout (Diffusion Policy: 0.3)")
    parser.add_argument("--warmup", type=count, default=1000)
    parser.add_argument("--prediction-type", choices=PREDICTION_TYPES, default=None,
                        help="what the model outputs: the noise (epsilon, the default), the clean actions (sample) or the velocity (v_prediction); "
                             "with --init-from, the policy's own unless given")
    most = PolicyConfig.horizon - PolicyConfig.n_obs_steps + 1
    parser.add_argument("--n-action-steps", type=positive_int, default=PolicyConfig.n_action_steps,
                        help=f"actions executed per query, 1 to {most} (Diffusion Policy: {PolicyConfig.n_action_steps}; fewer react "
                             "sooner, at as many more queries); with --init-from, the policy's own")
    parser.add_argument("--seed", type=count, default=0)
    parser.add_argument("--threads", type=threads, default="auto", help="torch threads (auto: the cores divided by the evo_opt processes running here)")
    parser.add_argument("--device", type=device, default="cpu", help="torch device to train on, e.g. cuda (the EMA policy is exported for the CPU)")
    parser.add_argument("--log-every", type=positive_int, default=50)
    parser.add_argument("--eval-every", type=count, default=2000)
    parser.add_argument("--eval-episodes", type=count, default=20)
    parser.add_argument("--init-from", help="policy folder to fine-tune from (its size and normalizers; --preset is ignored)")
    parser.add_argument("--export", help="copy the final EMA policy folder here")
    parser.add_argument("--time-budget", type=float, metavar="SECONDS",
                        help="train as many steps as take this long at --probe-log's step time (a multiple of 500, "
                             "at least --steps; warm-up a tenth of them below 2000)")
    parser.add_argument("--probe-log", metavar="LOG_JSONL", help="a short training run's log.jsonl, for --time-budget")
    recipe, _ = parser.parse_known_args(argv)
    if recipe.recipe:
        parser.set_defaults(**recipe_defaults(parser, recipe.recipe))
    args = parser.parse_args(argv)
    if args.n_action_steps > most:
        parser.error(f"argument --n-action-steps: at most {most} (horizon {PolicyConfig.horizon}, {PolicyConfig.n_obs_steps} "
                     f"observation steps), got {args.n_action_steps}")
    if args.time_budget is not None:
        if not args.probe_log:
            parser.error("--time-budget needs --probe-log")
        args.steps = budget_steps(args.probe_log, args.time_budget, args.steps)
        args.warmup = args.warmup if args.steps >= 2000 else args.steps // 10
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        train(args)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
