# EVO's genetic sampler. Paper defaults; the reference code uses population 50, 100 generations,
# 30% random individuals, eps 0.005, gamma 1, crossover 0.8, mutation 0.1, tournament 3.
name: evo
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
