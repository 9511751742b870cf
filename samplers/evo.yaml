# EVO's genetic sampler with the step-aligned operators (issue 26), the default since 2026-12-22: half the
# children by column crossover and step shifts, a third of generation 0 structured (every unit at the same
# steps, by the prior's per-step profile); on Lift M = 12 it reached the target in 25 [22, 28] evaluations
# (3 seeds) where the paper's operators alone (evo_paper) took 60 [35, 60] (docs/results_frontiers.md).
defaults: [_ga, _self_]
name: evo
aligned_rate: 0.5
aligned_fraction: 0.3
