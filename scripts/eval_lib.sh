# mean_score CHECKPOINT SCHEDULE EPISODES SEED_START: the mean score of one seed group (noise seed 0,
# one torch thread); SCHEDULE is full or anything `evaluate --schedule` takes (sourced by the scripts)
mean_score() {
    local extra=(); [ "$2" = full ] || extra=(--schedule "$2")
    OMP_NUM_THREADS=1 python -m evo_opt.evaluate --checkpoint "$1" "${extra[@]}" --episodes "$3" --groups 1 \
        --seed-start "$4" 2>&1 | tr '\r' '\n' | sed -n 's/.*mean score \([0-9.]*\).*/\1/p' | tail -1
}
