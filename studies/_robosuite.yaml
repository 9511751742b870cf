# The robosuite tasks' protocol over _base: stepping dominates, so two env worker processes, 10 envs refilled as
# episodes end (both change the noise batches, so they are part of the protocol).
defaults: [_base, _self_]
protocol:
  env_workers: 2
  batch_size: 10
