#!/usr/bin/env python3
"""Keep what a later run of scripts/train_motion_chain.sh resumes from, in the repository:

    scripts/keep_checkpoints.py RUN_DIR [OUT_DIR] [--no-t2m]   (default OUT_DIR: assets/checkpoints)

writes, for each stage the run has finished or checkpointed:
  - OUT_DIR/vae.safetensors: the VAE stage's own networks (`vae.*`, `norm.*`), before t2m folds the
    latent standardization into them;
  - OUT_DIR/t2m.safetensors: the t2m stage's whole checkpoint (the denoiser on that latent space, with the
    folded VAE and the style networks it trained beside); --no-t2m leaves it out when the shipped model
    holds these weights already (SAM trains only `denoiser.sam.*` and the eraser);
  - OUT_DIR/style.safetensors: the style stage's own networks (`style_encoder.*`, `style_decoder.*`),
    when the run trained one (the contrastive style encoder SAM reads);
  - OUT_DIR/sam.safetensors: only the tensors the SAM stage changed against the t2m checkpoint (its
    weights, the eraser, and the style networks when the style stage retrained them);
  - OUT_DIR/config.json (the run's model config) and OUT_DIR/STAGE.state.json (step, RNG and time).
"""
import os
import shutil
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compose_model import read, write  # noqa: E402

args = [a for a in sys.argv[1:] if not a.startswith("--")]
if not args:
    sys.exit(__doc__)
run = args[0]
out = args[1] if len(args) > 1 else "assets/checkpoints"
keep_t2m = "--no-t2m" not in sys.argv
os.makedirs(out, exist_ok=True)


def ckpt(stage):
    return os.path.join(run, stage, "checkpoint.safetensors")


written = []
vae = read(ckpt("vae"))
write(os.path.join(out, "vae.safetensors"),
      {k: v for k, v in vae.items() if k.startswith("vae.") or k.startswith("norm.")})
written.append("vae.safetensors")
shutil.copyfile(os.path.join(run, "vae", "config.json"), os.path.join(out, "config.json"))
if os.path.exists(ckpt("t2m")):
    t2m = read(ckpt("t2m"))
    if keep_t2m:
        write(os.path.join(out, "t2m.safetensors"), t2m)
        written.append("t2m.safetensors")
    elif os.path.exists(os.path.join(out, "t2m.safetensors")):
        os.remove(os.path.join(out, "t2m.safetensors"))
    if os.path.exists(ckpt("sam")):
        sam = read(ckpt("sam"))
        write(os.path.join(out, "sam.safetensors"), {k: v for k, v in sam.items() if t2m.get(k) != v})
        written.append("sam.safetensors")
if os.path.exists(os.path.join(run, "style", "state.json")):
    style = read(ckpt("style"))
    write(os.path.join(out, "style.safetensors"),
          {k: v for k, v in style.items()
           if (k.startswith("style_encoder.") or k.startswith("style_decoder."))
           and not k.startswith("style_encoder.eraser.")})
    written.append("style.safetensors")
for stage in ("vae", "t2m", "style", "sam"):
    state = os.path.join(run, stage, "state.json")
    if os.path.exists(state):
        shutil.copyfile(state, os.path.join(out, f"{stage}.state.json"))
        written.append(f"{stage}.state.json")
print(", ".join(f"{out}/{f} ({os.path.getsize(os.path.join(out, f)) / 1e6:.1f} MB)" for f in written))
