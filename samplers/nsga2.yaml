# Optuna's stock NSGAIISampler over the index encoding.
name: nsga2
encoding: index
population_size: 30
