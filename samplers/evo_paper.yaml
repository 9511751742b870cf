# EVO's genetic sampler as the paper defines it: position-level operators only (what `sampler=evo` ran
# before 2026-12-22; studies made so then resume under this preset). Otherwise the evo preset.
defaults: [_ga, _self_]
name: evo_paper
aligned_rate: 0.0
aligned_fraction: 0.0
