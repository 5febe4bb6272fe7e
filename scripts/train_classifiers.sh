#!/usr/bin/env bash
# Trains the evaluation's style (7) and content (10) classifiers from scratch, the judges of docs/EVAL.md,
# and installs them as assets/models/default/classifiers.safetensors (6 minutes each on two CPU cores;
# held-out-take clip accuracy 1.00 / 1.00). They need the candle-core conv1d gradient fix in
# vendor/candle-core (FLEXMOGEN_PATCH.md, item 3): the classifiers are the only networks with conv1d.
# Usage: scripts/train_classifiers.sh DATA_DIR [RUN_DIR]
set -euo pipefail
d=${1:-data/built}; r=${2:-runs/s10}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p "$r"
"$b" train classifiers --data "$d" --out "$r" --minutes 6 --steps 2600 --batch 32 --max-frames 160 --lr 1e-3
cp "$r/classifiers/classifiers.safetensors" assets/models/default/
