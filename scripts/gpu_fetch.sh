#!/usr/bin/env bash
# Reassemble the policy that scripts/gpu_train.sh sent back from a GPU machine into a policy folder.
#   bash scripts/gpu_fetch.sh <files_at of the device reply> checkpoints/square_paper
set -euo pipefail
from=${1:?folder holding the files of the device reply}; to=${2:?policy folder to write}
mkdir -p "$to"
cat "$from"/model.safetensors.part* > "$to/model.safetensors"
cp "$from/config.json" "$to/"
sha256sum "$to/model.safetensors"   # compare with the digest in the device call's output
python -m evo_opt.flops --checkpoint "$to"   # it loads, and its FLOPs per query
