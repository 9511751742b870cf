# Push-T, M = 8 (K = 192) on the sample-prediction policy checkpoints/pusht_sample (the model outputs clean actions,
# not noise; docs/pusht.md, section 5), with no seed schedule, so each sampler starts from its own first schedules.
# On this policy any schedule keeps the full score (even K = 24), so every sampler's first schedule is accepted
# (docs/search.md): a record of that finding, not a benchmark of samplers. The rest: _base.yaml.
defaults: [_base, _self_]
name: pusht_sample_m8
task: pusht
checkpoint: checkpoints/pusht_sample
seed_schedules: []
refreshes_per_unit: 8
