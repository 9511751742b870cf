# robosuite Lift, M = 10 refreshes per unit on average (K = 10 x 24 = 240); the rest: _robosuite.yaml, _base.yaml.
defaults: [_robosuite, _self_]
name: lift_m10
task: lift
checkpoint: checkpoints/lift
refreshes_per_unit: 10
