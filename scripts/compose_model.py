#!/usr/bin/env python3
"""Compose a model folder from a base model and the networks of training checkpoints.

    scripts/compose_model.py BASE_DIR OUT_DIR PREFIX=CHECKPOINT [PREFIX=CHECKPOINT ...]

Every tensor of BASE_DIR/model.safetensors whose name starts with PREFIX (for example `vae.`) is taken
from CHECKPOINT instead; `norm.` (the feature normalization) comes with the first checkpoint that has it.
config.json and classifiers.safetensors are copied from BASE_DIR. Used to judge a retrained stage (the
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


def main(argv):
    if len(argv) < 4:
        sys.exit(__doc__)
    base, out = argv[1], argv[2]
    model = read(os.path.join(base, "model.safetensors"))
    norm_done = False
    for spec in argv[3:]:
        prefix, _, ckpt = spec.partition("=")
        if not ckpt:
            sys.exit(f"{spec}: expected PREFIX=CHECKPOINT")
        src = read(ckpt)
        names = [k for k in model if k.startswith(prefix)]
        if not names:
            sys.exit(f"{base}: no tensor starts with {prefix!r}")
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
    for f in ("config.json", "classifiers.safetensors"):
        if os.path.exists(os.path.join(base, f)):
            shutil.copyfile(os.path.join(base, f), os.path.join(out, f))


if __name__ == "__main__":
    main(sys.argv)
