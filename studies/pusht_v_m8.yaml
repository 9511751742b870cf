# Push-T, M = 8 (K = 192) on the v-prediction policy checkpoints/pusht_v (the model outputs the
# velocity, diffusers' v-prediction; docs/pusht.md, section 5), with no seed schedule, so each
# sampler starts from its own first schedules.
name: pusht_v_m8
task: pusht
checkpoint: checkpoints/pusht_v
# sample with DDIM at this many steps (the lattice is then B x N), as the frontier's "EVO on a DDIM lattice"; null: the policy's own DDPM steps
ddim_steps: null
refreshes_per_unit: 8
delta_acc: 0.02
# hard cap on evaluated schedules (10 generations of 30)
max_evaluations: 300
seed_schedules: []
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
  # env worker processes per evaluation (0: in process); changes the noise batches, so it is part of the protocol
  env_workers: 0
prior:
  metric: cosine
  episodes: 2
  max_queries: 16
