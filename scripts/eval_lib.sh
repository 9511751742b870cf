# mean_score CHECKPOINT SCHEDULE EPISODES SEED_START: the mean score of one seed group (noise seed 0,
# one torch thread); SCHEDULE is full or anything `evaluate --schedule` takes (sourced by the scripts)
mean_score() {
    local extra=(); [ "$2" = full ] || extra=(--schedule "$2")
    OMP_NUM_THREADS=1 python -m evo_opt.evaluate --checkpoint "$1" "${extra[@]}" --episodes "$3" --groups 1 \
        --seed-start "$4" 2>&1 | tr '\r' '\n' | sed -n 's/.*mean score \([0-9.]*\).*/\1/p' | tail -1
}

# ship_policy RUN NAME: ship a training run's EMA policy as checkpoints/NAME, its training log in
# checkpoints/NAME_train (the state stays in RUN: training resumes from there), then the policy's
# full-precision 3 x 50 on the test seeds in docs/results/NAME_full.json
ship_policy() {
    mkdir -p "checkpoints/$2" "checkpoints/$2_train"
    cp "$1"/ema/* "checkpoints/$2/"
    cp "$1"/log.jsonl "checkpoints/$2_train/"
    python -m evo_opt.evaluate --checkpoint "checkpoints/$2" --episodes 50 --groups 3 --workers 2 \
        --out "docs/results/$2_full.json"
}
