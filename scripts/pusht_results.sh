#!/usr/bin/env bash
# The Push-T measurements quoted in docs/pusht.md, in one go (about 15 minutes on 2 cores), under RESULTS
# (default runs/results).
#   bash scripts/pusht_results.sh [checkpoint]
set -euo pipefail
ckpt=${1:-checkpoints/pusht}
out=${RESULTS:-runs/results}
mkdir -p "$out"
for spec in full uniform:8 random:192:0; do
    name=pusht_$(echo "$spec" | tr ':' '_')
    if [ "$spec" = full ]; then sched=(); else sched=(--schedule "$spec"); fi
    python -m evo_opt.evaluate --checkpoint "$ckpt" "${sched[@]}" --episodes 50 --groups 3 --out "$out/$name.json"
done
python benchmarks/eval_speed.py --checkpoint "$ckpt" --repeats 3 --json "$out/pusht_eval_speed.json"
