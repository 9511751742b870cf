# Optuna's stock NSGAIISampler over the index encoding.
name: nsga2
encoding: index
population_size: 30
build:
  _target_: optuna.samplers.NSGAIISampler
  population_size: ${..population_size}
  seed: ${seed}
