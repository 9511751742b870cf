#!/usr/bin/env bash
# Quick-protocol scores (20 episodes, seeds 300000.., noise seed 0, one torch thread) of a few cache
# schedules on Push-T policies that differ in what the model predicts (docs/pusht.md, section 5):
# K = 24 (every unit computed at the first step only), 48 and 192, fixed-interval and random.
#   bash scripts/prediction_type_probe.sh [checkpoint ...]     # prints a Markdown table
set -euo pipefail
checkpoints=("$@")
[ ${#checkpoints[@]} -gt 0 ] || checkpoints=(checkpoints/pusht checkpoints/pusht_sample checkpoints/pusht_v)
schedules=(full uniform:1 uniform:2 random:48:0 uniform:8 random:192:0 random:192:1)
. "$(dirname "$0")/eval_lib.sh"
printf '| schedule |'; for c in "${checkpoints[@]}"; do printf ' `%s` |' "$c"; done; echo
printf '|---|'; for c in "${checkpoints[@]}"; do printf -- '---|'; done; echo
for s in "${schedules[@]}"; do
    printf '| %s |' "$s"
    for c in "${checkpoints[@]}"; do printf ' %s |' "$(mean_score "$c" "$s" 20 300000)"; done
    echo
done
