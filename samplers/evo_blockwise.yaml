# Ablation: the same GA with exactly M refreshes per unit (per-block budget).
name: evo_blockwise
population_size: 30
n_elites: 10
tournament_size: 3
crossover_prob: 0.8
mutation_prob: 0.1
random_fraction: 0.3
prior_eps: 0.005
prior_gamma: 1.0
use_prior: true
block_wise: true
