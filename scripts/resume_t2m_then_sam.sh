#!/usr/bin/env bash
# Resumes t2m to a longer schedule in a run folder of its own, then trains SAM on the new backbone,
# warm-started from an earlier SAM (`--warm-start` takes only SAM's weights and the content eraser; a
# `--resume` of SAM would reload the old backbone, which SAM's checkpoint holds frozen). The VAE and the
# style encoder are runs/default's (linked); the classifiers are not trained. TARGET picks one of the two
# steps of the shipped lineage (see the model card's changelog):
#   9000   (v1.2) t2m of runs/default (3,000 steps) to 9,000 in runs/s5, a fresh cosine schedule over
#          3,000-9,000 at lr 3e-4. SAM: runs/s3e's (scripts/train_sam_content_eraser.sh) is first resumed
#          to 2,900 steps in runs/s5, which still runs on the old 3,000-step backbone, then warm-started
#          from there on the new t2m in runs/s6 (1,500 steps at most in 28 minutes).
#   20000  (v1.3) t2m of runs/s5 to 20,000 in runs/s7, its cosine schedule stretched to 20,000 at lr 3e-4
#          (the rate rises back first). SAM: warm-started from runs/s6's on it in runs/s8 (1,300 steps).
# The SAM run's model/ folder gets the shipped classifiers, so it can be evaluated as it is.
# Usage: scripts/resume_t2m_then_sam.sh DATA_DIR 9000|20000   (9000 first; expects runs/default from
#        scripts/extend_default.sh and runs/s3e from scripts/train_sam_content_eraser.sh)
set -euo pipefail
d=${1:-data/built}; steps=${2:-}
b=${FLEXMOGEN_BIN:-target/release/flexmogen}
case $steps in
  9000)  from=runs/default; t2m=runs/s5; sam=runs/s6; t2m_min=65; sam_steps=1500; sam_min=28; sam_from=runs/s5/sam ;;
  20000) from=runs/s5;      t2m=runs/s7; sam=runs/s8; t2m_min=40; sam_steps=1300; sam_min=22; sam_from=runs/s6/sam ;;
  *) echo "usage: $0 DATA_DIR 9000|20000" >&2; exit 2 ;;
esac
mkdir -p "$t2m" "$sam"
ln -sfn ../default/vae "$t2m/vae"; ln -sfn ../default/style "$t2m/style"
[ -d "$t2m/t2m" ] || cp -r "$from/t2m" "$t2m/t2m"
if [ "$steps" = 9000 ]; then [ -d "$t2m/sam" ] || cp -r runs/s3e/sam "$t2m/sam"; fi
"$b" train t2m --data "$d" --out "$t2m" --minutes "$t2m_min" --steps "$steps" --batch 16 --max-frames 160 --lr 3e-4 --resume
if [ "$steps" = 9000 ]; then
  # This resume keeps the old backbone (it is in SAM's checkpoint): 700 more SAM steps on it.
  "$b" train sam --data "$d" --out "$t2m" --minutes 18 --steps 2900 --batch 8 --max-frames 120 --lr 2e-4 --resume
fi
ln -sfn ../default/vae "$sam/vae"; ln -sfn ../default/style "$sam/style"; ln -sfn "../${t2m#runs/}/t2m" "$sam/t2m"
"$b" train sam --data "$d" --out "$sam" --minutes "$sam_min" --steps "$sam_steps" --batch 8 --max-frames 120 --lr 2e-4 \
  --warm-start "$sam_from/checkpoint.safetensors"
cp assets/models/default/classifiers.safetensors "$sam/model/"
