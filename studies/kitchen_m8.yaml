# Kitchen (FrankaKitchen-v1), M = 8 refreshes per unit on average (K = 8 x 24 = 192); the rest: _base.yaml.
defaults: [_base, _self_]
name: kitchen_m8
task: kitchen
checkpoint: checkpoints/kitchen
refreshes_per_unit: 8
