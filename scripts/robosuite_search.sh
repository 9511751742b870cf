#!/usr/bin/env bash
# An EVO search on a robosuite preset (default can_m8: Can at M = 8, the task where the paper shows
# fixed-interval caching collapsing), then the method comparison with EVO's schedule beside
# EfficientVLA, BAC and DDIM. One study process, two env worker processes (the preset's protocol).
#   bash scripts/robosuite_search.sh [PRESET] [extra hydra overrides]
set -euo pipefail
. "$(dirname "$0")/search_lib.sh"
preset=${1:-can_m8}; shift || true
full=docs/results/${preset%_m*}_full.json  # the policy's 3 x 50 (scripts/robosuite_policy.sh) is not run again
[ -f "$full" ] && set -- "full_result=$full" "$@"
search "$preset" evo sampler=evo "$@"
python -m evo_opt.report --study "EVO=runs/$preset-evo" --skip-methods --out "docs/results/${preset}_search"
bash "$(dirname "$0")/methods.sh" "${preset%_m*}" "${preset##*_m}"
