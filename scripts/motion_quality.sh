#!/usr/bin/env bash
# Generated walks against real capture, as the app exports them: for each of dataset 2's seven manners,
# a 200-frame walk from "a person walks forward" with take 001 of that manner's walk as the style
# reference (seed 1, default settings), as exported and with --no-foot-lock, measured by
# `flexmogen quality` beside the same manner's real take 002.
# Usage: scripts/motion_quality.sh SRC_DIR OUT_DIR [MODEL_DIR]   (SRC_DIR holds dataset 2's BVH clips)
set -euo pipefail
src=${1:?dataset 2 BVH folder}; out=${2:-runs/motion_quality}; model=${3:-}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
mkdir -p "$out"
find_clip() { find "$src" -name "$1" | head -n 1; }
real=(); gen=(); raw=()
for m in active elderly exhausted feminine masculine normal youthful; do
  ref=$(find_clip "dataset-2_walk_${m}_001.bvh"); take=$(find_clip "dataset-2_walk_${m}_002.bvh")
  for mode in exported raw; do
    extra=(); [ "$mode" = raw ] && extra=(--no-foot-lock)
    [ -n "$model" ] && extra+=(--model "$model")
    "$bin" generate --text "a person walks forward" --frames 200 --seed 1 \
      --style "$ref" --out "$out/walk_${m}_${mode}.bvh" "${extra[@]}" >/dev/null
  done
  real+=("$take"); gen+=("$out/walk_${m}_exported.bvh"); raw+=("$out/walk_${m}_raw.bvh")
done
echo "## real capture (take 002)"; "$bin" quality "${real[@]}"
echo "## generated, as exported"; "$bin" quality "${gen[@]}"
echo "## generated, --no-foot-lock"; "$bin" quality "${raw[@]}"
