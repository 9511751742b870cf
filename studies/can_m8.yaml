# robosuite Can (PickPlaceCan), M = 8 refreshes per unit on average (K = 8 x 24 = 192).
name: can_m8
task: can
checkpoint: checkpoints/can
# sample with DDIM at this many steps (the lattice is then B x N), as the frontier's "EVO on a DDIM lattice"; null: the policy's own DDPM steps
ddim_steps: null
refreshes_per_unit: 8
delta_acc: 0.02
# hard cap on evaluated schedules (10 generations of 30)
max_evaluations: 300
# the EfficientVLA schedule at this M as the first trial, whatever the sampler
seed_schedules: [uniform]
# verify the first N seed schedules formally, whatever their quick score (the frontier's rungs do,
# for the seed descended from the rung above)
verify_seeds: 0
protocol:
  quick_episodes: 20
  quick_seed_start: 300000
  formal_episodes: 50
  formal_seed_start: 200000
  final_groups: 3
  final_episodes: 50
  noise_seed: 0
  # robosuite stepping dominates: two env worker processes, 10 envs refilled as episodes end
  # (both change the noise batches, so they are part of the protocol)
  env_workers: 2
  batch_size: 10
prior:
  metric: cosine
  episodes: 2
  max_queries: 16
