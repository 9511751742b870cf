#!/usr/bin/env bash
# The ablation searches of docs/results_pusht.md on the Push-T M=8 preset, two at a time, one torch thread
# each; then the ablation table (search steps to target, evaluation hours, final 3 x 50) beside the
# EVO, Random and TPE searches of scripts/pusht_search.sh, under RESULTS (default runs/results).
#   bash scripts/pusht_ablation.sh [extra hydra overrides, e.g. study.max_evaluations=100]
set -euo pipefail
. "$(dirname "$0")/search_lib.sh"
extra=("$@")
search pusht_m8 evo_blockwise sampler=evo_blockwise "${extra[@]}" &
search pusht_m8 evo_noprior sampler=evo_paper sampler.use_prior=false "${extra[@]}" &
wait
search pusht_m8 evo_norandom sampler=evo_paper sampler.random_fraction=0 "${extra[@]}" &
search pusht_m8 evo_mse sampler=evo_paper study.prior.metric=mse "${extra[@]}" &
wait
search pusht_m8 evo_l1 sampler=evo_paper study.prior.metric=l1 "${extra[@]}" &
search pusht_m8 evo_wasserstein sampler=evo_paper study.prior.metric=wasserstein "${extra[@]}" &
wait
studies=()
for pair in "EVO=evo" "Random search=random" "TPE search=tpe" "Block-wise GA=evo_blockwise" \
            "Block-step GA without prior=evo_noprior" "EVO without random individuals=evo_norandom" \
            "EVO, MSE prior=evo_mse" "EVO, L1 prior=evo_l1" "EVO, Wasserstein prior=evo_wasserstein"; do
    dir=runs/pusht_m8-${pair#*=}
    [ -f "$dir/summary.json" ] && studies+=(--study "${pair%%=*}=$dir")
done
python -m evo_opt.report "${studies[@]}" --skip-methods --out "${RESULTS:-runs/results}/pusht_m8_ablation"
