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
