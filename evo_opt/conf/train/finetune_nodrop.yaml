# Fine-tuning a policy (--init-from) without decoder dropout: stage 1 of the shipped Square policy
# (scripts/square_policy.sh); give --demos, --out, --init-from and --steps.
lr: 3.0e-4
warmup: 300
p_drop_attn: 0.0
threads: 1
eval_every: 2000
eval_episodes: 0
