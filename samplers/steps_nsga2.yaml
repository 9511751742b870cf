# A GA on step sets (issue 43): Optuna's NSGA-II over the steps encoding, one shared step set of M - 1 steps
# beyond step 0 (every unit refreshes at the same steps); its crossover and mutation act on steps, not positions.
name: steps_nsga2
encoding: steps
population_size: 20
build:
  _target_: optuna.samplers.NSGAIISampler
  population_size: ${..population_size}
  seed: ${seed}
