#!/usr/bin/env bash
# Extends a run of scripts/train_default.sh to the shipped model's first step counts (model v1.0 in the
# model card's changelog): the style and t2m stages resume from their checkpoints with their cosine
# schedules ending at --steps (style stops at its minute budget, ~450 steps; t2m reaches 3,000); SAM
# trains again from scratch on top of them (the old SAM is moved aside; the SAM stage takes the style
# encoder from the style stage's checkpoint), both classifiers resume, and SAM resumes once more. The
# VAE is kept as it is (every later stage depends on its latent space).
# Usage: scripts/train_default.sh DATA_DIR RUN_DIR 0.5, then scripts/extend_default.sh DATA_DIR RUN_DIR
set -euo pipefail
d=${1:-data/built}; r=${2:-runs/default}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
if [ -e "$r/sam" ]; then mv "$r/sam" "$r/sam.before-extend"; fi
"$b" train style --data "$d" --out "$r" --minutes 25 --steps 1100 --batch 16 --max-frames 160 --lr 1e-3 --resume
"$b" train t2m   --data "$d" --out "$r" --minutes 45 --steps 3000 --batch 16 --max-frames 160 --lr 4e-4 --resume
"$b" train sam   --data "$d" --out "$r" --minutes 20 --steps 450  --batch 8  --max-frames 120 --lr 4e-4 --resume
"$b" train classifiers --data "$d" --out "$r" --minutes 5 --batch 32 --max-frames 160 --lr 1e-3 --resume
"$b" train sam   --data "$d" --out "$r" --minutes 11 --steps 1100 --batch 8  --max-frames 120 --lr 4e-4 --resume
