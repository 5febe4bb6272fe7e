#!/usr/bin/env bash
# How the shipped model's sixth session trained (see the model card): only the evaluation's
# classifiers, from scratch, after the candle-core conv1d gradient fix (vendor/candle-core,
# FLEXMOGEN_PATCH.md item 3); the generator is session 5's run (scripts/train_session5.sh, runs/s8).
# Usage: scripts/train_session6.sh DATA_DIR
set -euo pipefail
d=${1:-data/built}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p runs/s10
"$b" train classifiers --data "$d" --out runs/s10 --minutes 6 --steps 2600 --batch 32 --max-frames 160 --lr 1e-3
cp runs/s10/classifiers/classifiers.safetensors assets/models/default/
cp runs/s8/model/model.safetensors runs/s8/model/config.json runs/s8/model/training_summary.json assets/models/default/
"$b" eval --model assets/models/default --data "$d" --out docs/EVAL.md --cases 12 --seeds 3
