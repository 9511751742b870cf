#!/usr/bin/env bash
# The method comparison of docs/RESULTS.md for one task at one M: final-protocol scores (3 x 50) of
# full precision, EfficientVLA, BAC, EVO's searched schedule (when its search has run) and DDIM at
# matched FLOPs, the schedule table, the single-unit stress test; then the paper's latency
# protocol for each method.
#   bash scripts/methods.sh pusht 8    (after bash scripts/pusht_search.sh)
#   bash scripts/methods.sh lift 8     (EVO's row once runs/lift_m8-evo/best_schedule.json exists)
#   EVO=docs/results/pusht_dart_m8_methods/schedule_evo.json bash scripts/methods.sh pusht_dart 8
# The first argument names a policy folder under checkpoints/ (the shipped one of a task: its name);
# EVO overrides where the searched schedule is read.
# Env workers: WORKERS (default: report's, 0 for Push-T, 2 for robosuite, whose stepping dominates). Episodes per
# unit of the stress test: STRESS (default 10; 0 skips it: its schedules leave 23 of 24 units uncached, so
# on robosuite it costs about as much as 24 x STRESS uncached episodes).
set -euo pipefail
policy=${1:?policy}; m=${2:?M}
ckpt=checkpoints/$policy
given=()
evo=${EVO:-runs/${policy}_m${m}-evo/best_schedule.json}  # Random and TPE: the sampler table of docs/search.md
[ -f "$evo" ] && given+=(--schedule "EVO=$evo")
# the policy's own 3 x 50 evaluation (scripts/robosuite_policy.sh, docs/pusht.md), if it matches, is not run again
full=docs/results/${policy}_full.json
[ -f "$full" ] && given+=(--full-result "$full")
[ -n "${WORKERS:-}" ] && given+=(--workers "$WORKERS")
# then the wall clock of every method: batch 1, 10 warm-up + 50 timed calls x 3 fresh processes, one thread
python -m evo_opt.report --checkpoint "$ckpt" --m "$m" "${given[@]}" --stress-episodes "${STRESS:-10}" --time-latency \
    --out "docs/results/${policy}_m${m}_methods"
