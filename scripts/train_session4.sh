#!/usr/bin/env bash
# How the shipped model's fourth session trained (see the model card): t2m resumed from session 2's
# 3,000 steps to 9,000 (a fresh cosine schedule at lr 3e-4); SAM warm-started from session 3's SAM
# (continued to 2,900 steps on the old backbone first) and trained again on the new backbone. VAE,
# style and the classifiers are unchanged.
# Usage: scripts/train_session4.sh DATA_DIR  (expects runs/default from scripts/train_session2.sh and
# runs/s3e from scripts/train_session3.sh)
set -euo pipefail
d=${1:-data/built}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p runs/s5 runs/s6
ln -sfn ../default/vae runs/s5/vae; ln -sfn ../default/style runs/s5/style
[ -d runs/s5/t2m ] || cp -r runs/default/t2m runs/s5/t2m
[ -d runs/s5/sam ] || cp -r runs/s3e/sam runs/s5/sam
"$b" train t2m --data "$d" --out runs/s5 --minutes 65 --steps 9000 --batch 16 --max-frames 160 --lr 3e-4 --resume
# This resume keeps the old backbone (it is in SAM's checkpoint): 700 more SAM steps on it.
"$b" train sam --data "$d" --out runs/s5 --minutes 18 --steps 2900 --batch 8 --max-frames 120 --lr 2e-4 --resume
ln -sfn ../default/vae runs/s6/vae; ln -sfn ../default/style runs/s6/style; ln -sfn ../s5/t2m runs/s6/t2m
"$b" train sam --data "$d" --out runs/s6 --minutes 28 --steps 1500 --batch 8 --max-frames 120 --lr 2e-4 \
  --warm-start runs/s5/sam/checkpoint.safetensors
cp assets/models/default/classifiers.safetensors runs/s6/model/
