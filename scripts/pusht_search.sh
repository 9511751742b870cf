#!/usr/bin/env bash
# The search results of docs/search.md: a Push-T M=8 preset (PRESET, default pusht_m8) searched by
# EVO and, with the same budget (the preset's max_evaluations), by Optuna's RandomSampler and
# TPESampler. The three searches run at once, one torch thread each, on the 2-core machine; logs and
# wall times in runs/, the tables under RESULTS (default runs/results).
#   [PRESET=pusht_sample_m8] bash scripts/pusht_search.sh [extra hydra overrides]
set -euo pipefail
. "$(dirname "$0")/search_lib.sh"
preset=${PRESET:-pusht_m8}
search "$preset" evo sampler=evo_paper "$@" &
search "$preset" random sampler=random "$@" &
search "$preset" tpe sampler=tpe "$@" &
wait
# the sampler comparison table and the search trajectories
python -m evo_opt.report --study EVO=runs/$preset-evo --study "Random search=runs/$preset-random" \
    --study "TPE search=runs/$preset-tpe" --skip-methods --out "${RESULTS:-runs/results}/${preset}_search"
