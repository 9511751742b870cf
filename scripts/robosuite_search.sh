#!/usr/bin/env bash
# An EVO search on a robosuite preset (default can_m8: Can at M = 8, the task where the paper shows
# fixed-interval caching collapsing), then the method comparison at the search's budget with its
# schedule beside EfficientVLA, BAC and DDIM (report --run). One study process, two env worker
# processes (the preset's protocol). Outputs under RESULTS (default runs/results).
#   [FULL=docs/results/can_full.json] bash scripts/robosuite_search.sh [PRESET] [extra hydra overrides]
# FULL: the policy's 3 x 50 made before (scripts/robosuite_policy.sh), used instead of running it again.
# STRESS: episodes per unit of the single-unit stress test (default 10; 0 skips it).
set -euo pipefail
. "$(dirname "$0")/search_lib.sh"
preset=${1:-can_m8}; shift || true
results=${RESULTS:-runs/results}
search "$preset" evo sampler=evo_paper ${FULL:+"full_result=$FULL"} "$@"
python -m evo_opt.report --study "EVO=runs/$preset-evo" --skip-methods --out "$results/${preset}_search"
python -m evo_opt.report --run "runs/$preset-evo" ${FULL:+--full-result "$FULL"} --stress-episodes "${STRESS:-10}" \
    --time-latency --out "$results/${preset}_methods"
