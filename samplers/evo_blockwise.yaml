# Ablation: the same GA with exactly M refreshes per unit (per-block budget).
defaults: [_ga, _self_]
name: evo_blockwise
block_wise: true
