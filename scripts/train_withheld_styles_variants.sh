#!/usr/bin/env bash
# Two chains on one short, identical recipe, for `flexmogen eval`'s "Withheld styles" section: one on every
# style, one with youthful, elderly and dataset 1's old removed from every generator stage (VAE, style
# encoder, t2m, SAM). Both start from scratch (a warm start from the shipped model would bring the withheld
# styles back in). The full chain costs hours here, so both are short; compare them with each other.
#   flexmogen data build --src data --out data/built_wh --withhold-styles youthful,elderly,old
#   scripts/train_withheld_styles_variants.sh data/built data/built_wh runs/withheld [full|withheld]
# writes RUN/full/model and RUN/withheld/model. The two run side by side, one thread each (or only the one
# named); every stage
# resumes from its checkpoint, so rerun the script to continue where it stopped. Then, for each:
#   flexmogen eval --model RUN/V/model --data data/built --classifiers assets/models/default/classifiers.safetensors \
#     --classifiers-all assets/models/default/classifiers_all.safetensors --only unseen \
#     --withheld-styles youthful,elderly,old --cases 12 --seeds 3 --out RUN/V/eval.md
set -euo pipefail
full=${1:-data/built}; withheld=${2:-data/built_wh}; run=${3:-runs/withheld}; only=${4:-}
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
export CANDLE_NUM_THREADS=1
chain() { # DATA OUT
  local d=$1 o=$2
  "$bin" train vae   --data "$d" --out "$o" --steps 2400 --minutes 60 --batch 16 --max-frames 160 --lr 1e-3 --foot-loss 0.1 --resume
  "$bin" train style --data "$d" --out "$o" --steps 1200 --minutes 60 --batch 16 --max-frames 160 --lr 1e-3 --resume
  "$bin" train t2m   --data "$d" --out "$o" --steps 3000 --minutes 60 --batch 16 --max-frames 160 --lr 4e-4 --resume
  "$bin" train sam   --data "$d" --out "$o" --steps 600  --minutes 60 --batch 8  --max-frames 120 --lr 4e-4 \
    --pair-prob 0.6 --pair-same-content 0.5 --resume
}
mkdir -p "$run"
[ "$only" = withheld ] || chain "$full" "$run/full" > "$run/full.log" 2>&1 &
[ "$only" = full ] || chain "$withheld" "$run/withheld" > "$run/withheld.log" 2>&1 &
wait
