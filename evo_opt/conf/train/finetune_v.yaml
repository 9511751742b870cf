# Re-targeting a policy (--init-from) to v-prediction, without dropout: stage 2 of the shipped Square
# policy (scripts/square_policy.sh); lower --lr for the later stages on DART demonstrations.
prediction_type: v_prediction
lr: 3.0e-4
warmup: 200
p_drop_attn: 0.0
threads: 1
eval_every: 2000
eval_episodes: 0
