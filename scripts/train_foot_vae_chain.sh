#!/usr/bin/env bash
# The chain on a decoder trained with foot terms, on datasets 2 and 1:
#   1. vae from scratch: reconstruction + KL + foot velocity and contact terms (`train::foot_loss`);
#   2. t2m on it: the previous-stage checkpoint is the shipped model with the new VAE composed in
#      (`scripts/compose_model.py`), so the style encoder stays the shipped one and the denoiser starts
#      from the shipped weights (a warm start: the latent space is new, its text and attention paths are not);
#   3. sam on the new t2m, warm-started from the shipped SAM weights (`--warm-start`).
# Every stage resumes from its checkpoint: rerun the script to continue where it stopped. One thread per
# stage (CANDLE_NUM_THREADS=1), so the other core stays free on this 2-core machine.
# Usage: scripts/train_foot_vae_chain.sh [DATA_DIR] [RUN_DIR] [STAGES...]   (default stages: vae t2m sam)
# T2M_STEPS (default 16000) lengthens t2m's cosine schedule on a resume; a SAM for the longer t2m then
# starts again with --warm-start in a new run folder (--resume keeps the backbone it was saved with).
set -euo pipefail
data=${1:-data/built}; run=${2:-runs/foot_chain}; shift 2 || true
stages=${*:-vae t2m sam}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
base=${BASE_MODEL:-assets/models/default}
export CANDLE_NUM_THREADS=${CANDLE_NUM_THREADS:-1}
for s in $stages; do
  case $s in
    vae)
      # Two cosine cycles: 10,000 steps, then resumed to 20,000 (the rate rises back to 5.5e-4 first).
      for steps in 10000 20000; do
        "$bin" train vae --data "$data" --out "$run" --steps $steps --minutes 50 --batch 16 --max-frames 160 \
          --lr 1e-3 --foot-loss 0.1 --resume
      done ;;
    t2m)
      if [ ! -f "$run/style/checkpoint.safetensors" ] || [ "$run/vae/checkpoint.safetensors" -nt "$run/style/checkpoint.safetensors" ]; then
        python3 scripts/compose_model.py "$base" "$run/style.composed" "vae.=$run/vae/checkpoint.safetensors"
        mkdir -p "$run/style"
        cp "$run/style.composed/model.safetensors" "$run/style/checkpoint.safetensors"
        cp "$base/config.json" "$run/style/config.json"
      fi
      "$bin" train t2m --data "$data" --out "$run" --steps "${T2M_STEPS:-16000}" --minutes 70 --batch 16 \
        --max-frames 160 --lr 3e-4 --resume ;;
    sam)
      if [ -f "$run/sam/checkpoint.safetensors" ]; then
        "$bin" train sam --data "$data" --out "$run" --steps 4000 --minutes 60 --batch 8 --max-frames 120 \
          --lr 2e-4 --pair-prob 0.6 --pair-same-content 0.5 --resume
      else
        "$bin" train sam --data "$data" --out "$run" --steps 4000 --minutes 60 --batch 8 --max-frames 120 \
          --lr 2e-4 --pair-prob 0.6 --pair-same-content 0.5 --warm-start "$base/model.safetensors"
      fi ;;
    *) echo "unknown stage $s (vae, t2m, sam)" >&2; exit 2 ;;
  esac
done
