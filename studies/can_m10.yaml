# robosuite Can (PickPlaceCan), M = 10 refreshes per unit on average (K = 10 x 24 = 240); the rest: _robosuite.yaml, _base.yaml.
defaults: [_robosuite, _self_]
name: can_m10
task: can
checkpoint: checkpoints/can
refreshes_per_unit: 10
