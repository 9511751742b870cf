# What every study preset shares: a preset names its policy and states only what differs, over `defaults: [_base]`
# (Hydra's defaults list; `_robosuite` adds the robosuite protocol). Not a preset itself (names starting with `_`).
name: ???
task: ???
checkpoint: ???
# sample with DDIM at this many steps (the lattice is then B x N), as the frontier's "EVO on a DDIM lattice"; null: the policy's own DDPM steps
ddim_steps: null
refreshes_per_unit: 8
delta_acc: 0.02
# hard cap on evaluated schedules (10 generations of 30)
max_evaluations: 300
# enqueued as the first trials, whatever the sampler: "uniform" is the EfficientVLA schedule at
# this M (refreshes of all units together, every T/M steps), the best fixed-interval start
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
  # env worker processes per evaluation (0: in process); changes the noise batches, so it is part of the protocol
  env_workers: 0
prior:
  metric: cosine
  episodes: 2
  max_queries: 16
