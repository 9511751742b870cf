# The shared step set as a two-parameter monotone warp (as warp_cmaes), searched by Optuna's multivariate TPE.
name: warp_tpe
encoding: warp
n_startup_trials: 8
multivariate: true
build:
  _target_: optuna.samplers.TPESampler
  n_startup_trials: ${..n_startup_trials}
  multivariate: ${..multivariate}
  seed: ${seed}
