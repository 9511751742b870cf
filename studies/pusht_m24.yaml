# Push-T, M = 24 (K = 576), the embedded default (`python -m evo_opt.run`): the shipped policy's cheapest rung where a
# schedule holds the target (docs/RESULTS.md); 20 evaluations (each screened on up to 50 paired episodes, a
# certificate up to 300) keep the main job within 15 min on 2 cores (docs/acceptance.md). The rest: _base.yaml.
defaults: [_base, _self_]
name: pusht_m24
task: pusht
checkpoint: checkpoints/pusht
refreshes_per_unit: 24
max_evaluations: 20
verify_seeds: 1  # the uniform seed, formally at once
