# EVO's genetic sampler as the paper defines it: position-level operators only (what `sampler=evo` ran
# before 2026-12-22; studies made so then resume under this preset). Otherwise the evo preset.
name: evo_paper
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
aligned_rate: 0.0
aligned_fraction: 0.0
