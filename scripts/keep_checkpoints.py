#!/usr/bin/env python3
"""Keep what a later run of scripts/train_motion_chain.sh resumes from, in the repository:

    scripts/keep_checkpoints.py RUN_DIR [OUT_DIR]   (default OUT_DIR: assets/checkpoints)

writes OUT_DIR/vae.safetensors (the VAE stage's own networks, `vae.*` and `norm.*`, before t2m folds
the latent standardization into them), OUT_DIR/config.json (the run's model config) and
OUT_DIR/STAGE.state.json (step, RNG and time of each finished stage). The t2m and SAM stages' weights
are the shipped model's (SAM trains only its own weights), so they are not stored twice.
"""
import os
import shutil
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compose_model import read, write  # noqa: E402

if len(sys.argv) < 2:
    sys.exit(__doc__)
run = sys.argv[1]
out = sys.argv[2] if len(sys.argv) > 2 else "assets/checkpoints"
os.makedirs(out, exist_ok=True)
vae = read(os.path.join(run, "vae", "checkpoint.safetensors"))
kept = {k: v for k, v in vae.items() if k.startswith("vae.") or k.startswith("norm.")}
write(os.path.join(out, "vae.safetensors"), kept)
shutil.copyfile(os.path.join(run, "vae", "config.json"), os.path.join(out, "config.json"))
for stage in ("vae", "t2m", "sam"):
    state = os.path.join(run, stage, "state.json")
    if os.path.exists(state):
        shutil.copyfile(state, os.path.join(out, f"{stage}.state.json"))
print(f"{out}: vae.safetensors ({os.path.getsize(os.path.join(out, 'vae.safetensors')) / 1e6:.1f} MB), "
      f"config.json, state of {[s for s in ('vae', 't2m', 'sam') if os.path.exists(os.path.join(out, s + '.state.json'))]}")
