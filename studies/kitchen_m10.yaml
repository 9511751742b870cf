# Kitchen (FrankaKitchen-v1), M = 10 refreshes per unit on average (K = 10 x 24 = 240); the rest: _base.yaml.
defaults: [_base, _self_]
name: kitchen_m10
task: kitchen
checkpoint: checkpoints/kitchen
refreshes_per_unit: 10
