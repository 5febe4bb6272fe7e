#!/usr/bin/env bash
# How the shipped model's fifth session trained (see the model card): with the faster training step
# (vendored candle-core backward fixes, gemm's AVX-512 kernels), t2m resumed from session 4's 9,000
# steps to 20,000 (its cosine schedule at lr 3e-4 stretched to 20,000 steps), then SAM warm-started from session 4's SAM and
# trained again on that backbone. VAE, style and the classifiers are unchanged.
# Usage: scripts/train_session5.sh DATA_DIR  (expects runs/default, runs/s5 and runs/s6 from
# scripts/train_session2.sh and scripts/train_session4.sh)
set -euo pipefail
d=${1:-data/built}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p runs/s7 runs/s8
ln -sfn ../default/vae runs/s7/vae; ln -sfn ../default/style runs/s7/style
[ -d runs/s7/t2m ] || cp -r runs/s5/t2m runs/s7/t2m
"$b" train t2m --data "$d" --out runs/s7 --minutes 40 --steps 20000 --batch 16 --max-frames 160 --lr 3e-4 --resume
ln -sfn ../default/vae runs/s8/vae; ln -sfn ../default/style runs/s8/style; ln -sfn ../s7/t2m runs/s8/t2m
"$b" train sam --data "$d" --out runs/s8 --minutes 22 --steps 1300 --batch 8 --max-frames 120 --lr 2e-4 \
  --warm-start runs/s6/sam/checkpoint.safetensors
cp assets/models/default/classifiers.safetensors runs/s8/model/
