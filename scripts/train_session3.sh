#!/usr/bin/env bash
# How the shipped model's third session trained SAM again (see the model card): VAE, style and t2m are
# session 2's checkpoints (RUN_DIR/{vae,style,t2m}, e.g. symlinks to runs/default's); SAM trains from
# scratch on them with the cross-content references and the content eraser (fitted when SAM starts), its
# first 531 steps with the binary from before CANDLE_NUM_THREADS=1 and the rest resumed with it; then the
# classifiers are trained again with a lower learning rate.
# Usage: scripts/train_session3.sh DATA_DIR RUN_DIR
set -euo pipefail
d=${1:-data/built}; r=${2:-runs/s3e}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
"$b" train sam --data "$d" --out "$r" --minutes 50 --steps 2200 --batch 8 --max-frames 120 --lr 4e-4
"$b" train sam --data "$d" --out "$r" --minutes 30 --steps 2200 --batch 8 --max-frames 120 --lr 4e-4 --resume
"$b" train classifiers --data "$d" --out "$r" --minutes 6 --batch 32 --max-frames 160 --lr 3e-4
