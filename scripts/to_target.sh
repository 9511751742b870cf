#!/usr/bin/env bash
# Evaluations to target on one rung of a frontier (docs/results_frontiers.md): EVO, Random and TPE with 3 search
# seeds each, under the same cap, in one storage (q_base and the prior paid once), one search at a time with
# one torch thread, each stopping at its first accepted schedule; then the table (median and range over the
# seeds) under RESULTS (default runs/results). The searches' storage is a journal file beside their run folders
# (runs/<rung>-to-target/studies.journal; tens of MB, so not for the tree): copied to another machine, the same
# command goes on where the searches stopped (a finished search is not run again, a schedule cut off
# mid-evaluation is evaluated again).
#   RESULTS=docs/results bash scripts/to_target.sh PRESET M CAP [extra hydra overrides]   e.g. ... lift_m10 12 60
# SAMPLERS (default "evo random tpe") and SEEDS (default "0 1 2") choose the searches. VARIANT names searches run
# with the extra overrides (study <rung>-<sampler>-<VARIANT>-s<seed>, same storage, table in a VARIANT subfolder), e.g.
#   SAMPLERS=evo VARIANT=prune RESULTS=docs/results bash scripts/to_target.sh lift_m10 12 60 openloop.prune=true
# ROWS (an earlier table's ablation.json) adds the searches recorded there to the table, e.g. when their storage
# stayed on another machine and only the missing searches are run here:
#   SAMPLERS="random tpe" SEEDS=2 ROWS=docs/results/lift_m12_to_target/ablation.json RESULTS=docs/results bash scripts/to_target.sh lift_m10 12 60
set -euo pipefail
preset=$1 m=$2 cap=$3; shift 3
rung=${preset%_m*}_m$m
dir=runs/$rung-to-target out=${RESULTS:-runs/results}/${rung}_to_target
tag=${VARIANT:+-$VARIANT} table=$out${VARIANT:+/$VARIANT}
mkdir -p "$dir" "$table"
studies=()
for seed in ${SEEDS:-0 1 2}; do
    for sampler in ${SAMPLERS:-evo random tpe}; do
        study=$rung-$sampler$tag-s$seed
        /usr/bin/time -f "%e" -o "$dir/$study.wall_s" \
            python -m evo_opt.run study="$preset" study.name="$rung" study.refreshes_per_unit="$m" \
                study.max_evaluations="$cap" sampler="$sampler" seed="$seed" study_name="$study" runs_dir="$dir" \
                storage="journal:$PWD/$dir/studies.journal" final_eval=false threads=1 progress=false "$@" \
            >> "$dir/$study.log" 2>&1
        studies+=(--study "$sampler$tag=$dir/$study")
    done
done
python -m evo_opt.report ${ROWS:+--rows "$ROWS"} "${studies[@]}" --skip-methods --out "$table"
