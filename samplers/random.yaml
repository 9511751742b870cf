# Optuna's RandomSampler over the index encoding (K - B integer slots).
name: random
encoding: index
