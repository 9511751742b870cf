# Optuna's TPESampler over the index encoding.
name: tpe
encoding: index
n_startup_trials: 30
build:
  _target_: optuna.samplers.TPESampler
  n_startup_trials: ${..n_startup_trials}
  seed: ${seed}
