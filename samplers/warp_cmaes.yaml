# The shared step set as a two-parameter monotone warp of the uniform schedule (samplers/encodings.py,
# warp_steps; a = b = 1 is EfficientVLA's uniform schedule), searched by Optuna's CMA-ES.
name: warp_cmaes
encoding: warp
n_startup_trials: 4
build:
  _target_: optuna.samplers.CmaEsSampler
  n_startup_trials: ${..n_startup_trials}
  seed: ${seed}
