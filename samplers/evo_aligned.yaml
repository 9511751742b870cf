# The evo preset under the name issue 26's ablation gave it (its studies, e.g. lift_m12-evo_aligned-s0,
# resume under this name); keep it equal to evo.yaml but for the name.
defaults: [_ga, _self_]
name: evo_aligned
aligned_rate: 0.5
aligned_fraction: 0.3
