#!/usr/bin/env bash
# One task with a scripted expert end to end on this 2-core machine: demonstrations, training (one core,
# resumable: rerun to continue), the shipped checkpoint and its full-precision 3 x 50 success.
#   bash scripts/robosuite_policy.sh lift 6000
#   bash scripts/robosuite_policy.sh can 14000
#   DEMO_ARGS="--episodes 400 --action-noise 0.004 --noisy-fraction 0.5" bash scripts/robosuite_policy.sh blockpush 7000
# DEMO_ARGS replaces the demonstrations' "--episodes 200" (more of python -m evo_opt.demos's options).
# The demonstrations are written only when their file is missing (delete it to redo). Square's
# policy from here is its first one, checkpoints/square_base; scripts/square_policy.sh fine-tunes
# it into the shipped checkpoints/square.
set -euo pipefail
. "$(dirname "$0")/eval_lib.sh"
task=${1:?task: lift, can, square, blockpush or kitchen}; steps=${2:?training steps}
export OMP_NUM_THREADS=1
demos=data/${task}_demos.npz
run=runs/train/${task}_cpu
ship=$task
[ "$task" != square ] || ship=square_base
# shellcheck disable=SC2086  # DEMO_ARGS is a list of options
[ -f "$demos" ] || python -m evo_opt.demos --task "$task" ${DEMO_ARGS:---episodes 200} --seed 0 --workers 2 --out "$demos"
python -m evo_opt.train --recipe scratch_cpu --demos "$demos" --out "$run" --steps "$steps"
ship_policy "$run" "$ship"
