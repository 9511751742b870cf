# robosuite Can (PickPlaceCan), M = 8 refreshes per unit on average (K = 8 x 24 = 192); the rest: _robosuite.yaml, _base.yaml.
defaults: [_robosuite, _self_]
name: can_m8
task: can
checkpoint: checkpoints/can
refreshes_per_unit: 8
