# Push-T, M = 8 refreshes per unit on average (K = 8 x 24 = 192): the paper's budget (a 300-evaluation search;
# on the shipped policy no schedule reaches the target there, docs/search.md). The rest: _base.yaml.
defaults: [_base, _self_]
name: pusht_m8
task: pusht
checkpoint: checkpoints/pusht
refreshes_per_unit: 8
