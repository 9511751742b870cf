"""Skip the rollouts of a schedule whose open-loop error is clearly worse than the current parents'.

The rollout objective reports a schedule's open-loop error (:mod:`evo_opt.search.fidelity`) as the trial's
intermediate value at step 0, before any rollout, and asks the study's pruner. This pruner, in Optuna's
idiom (keyword-only options, everything it needs read from the study), prunes when that error is above
``ratio`` times the largest error among the ``parents`` best completed trials, the schedules a GA
breeds from. Until ``parents`` trials have completed with an error, it prunes nothing. A pruned trial
costs no rollout and does not count against a search's cap (a GA generation counts completed trials).

Use it only where the open-loop error predicts the quick score (``python -m evo_opt.openloop``).

    >>> import optuna
    >>> study = optuna.create_study(direction="maximize", pruner=OpenLoopPruner(parents=2, ratio=1.5))
    >>> for value, error in [(0.9, 0.010), (0.8, 0.020), (0.1, 0.500)]:
    ...     study.add_trial(optuna.trial.create_trial(value=value, intermediate_values={0: error}))
    >>> trial = study.ask()
    >>> trial.report(0.025, 0); trial.should_prune()  # within 1.5 x the parents' worst (0.020)
    False
    >>> trial = study.ask()
    >>> trial.report(0.031, 0); trial.should_prune()
    True
"""

from __future__ import annotations

import optuna
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

ERROR_STEP = 0  # the step of the intermediate value that holds the open-loop error


class OpenLoopPruner(optuna.pruners.BasePruner):
    def __init__(self, *, parents: int = 10, ratio: float = 1.5):
        if not isinstance(parents, int) or parents < 1 or not ratio >= 1:
            raise ValueError(f"OpenLoopPruner: need parents >= 1 and ratio >= 1, got parents={parents!r}, ratio={ratio!r}")
        self.parents, self.ratio = parents, ratio

    def prune(self, study: optuna.Study, trial: FrozenTrial) -> bool:
        error = trial.intermediate_values.get(ERROR_STEP)
        if error is None:
            return False
        done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if ERROR_STEP in t.intermediate_values]
        if len(done) < self.parents:
            return False
        best = sorted(done, key=lambda t: t.value, reverse=study.direction == StudyDirection.MAXIMIZE)[: self.parents]
        return error > self.ratio * max(t.intermediate_values[ERROR_STEP] for t in best)
