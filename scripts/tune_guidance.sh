#!/usr/bin/env bash
# Chooses the sampler's guidance weights for a model on training-split cases only (`eval --tune`:
# judged clips and references all from the training split), so the held-out report stays unseen.
# Writes one report per (w_c, w_s) under OUT and prints the "Ours" rows. See docs/TUNING.md.
# Usage: scripts/tune_guidance.sh [MODEL_DIR] [DATA_DIR] [OUT_DIR]
set -euo pipefail
m=${1:-assets/models/default}
d=${2:-data/built}
o=${3:-runs/tune}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p "$o"
for t in paper given-text; do
for p in "2.0 1.0" "2.0 1.25" "2.0 1.5" "2.0 1.75" "2.0 2.0" "2.0 2.5" "2.5 1.75" "3.0 1.75" "2.5 2.0" "3.0 2.0"; do
  set -- $p
  r="$o/${t}_wc$1_ws$2.md"
  "$b" eval --model "$m" --data "$d" --out "$r" --cases 16 --seeds 3 --quick --tune --wc "$1" --ws "$2" \
    --style-term "$t" --details "$o/${t}_wc$1_ws$2.csv" > /dev/null
  echo "== style term $t, w_c $1, w_s $2"; grep -E '^\| Ours' "$r"
done
done
