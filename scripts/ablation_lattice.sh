#!/usr/bin/env bash
# Issue 43's ablation of items 3 (the solvers' lattices) and 5 (the lattice chosen by the search) on one budget
# (docs/results_search.md): per search seed the lattice-choosing frontier (evo_auto) with DDIM, DPM-Solver++ 2M and
# UniPC, then with DDIM alone, then the policy's own lattice given by hand (the screened EVO search at M there),
# each under the frontier's rule (acceptance=paper), one thread.
#   bash scripts/ablation_lattice.sh PRESET SPEEDUP M CAP      e.g. lift_m8 32 3 30 (M: the own lattice's at SPEEDUP)
# SEEDS (default "0 1 2"); RESUME: a frontier.json whose uncached solver points the gate takes over (e.g.
# docs/results/lift_frontier/solvers/frontier.json, as the committed runs did); RESULTS (default runs/results) gets the
# own lattice's table (scripts/to_target.sh).
set -euo pipefail
preset=$1 speedup=$2 m=$3 cap=$4
for seed in ${SEEDS:-0 1 2}; do
    for solvers in "[ddim,dpm++2m,unipc]" "[ddim]"; do
        python -m evo_opt.frontier study="$preset" runs_dir="runs/ablation-lattice/${solvers//[^a-z+,]/}-s$seed" threads=1 \
            seed="$seed" 'frontier.methods=[evo_auto]' "frontier.auto.speedups=[$speedup]" "frontier.auto.solvers=$solvers" \
            frontier.cap="$cap" ${RESUME:+frontier.resume_from="$RESUME"} progress=false
    done
done
SAMPLERS=evo VARIANT=own_screen bash scripts/to_target.sh "$preset" "$m" "$cap" acceptance=paper openloop.screen=100
