# ship_policy RUN NAME: ship a training run's EMA policy as POLICIES/NAME (default runs/policies), its
# training log in POLICIES/NAME_train (the state stays in RUN: training resumes from there), then the
# policy's full-precision 3 x 50 on the test seeds in RESULTS/NAME_full.json (default runs/results).
# The shipped ones were made with POLICIES=checkpoints RESULTS=docs/results.
ship_policy() {
    local policies=${POLICIES:-runs/policies} results=${RESULTS:-runs/results}
    mkdir -p "$policies/$2" "$policies/$2_train" "$results"
    cp "$1"/ema/* "$policies/$2/"
    cp "$1"/log.jsonl "$policies/$2_train/"
    python -m evo_opt.evaluate --checkpoint "$policies/$2" --episodes 50 --groups 3 --workers 2 \
        --out "$results/$2_full.json"
}
