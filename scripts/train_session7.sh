#!/usr/bin/env bash
# Session 7's SAM experiment (see the model card): SAM warm-started from session 6's (runs/s11) on the
# same t2m, with more style-only switches (70 % of joined pairs one content in two styles).
# Usage: scripts/train_session7.sh DATA_DIR  (expects runs/default, runs/s7 and runs/s11)
set -euo pipefail
d=${1:-data/built}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p runs/s12
ln -sfn ../default/vae runs/s12/vae; ln -sfn ../default/style runs/s12/style; ln -sfn ../s7/t2m runs/s12/t2m
"$b" train sam --data "$d" --out runs/s12 --minutes 24 --steps 1800 --batch 8 --max-frames 120 --lr 2e-4 \
  --warm-start runs/s11/sam/checkpoint.safetensors --pair-prob 0.6 --pair-same-content 0.7
