"""What storing one trial's schedule costs in SQLite, per encoding (no rollouts: a constant objective).

    python benchmarks/encoding_cost.py --trials 10

For each way a schedule reaches storage: the GA sampler's user attribute (K ints), Optuna's
RandomSampler / TPESampler over the index encoding (K - B int params) and the priority encoding
(B*T - B float params), it times ``study.optimize`` on a fresh SQLite file and prints the median
seconds per trial.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import optuna

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evo_opt.policy.schedule import Schedule  # noqa: E402
from evo_opt.samplers.encodings import IndexEncoding, PriorityEncoding  # noqa: E402
from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler  # noqa: E402

N_LAYERS, N_STEPS, K = 8, 100, 192
N_ITEMS, REQUIRED = 3 * N_LAYERS * N_STEPS, Schedule.required_items(N_LAYERS, N_STEPS)


def time_per_trial(sampler, schedule_of, n_trials: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        study = optuna.create_study(storage=f"sqlite:///{tmp}/b.db", direction="maximize", sampler=sampler)
        times = []

        def objective(trial):
            items = schedule_of(trial)
            trial.set_user_attr("items", items)
            return 0.0

        def timer(study, trial):
            times.append(time.perf_counter())

        start = time.perf_counter()
        study.optimize(objective, n_trials=n_trials, callbacks=[timer])
        steps = [b - a for a, b in zip([start] + times[:-1], times)]
        return statistics.median(steps)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    index, priority = IndexEncoding(N_ITEMS, K, REQUIRED), PriorityEncoding(N_ITEMS, K, REQUIRED)
    ga = FixedCardinalityGASampler(n_items=N_ITEMS, k=K, required=REQUIRED, seed=0)
    rows = [
        ("GA sampler, user attr", 0, ga, lambda t: t.user_attrs[ga.items_attr]),
        ("Random + index encoding", index.n_params, optuna.samplers.RandomSampler(seed=0), index.suggest),
        ("TPE + index encoding", index.n_params, optuna.samplers.TPESampler(seed=0, n_startup_trials=3), index.suggest),
        ("Random + priority encoding", priority.n_params, optuna.samplers.RandomSampler(seed=0), priority.suggest),
        ("TPE + priority encoding", priority.n_params, optuna.samplers.TPESampler(seed=0, n_startup_trials=3), priority.suggest),
    ]
    print(f"| schedule in storage (K={K}, {args.trials} trials, SQLite) | params per trial | median s / trial |")
    print("|---|---|---|")
    for name, n_params, sampler, fn in rows:
        print(f"| {name} | {n_params} | {time_per_trial(sampler, fn, args.trials):.3f} |", flush=True)


if __name__ == "__main__":
    main()
