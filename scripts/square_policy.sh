#!/usr/bin/env bash
# The shipped Square policy, from the first one (checkpoints/square_base, made by
# `bash scripts/robosuite_policy.sh square 8000`):
# four fine-tunes, then its 3 x 50. About 2.4 hours on this 2-core machine; every stage resumes
# when rerun (docs/robosuite.md, "The shipped Square policy").
#   bash scripts/square_policy.sh
set -euo pipefail
. "$(dirname "$0")/eval_lib.sh"
export OMP_NUM_THREADS=1
demos=data/square_demos.npz
train() { python -m evo_opt.train "$@"; }
# 1. without decoder dropout
train --recipe finetune_nodrop --demos $demos --out runs/train/square_nodrop --init-from checkpoints/square_base --steps 6000
# 2. re-targeted to predict the velocity: 4000 steps, then resumed on a longer cosine schedule
for steps in 4000 8000; do
    train --recipe finetune_v --demos $demos --out runs/train/square_v --init-from runs/train/square_nodrop/ema --steps $steps
done
# 3. recovery demonstrations (DART): the expert under a small action offset, clean labels
dart() { [ -f "$2" ] || python -m evo_opt.demos --task square --episodes 400 --seed "$1" --action-noise 0.05 \
    --noisy-fraction 0.7 --workers 2 --out "$2"; }
dart 4 data/square_demos_dart.npz
dart 6 data/square_demos_dart_s6.npz
# 4. on the demonstrations plus the first DART set, then on both DART sets
train --recipe finetune_v --demos $demos data/square_demos_dart.npz --out runs/train/square_vdart \
    --init-from runs/train/square_v/ema --steps 5000 --lr 2e-4 --threads 2 --eval-every 2500
train --recipe finetune_v --demos $demos data/square_demos_dart.npz data/square_demos_dart_s6.npz \
    --out runs/train/square_vdart2 --init-from runs/train/square_vdart/ema --steps 4000 --lr 1.5e-4 --threads 2
ship_policy runs/train/square_vdart2 square
