# Push-T, M = 8 (K = 192) on the v-prediction policy checkpoints/pusht_v (the model outputs the velocity, diffusers'
# v-prediction; docs/pusht.md, section 5), with no seed schedule, so each sampler starts from its own first
# schedules. The rest: _base.yaml.
defaults: [_base, _self_]
name: pusht_v_m8
task: pusht
checkpoint: checkpoints/pusht_v
seed_schedules: []
refreshes_per_unit: 8
