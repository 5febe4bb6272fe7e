#!/usr/bin/env bash
# The default model's chain on a decoder trained for motion quality, on datasets 2 and 1 (the build of
# both: `flexmogen data build --src DIR_WITH_BOTH --out data/built`):
#   1. vae from scratch: linear-interpolation up-sampling (config `vae.upsample: linear`), reconstruction
#      + KL + foot velocity and contact terms + whole-body joint position, velocity and acceleration
#      terms through forward kinematics (`train::foot_loss`);
#   2. t2m on it, from scratch: the previous-stage checkpoint is the VAE stage's (its denoiser freshly
#      initialized) with the shipped style encoder and decoder composed in (`scripts/compose_model.py`).
#      T2M_FROM=shipped starts the denoiser from the shipped weights instead; on a new latent space
#      that warm start carries the old one's statistics, and a chain trained that way stayed at twice
#      the shipped model's FID on held-out pairs after 30,000 steps;
#   3. style: the style encoder and decoder warm-started from the shipped ones, with the contrastive
#      manner term (`--contrastive`: a window's code near that of its manner performing another
#      action, away from other manners performing the same one) and made manners on half the windows;
#   4. sam on the new t2m, warm-started from SAM_FROM (default: the shipped SAM weights), reading the
#      style stage's encoder (its content eraser fitted again), made manners on 30 % of the windows.
# Every stage resumes from its checkpoint: rerun the script to continue where it stopped. On a fresh
# machine the run folder is seeded from what the repository keeps (assets/checkpoints/README.md): the
# VAE stage's own weights (before t2m folds the latent standardization into them), the t2m stage's
# checkpoint and the tensors SAM changed on it (`scripts/keep_checkpoints.py`), with each stage's step and
# RNG state. Where the repository keeps no t2m weights, the shipped model holds them (SAM trains only its
# own weights) and seeds both later stages. One thread per stage (CANDLE_NUM_THREADS=1) unless told
# otherwise, so the other core stays free for ordinary work.
# Usage: scripts/train_motion_chain.sh [DATA_DIR] [RUN_DIR] [STAGES...]   (default stages: vae t2m style sam)
# Budgets: VAE_STEPS/VAE_MINUTES, T2M_STEPS/T2M_MINUTES, STYLE_STEPS/STYLE_MINUTES, SAM_STEPS/SAM_MINUTES (steps cap the cosine
# schedule; minutes stop a stage early, and a rerun continues it).
set -euo pipefail
data=${1:-data/built}; run=${2:-runs/motion_chain}; shift 2 || true
stages=${*:-vae t2m style sam}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
base=${BASE_MODEL:-assets/models/default}
export CANDLE_NUM_THREADS=${CANDLE_NUM_THREADS:-1}
keep=${CHECKPOINTS:-assets/checkpoints}
seed_stage() {  # seed_stage STAGE WEIGHTS: a run folder without the stage gets the kept weights and state
  local s=$1 w=$2
  if [ -f "$keep/$s.state.json" ] && [ ! -f "$run/$s/checkpoint.safetensors" ]; then
    mkdir -p "$run/$s"
    cp "$w" "$run/$s/checkpoint.safetensors"
    cp "$keep/$s.state.json" "$run/$s/state.json"
    cp "$keep/config.json" "$run/$s/config.json"
  fi
}
if [ -f "$keep/vae.safetensors" ] && [ ! -f "$run/vae/checkpoint.safetensors" ]; then
  python3 scripts/compose_model.py "$base" "$run/vae.kept" --config-from "$keep/config.json" \
    "vae.=$keep/vae.safetensors" >/dev/null
  seed_stage vae "$run/vae.kept/model.safetensors"
fi
if [ -f "$keep/t2m.safetensors" ]; then
  seed_stage t2m "$keep/t2m.safetensors"
  if [ -f "$keep/style.safetensors" ] && [ -f "$keep/style.state.json" ] && [ ! -f "$run/style/state.json" ]; then
    mkdir -p "$run/style.kept"
    python3 -c 'import sys; sys.path.insert(0, "scripts"); from compose_model import read, write
