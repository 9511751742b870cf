# Push-T, M = 24 refreshes per unit on average (K = 24 x 24 = 576), the embedded default (`python -m evo_opt.run`):
# the cheapest rung of the shipped policy's frontier where a schedule holds the target (docs/RESULTS.md), so the
# search ends with an accepted schedule within minutes on 2 cores.
name: pusht_m24
task: pusht
checkpoint: checkpoints/pusht
# sample with DDIM at this many steps (the lattice is then B x N), as the frontier's "EVO on a DDIM lattice"; null: the policy's own DDPM steps
ddim_steps: null
refreshes_per_unit: 24
delta_acc: 0.02
# hard cap on evaluated schedules: under the paired acceptance (the default) each screens on up to 50 paired
# episodes and a certificate spends up to 300, so 20 keep the main job within 15 min on 2 cores (docs/acceptance.md)
max_evaluations: 20
# enqueued as the first trials, whatever the sampler: "uniform" is the EfficientVLA schedule at
# this M (refreshes of all units together, every T/M steps), the best fixed-interval start
seed_schedules: [uniform]
# verify the first N seed schedules formally, whatever their quick score (the frontier's rungs do,
# for the seed descended from the rung above)
verify_seeds: 1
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
