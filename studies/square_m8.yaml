# robosuite Square (NutAssemblySquare), M = 8 refreshes per unit on average (K = 8 x 24 = 192); the rest: _robosuite.yaml, _base.yaml.
defaults: [_robosuite, _self_]
name: square_m8
task: square
checkpoint: checkpoints/square
refreshes_per_unit: 8
