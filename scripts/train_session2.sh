#!/usr/bin/env bash
# How the shipped model's second session continued scripts/train_default.sh's run (see the model card):
# style and t2m resumed from their checkpoints with their cosine schedules ending at --steps, SAM trained
# again from scratch on top of them (move RUN/sam away first; the SAM stage takes the style encoder
# from the style stage's checkpoint), then resumed once more, and both classifiers resumed.
# Usage: scripts/train_session2.sh DATA_DIR RUN_DIR
set -euo pipefail
d=${1:-data/built}; r=${2:-runs/default}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
if [ -e "$r/sam" ]; then mv "$r/sam" "$r/sam.before-session2"; fi
"$b" train style --data "$d" --out "$r" --minutes 25 --steps 1100 --batch 16 --max-frames 160 --lr 1e-3 --resume
"$b" train t2m   --data "$d" --out "$r" --minutes 45 --steps 3000 --batch 16 --max-frames 160 --lr 4e-4 --resume
"$b" train sam   --data "$d" --out "$r" --minutes 20 --steps 450  --batch 8  --max-frames 120 --lr 4e-4 --resume
"$b" train classifiers --data "$d" --out "$r" --minutes 5 --batch 32 --max-frames 160 --lr 1e-3 --resume
"$b" train sam   --data "$d" --out "$r" --minutes 11 --steps 1100 --batch 8  --max-frames 120 --lr 4e-4 --resume
