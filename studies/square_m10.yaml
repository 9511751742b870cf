# robosuite Square (NutAssemblySquare), M = 10 refreshes per unit on average (K = 10 x 24 = 240); the rest: _robosuite.yaml, _base.yaml.
defaults: [_robosuite, _self_]
name: square_m10
task: square
checkpoint: checkpoints/square
refreshes_per_unit: 10
