# Optuna's TPESampler over the index encoding.
name: tpe
encoding: index
n_startup_trials: 30
