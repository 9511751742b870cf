# A policy from scratch on the CPU: the recipe of the shipped Lift and Can policies and of
# checkpoints/square_base (scripts/robosuite_policy.sh, docs/robosuite.md); give --demos, --out and --steps.
preset: cpu
lr: 5.0e-4
warmup: 300
p_drop_attn: 0.1
threads: 1
eval_every: 2000
eval_episodes: 0
