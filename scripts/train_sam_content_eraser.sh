#!/usr/bin/env bash
# Trains SAM from scratch with the style code's content eraser and cross-content references (model v1.1
# in the model card's changelog). When SAM starts, a per-slot LEACE eraser is fitted on the training
# clips' mean style codes and stored with SAM (`style_encoder.eraser.*`); 75 % of SAM's segments take
# their style code from another clip of the same style performing another content. The backbone is frozen.
# RUN_DIR must hold the VAE, style and t2m stages of scripts/extend_default.sh's run, e.g. links:
#   mkdir -p runs/s3e && for s in vae style t2m; do ln -sfn ../default/$s runs/s3e/$s; done
# The second SAM command resumes the first (the shipped lineage ran 531 steps, then resumed to 2,200).
# The classifiers trained last are not the shipped judges (see scripts/train_classifiers.sh).
# Usage: scripts/train_sam_content_eraser.sh DATA_DIR RUN_DIR
set -euo pipefail
d=${1:-data/built}; r=${2:-runs/s3e}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
"$b" train sam --data "$d" --out "$r" --minutes 50 --steps 2200 --batch 8 --max-frames 120 --lr 4e-4
"$b" train sam --data "$d" --out "$r" --minutes 30 --steps 2200 --batch 8 --max-frames 120 --lr 4e-4 --resume
"$b" train classifiers --data "$d" --out "$r" --minutes 6 --batch 32 --max-frames 160 --lr 3e-4
