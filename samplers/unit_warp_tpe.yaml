# Two levels (issue 43): the shared warp of the step set, plus one deviation per unit from M refreshes
# (within M +- M/2, balanced to the same K), each unit on the same warp; Optuna's multivariate TPE.
name: unit_warp_tpe
encoding: unit_warp
n_startup_trials: 12
multivariate: true
build:
  _target_: optuna.samplers.TPESampler
  n_startup_trials: ${..n_startup_trials}
  multivariate: ${..multivariate}
  seed: ${seed}
