#!/usr/bin/env bash
# Side-view filmstrips (poses and the feet's height over time, ../shared/tools/filmstrip.py or
# FILMSTRIP=path) of a generated walk and run at the default settings, beside the real takes:
# "a person walks forward" with dataset 2's normal walk 001 as the reference, "a person runs forward"
# with its normal run 001, seed 1, 200 frames, as exported.
# Usage: scripts/filmstrips.sh SRC_DIR OUT_DIR [MODEL_DIR]   (SRC_DIR holds dataset 2's BVH clips)
set -euo pipefail
src=${1:?dataset 2 BVH folder}; out=${2:-runs/filmstrips}; model=${3:-}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
strip=${FILMSTRIP:-../shared/tools/filmstrip.py}
py=${PYTHON:-/usr/bin/python3}
mkdir -p "$out"
extra=(); [ -n "$model" ] && extra=(--model "$model")
for action in walk run; do
  ref=$(find "$src" -name "dataset-2_${action}_normal_001.bvh" | head -n 1)
  "$bin" generate --text "a person ${action}s forward" --frames 200 --seed 1 --style "$ref" \
    --out "$out/${action}_generated.bvh" "${extra[@]}" >/dev/null
  for clip in "$out/${action}_generated.bvh" "$ref"; do
    name=$(basename "$clip" .bvh)
    "$py" "$strip" "$clip" "$out/$name.svg" --title "$name" >/dev/null
    rsvg-convert "$out/$name.svg" -o "$out/$name.png"
  done
done
ls "$out"/*.png
