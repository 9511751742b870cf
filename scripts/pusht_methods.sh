#!/usr/bin/env bash
# The method comparison of docs/RESULTS.md on Push-T at M=8: final-protocol scores (3 x 50) of full
# precision, EfficientVLA, BAC, EVO's searched schedule and DDIM at matched FLOPs, the schedule
# table, the single-unit stress test; then the paper's latency protocol for each method.
#   bash scripts/pusht_methods.sh   (after bash scripts/pusht_search.sh)
set -euo pipefail
out=docs/results/pusht_m8_methods
schedules=(--schedule "EVO=runs/pusht_m8-evo/best_schedule.json")  # Random and TPE: the sampler table of docs/search.md
python -m evo_opt.report --checkpoint checkpoints/pusht --m 8 "${schedules[@]}" --stress-episodes 10 --out "$out"
# wall clock, batch 1, 10 warm-up + 50 timed calls x 3 fresh processes, one thread
for f in "$out"/schedule_*.json; do
    case $f in *_latency.json) continue ;; esac
    python -m evo_opt.latency --checkpoint checkpoints/pusht --schedule "$f" --threads 1 --json "${f%.json}_latency.json"
done
steps=$(python -c "import json; print(next(r['ddim_steps'] for r in json.load(open('$out/methods.json'))['rows'] if r['ddim_steps']))")
python -m evo_opt.latency --checkpoint checkpoints/pusht --ddim-steps "$steps" --threads 1 --json "$out/ddim_latency.json"
latency=()
for f in "$out"/schedule_*_latency.json; do
    name=$(basename "$f" _latency.json); latency+=(--latency "${name#schedule_}=$f")
done
python -m evo_opt.report "${latency[@]}" --latency "ddim=$out/ddim_latency.json" --skip-methods --out "$out"
