# The evo preset under the name issue 26's ablation gave it (its studies, e.g. lift_m12-evo_aligned-s0,
# resume under this name); keep it equal to evo.yaml but for the name.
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
