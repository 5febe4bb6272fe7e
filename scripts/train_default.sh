#!/usr/bin/env bash
# The default model's recipe on this 2-core machine, stage by stage, each resumable (--resume continues
# a stage from its checkpoint; rerun the script to continue where it stopped). Budgets are wall minutes.
# Usage: scripts/train_default.sh DATA_DIR RUN_DIR [SCALE]   (SCALE multiplies every budget, default 1)
set -euo pipefail
data=${1:-data/built}; run=${2:-runs/default}; scale=${3:-1}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
m() { python3 -c "print($1 * $scale)"; }
"$bin" train vae         --data "$data" --out "$run" --minutes "$(m 12)" --batch 16 --max-frames 160 --lr 1e-3 --resume
"$bin" train style       --data "$data" --out "$run" --minutes "$(m 7)"  --batch 16 --max-frames 160 --lr 1e-3 --resume
"$bin" train t2m         --data "$data" --out "$run" --minutes "$(m 16)" --batch 16 --max-frames 160 --lr 4e-4 --resume
"$bin" train sam         --data "$data" --out "$run" --minutes "$(m 7)"  --batch 8  --max-frames 120 --lr 4e-4 --resume
"$bin" train classifiers --data "$data" --out "$run" --minutes "$(m 2)"  --batch 32 --max-frames 160 --lr 1e-3 --resume
