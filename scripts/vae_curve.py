#!/usr/bin/env python3
"""The VAE's learning curve in motion quality: each snapshot of a VAE run, composed into the base model
(scripts/compose_model.py) and judged by `flexmogen eval --only vae --quick` on held-out takes, as one
CSV row of step, the round trip's jerk, high-frequency share, gait periodicity, slide share and skating.

    scripts/vae_curve.py SNAPSHOT_DIR DATA_DIR OUT.csv [--cases 12] [--base assets/models/default]

SNAPSHOT_DIR holds step_N.safetensors files (copies of the run's checkpoint.safetensors as it is written).
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
ap = argparse.ArgumentParser()
ap.add_argument("snapshots")
ap.add_argument("data")
ap.add_argument("out")
ap.add_argument("--cases", type=int, default=12)
ap.add_argument("--base", default="assets/models/default")
ap.add_argument("--config", help="the run's config.json (default: SNAPSHOT_DIR/../config.json)")
ap.add_argument("--bin", default=os.environ.get("FLEXMOGEN_BIN", "target/release/flexmogen"))
a = ap.parse_args()
config = a.config or os.path.join(a.snapshots, os.pardir, "config.json")

steps = sorted(
    (int(m.group(1)), f)
    for f in os.listdir(a.snapshots)
    if (m := re.fullmatch(r"step_(\d+)\.safetensors", f))
)
rows = ["step,jerk,high_frequency,periodicity,slide,skating"]
real = None
for step, f in steps:
    with tempfile.TemporaryDirectory() as tmp:
        model = os.path.join(tmp, "model")
        subprocess.run([sys.executable, os.path.join(here, "compose_model.py"), a.base, model,
                        "--config-from", config, "vae.=" + os.path.join(a.snapshots, f)],
                       check=True, stdout=subprocess.DEVNULL)
        report = os.path.join(tmp, "vae.md")
        subprocess.run([a.bin, "eval", "--model", model, "--data", a.data, "--out", report, "--only", "vae",
                        "--quick", "--cases", str(a.cases), "--seeds", "1",
                        "--classifiers", os.path.join(a.base, "classifiers.safetensors")],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        md = open(report).read()
    # The first split's tables: the single-style row (skating) and the motion-quality row.
    first = lambda v: v.split(" ± ")[0].strip()
    rt = [l for l in md.splitlines() if l.startswith("| Real through the VAE")]
    single, quality = rt[0].split("|"), rt[1].split("|")
    if real is None:
        rq = [l for l in md.splitlines() if l.startswith("| Real |")][1].split("|")
        real = [first(v) for v in rq[2:6]]
    rows.append(",".join([str(step)] + [first(v) for v in quality[2:6]] + [first(single[7])]))
    print(rows[-1], flush=True)
rows.append("real," + ",".join(real) + ",")
with open(a.out, "w") as f:
    f.write("\n".join(rows) + "\n")
