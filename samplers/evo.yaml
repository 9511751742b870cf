# EVO's genetic sampler with the step-aligned operators (issue 26), the default since 2026-12-22: half the
# children by column crossover and step shifts, a third of generation 0 structured (every unit at the same
# steps, by the prior's per-step profile); on Lift M = 12 it reached the target in 25 [22, 28] evaluations
# (3 seeds) where the paper's operators alone (evo_paper) took 60 [35, 60] (docs/RESULTS.md).
# The paper's settings otherwise; its reference code uses population 50, 100 generations,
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
aligned_rate: 0.5
aligned_fraction: 0.3
