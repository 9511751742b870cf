#!/usr/bin/env bash
# The search results of docs/search.md: the Push-T M=8 preset searched by EVO and, with the same
# budget (the preset's max_evaluations), by Optuna's RandomSampler and TPESampler. The three
# searches run at once, one torch thread each, on the 2-core machine; logs and wall times in runs/.
#   bash scripts/pusht_search.sh [extra hydra overrides]
set -euo pipefail
. "$(dirname "$0")/search_lib.sh"
search pusht_m8 evo sampler=evo "$@" &
search pusht_m8 random sampler=random "$@" &
search pusht_m8 tpe sampler=tpe "$@" &
wait
# the sampler comparison table and the search trajectories
python -m evo_opt.report --study EVO=runs/pusht_m8-evo --study "Random search=runs/pusht_m8-random" \
    --study "TPE search=runs/pusht_m8-tpe" --skip-methods --out docs/results/pusht_m8_search
