#!/usr/bin/env bash
# Scores of schedules on one policy under one protocol (noise seed 0, one torch thread), as a
# Markdown table; two evaluations at a time. Quoted in docs/search.md.
#   [EPISODES=50] [SEED_START=200000] bash scripts/schedule_table.sh CHECKPOINT SCHEDULE...
# SCHEDULE: full, uniform:M, steps:t1,t2,..., random:K[:seed] or a schedule file.
set -euo pipefail
checkpoint=$1; shift
episodes=${EPISODES:-50}; seed_start=${SEED_START:-200000}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
. "$(dirname "$0")/eval_lib.sh"
i=0
for s in "$@"; do
    mean_score "$checkpoint" "$s" "$episodes" "$seed_start" > "$tmp/$i" &
    i=$((i + 1))
    (( i % 2 == 0 )) && wait
done
wait
echo "| schedule (\`$checkpoint\`, $episodes episodes from seed $seed_start) | score |"
echo "|---|---|"
i=0
for s in "$@"; do echo "| $s | $(cat "$tmp/$i") |"; i=$((i + 1)); done
