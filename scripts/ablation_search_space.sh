#!/usr/bin/env bash
# Issue 43's ablation of the search space on one rung (docs/search.md): the paper's GA (evo_paper) and the shared step
# set as a two-parameter warp searched by CMA-ES (warp_cmaes, item 1), each without and with the open-loop screen's
# multi-fidelity seeds (VARIANT screen, item 2), 3 search seeds each, under the frontier's rule (acceptance=paper),
# each search stopping at its first accepted schedule (scripts/to_target.sh; its table per variant under RESULTS).
#   RESULTS=docs/results bash scripts/ablation_search_space.sh PRESET M CAP    e.g. pusht_v_m8 16 40, lift_m10 12 60
# SAMPLERS (default "evo_paper warp_cmaes"), SEEDS and ROWS as in scripts/to_target.sh; SCREEN: the screen's draws (200).
set -euo pipefail
preset=$1 m=$2 cap=$3
export SAMPLERS=${SAMPLERS:-evo_paper warp_cmaes}
bash scripts/to_target.sh "$preset" "$m" "$cap" acceptance=paper
VARIANT=screen bash scripts/to_target.sh "$preset" "$m" "$cap" acceptance=paper openloop.screen="${SCREEN:-200}"
