# Optuna's RandomSampler over the index encoding (K - B integer slots).
name: random
encoding: index
build:
  _target_: optuna.samplers.RandomSampler
  seed: ${seed}
