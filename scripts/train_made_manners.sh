#!/usr/bin/env bash
# The learned path with made manners (`train::augment`), on the candidate chain's VAE and t2m
# (scripts/train_foot_vae_chain.sh, t2m resumed to 30,000 steps):
#   1. the style encoder from scratch with half of its windows in a fresh made manner;
#   2. SAM warm-started from the shipped SAM, half of its rows' targets and all of their style
#      references in one made manner; its content eraser is fitted again for the new encoder.
# Every stage resumes: rerun the script to continue. One thread per stage.
# Usage: scripts/train_made_manners.sh [DATA_DIR] [CHAIN_RUN] [STYLE_RUN] [RUN_DIR]
set -euo pipefail
data=${1:-data/built}; chain=${2:-runs/foot_chain}; style=${3:-runs/manner_aug}; run=${4:-runs/chain_ma}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
base=${BASE_MODEL:-assets/models/default}
export CANDLE_NUM_THREADS=${CANDLE_NUM_THREADS:-1}
mkdir -p "$style"
[ -e "$style/vae" ] || ln -sfn "$(realpath "$chain/vae")" "$style/vae"
"$bin" train style --data "$data" --out "$style" --steps 4000 --minutes 60 --batch 16 --max-frames 160 \
  --lr 1e-3 --manner-aug 0.5 --resume
mkdir -p "$run"
for s in vae t2m; do [ -e "$run/$s" ] || ln -sfn "$(realpath "$chain/$s")" "$run/$s"; done
[ -e "$run/style" ] || ln -sfn "$(realpath "$style/style")" "$run/style"
if [ -f "$run/sam/checkpoint.safetensors" ]; then
  start=(--resume)
else
  start=(--warm-start "$base/model.safetensors")
fi
"$bin" train sam --data "$data" --out "$run" --steps 4000 --minutes 62 --batch 8 --max-frames 120 \
  --lr 2e-4 --pair-prob 0.6 --pair-same-content 0.5 --manner-aug 0.5 "${start[@]}"
