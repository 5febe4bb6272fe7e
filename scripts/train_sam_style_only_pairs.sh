#!/usr/bin/env bash
# Trains SAM on joined clip pairs where only the style switches: warm-started (`--warm-start`) from an
# earlier SAM on the 20,000-step t2m (runs/s7), with joined pairs in 60 % of the windows
# (`--pair-prob 0.6`), a share SAME of them one content in two styles (`--pair-same-content SAME`), as in
# the app, where the prompt stays and only the style changes. VAE and style encoder are runs/default's.
#   0.5  (v1.4, the shipped SAM) from runs/s8's SAM (scripts/resume_t2m_then_sam.sh DATA 20000), 1,400
#        steps in runs/s11; then installs the model in assets/models/default/ and regenerates
#        docs/EVAL.md (run scripts/train_classifiers.sh first: the report's judges are the shipped ones).
#   0.7  from runs/s11's SAM, 1,800 steps in runs/s12 (evaluated and not shipped: see the model card).
# Usage: scripts/train_sam_style_only_pairs.sh DATA_DIR 0.5|0.7   (expects runs/default and runs/s7)
set -euo pipefail
d=${1:-data/built}; same=${2:-}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
case $same in
  0.5) from=runs/s8;  r=runs/s11; steps=1400; minutes=20 ;;
  0.7) from=runs/s11; r=runs/s12; steps=1800; minutes=24 ;;
  *) echo "usage: $0 DATA_DIR 0.5|0.7" >&2; exit 2 ;;
esac
mkdir -p "$r"
ln -sfn ../default/vae "$r/vae"; ln -sfn ../default/style "$r/style"; ln -sfn ../s7/t2m "$r/t2m"
"$b" train sam --data "$d" --out "$r" --minutes "$minutes" --steps "$steps" --batch 8 --max-frames 120 --lr 2e-4 \
  --warm-start "$from/sam/checkpoint.safetensors" --pair-prob 0.6 --pair-same-content "$same"
if [ "$same" = 0.5 ]; then
  cp "$r/model/model.safetensors" "$r/model/config.json" "$r/model/training_summary.json" assets/models/default/
  "$b" eval --model assets/models/default --data "$d" --out docs/EVAL.md --cases 12 --seeds 3
fi
