# Push-T, M = 10 (K = 240). The rest: _base.yaml.
defaults: [_base, _self_]
name: pusht_m10
task: pusht
checkpoint: checkpoints/pusht
refreshes_per_unit: 10
