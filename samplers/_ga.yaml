# What EVO's genetic samplers share: the paper's settings (its reference code uses population 50, 100 generations,
# 30% random individuals, eps 0.005, gamma 1, crossover 0.8, mutation 0.1, tournament 3), and how the sampler is built
# (`build`, by hydra.utils.instantiate with the study's lattice, K and prior). Not a sampler itself (a name starting
# with `_`): evo, evo_paper, evo_aligned and evo_blockwise compose over it with `defaults: [_ga, _self_]`.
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
build:
  _target_: evo_opt.samplers.fixed_cardinality.FixedCardinalityGASampler
  _partial_: true  # the lattice, K and the prior come from the study
  population_size: ${..population_size}
  n_elites: ${..n_elites}
  tournament_size: ${..tournament_size}
  crossover_prob: ${..crossover_prob}
  mutation_prob: ${..mutation_prob}
  random_fraction: ${..random_fraction}
  prior_eps: ${..prior_eps}
  prior_gamma: ${..prior_gamma}
  aligned_rate: ${oc.select:..aligned_rate,0.0}
  aligned_fraction: ${oc.select:..aligned_fraction,0.0}
  seed: ${seed}
