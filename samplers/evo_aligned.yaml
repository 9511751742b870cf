# EVO with the step-aligned operators (issue 26): half the children by column crossover and step
# shifts, a third of generation 0 structured (every unit at the same steps, by the prior's per-step
# profile). Otherwise the evo preset.
name: evo_aligned
population_size: 30
n_elites: 10
tournament_size: 3
crossover_prob: 0.8
mutation_prob: 0.1
random_fraction: 0.3
prior_eps: 0.005
prior_gamma: 1.0
use_prior: true
block_wise: false
aligned_rate: 0.5
aligned_fraction: 0.3
