#!/usr/bin/env bash
# How the shipped model's sixth session trained (see the model card): the evaluation's classifiers
# from scratch after the candle-core conv1d gradient fix (vendor/candle-core, FLEXMOGEN_PATCH.md
# item 3), then SAM warm-started from session 5's (runs/s8) on session 5's t2m (runs/s7), with more
# joined pairs (60 %), half of them the same content in two styles, so that only the style switches.
# Usage: scripts/train_session6.sh DATA_DIR  (expects runs/default, runs/s7 and runs/s8)
set -euo pipefail
d=${1:-data/built}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p runs/s10
"$b" train classifiers --data "$d" --out runs/s10 --minutes 6 --steps 2600 --batch 32 --max-frames 160 --lr 1e-3
cp runs/s10/classifiers/classifiers.safetensors assets/models/default/
mkdir -p runs/s11
ln -sfn ../default/vae runs/s11/vae; ln -sfn ../default/style runs/s11/style; ln -sfn ../s7/t2m runs/s11/t2m
"$b" train sam --data "$d" --out runs/s11 --minutes 20 --steps 1400 --batch 8 --max-frames 120 --lr 2e-4 \
  --warm-start runs/s8/sam/checkpoint.safetensors --pair-prob 0.6 --pair-same-content 0.5
cp runs/s11/model/model.safetensors runs/s11/model/config.json runs/s11/model/training_summary.json assets/models/default/
"$b" eval --model assets/models/default --data "$d" --out docs/EVAL.md --cases 12 --seeds 3