t = read(sys.argv[1]); t.update(read(sys.argv[2])); write(sys.argv[3], t)' \
      "$keep/t2m.safetensors" "$keep/style.safetensors" "$run/style.kept/model.safetensors"
    rm -f "$run/style/checkpoint.safetensors"
    seed_stage style "$run/style.kept/model.safetensors"
  fi
  if [ -f "$keep/sam.safetensors" ] && [ -f "$keep/sam.state.json" ] && [ ! -f "$run/sam/checkpoint.safetensors" ]; then
    mkdir -p "$run/sam.kept"
    python3 -c 'import sys; sys.path.insert(0, "scripts"); from compose_model import read, write
t = read(sys.argv[1]); t.update(read(sys.argv[2])); write(sys.argv[3], t)' \
      "$keep/t2m.safetensors" "$keep/sam.safetensors" "$run/sam.kept/model.safetensors"
    seed_stage sam "$run/sam.kept/model.safetensors"
  fi
else
  seed_stage t2m "$base/model.safetensors"
  seed_stage sam "$base/model.safetensors"
fi
for s in $stages; do
  case $s in
    vae)
      "$bin" train vae --data "$data" --out "$run" --steps "${VAE_STEPS:-12000}" \
        --minutes "${VAE_MINUTES:-70}" --batch 16 --max-frames 160 --lr 1e-3 --foot-loss 0.1 \
        --kinematic-loss 0.01,0.1,0.5 --resume ;;
    t2m)
      if [ ! -f "$run/style/checkpoint.safetensors" ] || [ "$run/vae/checkpoint.safetensors" -nt "$run/style/checkpoint.safetensors" ]; then
        if [ "${T2M_FROM:-scratch}" = shipped ]; then
          python3 scripts/compose_model.py "$base" "$run/style.composed" "vae.=$run/vae/checkpoint.safetensors"
        else
          mkdir -p "$run/vae.model"
          cp "$run/vae/checkpoint.safetensors" "$run/vae.model/model.safetensors"
          cp "$run/vae/config.json" "$run/vae.model/config.json"
          python3 scripts/compose_model.py "$run/vae.model" "$run/style.composed" \
            "style_encoder.=$base/model.safetensors" "style_decoder.=$base/model.safetensors"
        fi
        mkdir -p "$run/style"
        cp "$run/style.composed/model.safetensors" "$run/style/checkpoint.safetensors"
      fi
      "$bin" train t2m --data "$data" --out "$run" --steps "${T2M_STEPS:-12000}" \
        --minutes "${T2M_MINUTES:-60}" --batch 16 --max-frames 160 --lr "${T2M_LR:-4e-4}" --resume ;;
    style)
      if [ -f "$run/style/state.json" ]; then from=(--resume); else from=(--warm-start "$base/model.safetensors"); fi
      "$bin" train style --data "$data" --out "$run" --steps "${STYLE_STEPS:-1600}" \
        --minutes "${STYLE_MINUTES:-30}" --batch 16 --max-frames 120 --lr 3e-4 --manner-aug 0.5 \
        --contrastive 0.1 "${from[@]}" ;;
    sam)
      if [ -f "$run/sam/checkpoint.safetensors" ]; then from=(--resume); else from=(--warm-start "${SAM_FROM:-$base/model.safetensors}"); fi
      "$bin" train sam --data "$data" --out "$run" --steps "${SAM_STEPS:-2000}" \
        --minutes "${SAM_MINUTES:-32}" --batch 8 --max-frames 120 --lr 2e-4 --pair-prob 0.6 \
        --pair-same-content 0.5 --manner-aug 0.3 "${from[@]}" ;;
    *) echo "unknown stage $s (vae, t2m, style, sam)" >&2; exit 2 ;;
  esac
done
