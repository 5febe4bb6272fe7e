#!/usr/bin/env python3
"""Compose a model folder from a base model and the networks of training checkpoints.

    scripts/compose_model.py BASE_DIR OUT_DIR [--config-from CONFIG] PREFIX=CHECKPOINT [PREFIX=CHECKPOINT ...]

Every tensor of BASE_DIR/model.safetensors whose name starts with PREFIX (for example `vae.`) is taken
from CHECKPOINT instead; `norm.` (the feature normalization) comes with the first checkpoint that has it.
config.json and classifiers.safetensors are copied from BASE_DIR. A checkpoint whose network has
another structure (for example the VAE's `upsample`) needs that network's config section: it is taken
from --config-from, else from the config.json beside the checkpoint (a training run writes one), and
then the prefix's tensors are all taken from the checkpoint whatever their shapes. Used to judge a retrained stage (the
VAE alone: `flexmogen eval --only vae`) before the later stages are trained on it, and to seed a
stage's previous-stage checkpoint from shipped weights. Plain Python, no packages: safetensors is a
little-endian u64 header length, a JSON header and the raw bytes.
"""
import json
import os
import shutil
import struct
import sys
import tempfile


def read(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    body = data[8 + n :]
    tensors = {}
    for name, meta in header.items():
        if name == "__metadata__":
            continue
        a, b = meta["data_offsets"]
        tensors[name] = (meta["dtype"], meta["shape"], body[a:b])
    return tensors


def write(path, tensors):
    header, chunks, offset = {}, [], 0
    for name in sorted(tensors):
        dtype, shape, raw = tensors[name]
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [offset, offset + len(raw)]}
        chunks.append(raw)
        offset += len(raw)
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for c in chunks:
            f.write(c)
    os.replace(tmp, path)


# The config section that describes the networks under each tensor-name prefix.
SECTIONS = {"vae.": "vae", "style_encoder.": "style", "style_decoder.": "style", "denoiser.": "denoiser"}


def main(argv):
    argv = list(argv)
    config_from = None
    if "--config-from" in argv:
        i = argv.index("--config-from")
        config_from = argv[i + 1]
        del argv[i : i + 2]
    if len(argv) < 4:
        sys.exit(__doc__)
    base, out = argv[1], argv[2]
    model = read(os.path.join(base, "model.safetensors"))
    with open(os.path.join(base, "config.json")) as f:
        config = json.load(f)
    norm_done = False
    for spec in argv[3:]:
        prefix, _, ckpt = spec.partition("=")
        if not ckpt:
            sys.exit(f"{spec}: expected PREFIX=CHECKPOINT")
        src = read(ckpt)
        names = [k for k in model if k.startswith(prefix)]
        if not names:
            sys.exit(f"{base}: no tensor starts with {prefix!r}")
        beside = os.path.join(os.path.dirname(os.path.abspath(ckpt)), "config.json")
        cfg_path = config_from or (beside if os.path.exists(beside) else None)
        section = SECTIONS.get(prefix)
        if cfg_path and section:
            with open(cfg_path) as f:
                theirs = json.load(f)
            config[section] = theirs[section]
        if cfg_path and section and config[section] != read_section(base, section):
            # Another structure: the prefix's tensors are the checkpoint's, whatever their shapes.
            for k in names:
                del model[k]
            names = [k for k in src if k.startswith(prefix)]
            for k in names:
                model[k] = src[k]
        else:
            for k in names:
                if k not in src:
                    sys.exit(f"{ckpt}: no tensor {k}")
                if src[k][1] != model[k][1]:
                    sys.exit(f"{ckpt}: {k} has shape {src[k][1]}, the base model {model[k][1]}")
                model[k] = src[k]
        if not norm_done and "norm.mean" in src:
            model["norm.mean"], model["norm.std"] = src["norm.mean"], src["norm.std"]
            norm_done = True
        print(f"{len(names)} tensors {prefix}* from {ckpt}")
    os.makedirs(out, exist_ok=True)
    write(os.path.join(out, "model.safetensors"), model)
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(config, f, indent=2)
        f.write("\n")
    for f in ("classifiers.safetensors", "classifiers_all.safetensors", "vocabulary.json", "manner_gate.json"):
        if os.path.exists(os.path.join(base, f)):
            shutil.copyfile(os.path.join(base, f), os.path.join(out, f))


def read_section(base, section):
    with open(os.path.join(base, "config.json")) as f:
        return json.load(f)[section]


if __name__ == "__main__":
    main(sys.argv)
