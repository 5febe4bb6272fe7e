#!/usr/bin/env python3
"""PyTorch reference of FlexMoGen's training step (src/train/stages.rs, batch_loss), checked against
candle and timed against it: the same weights, the same batch and random draws, the same loss.

`flexmogen bench --train --train-dump DIR` writes, per stage, DIR/<stage>/weights.safetensors (all
parameters before the step), batch.safetensors (the batch, every random draw and the detached
intermediates of the loss, and the loss), grads.safetensors (candle's gradient of every trained
parameter), after.safetensors (the trained parameters after one AdamW step) and step.json (shapes,
optimizer settings, the recipe, the model config), plus DIR/candle_train.json with candle's timing.

This script rebuilds the networks in plain PyTorch (the denoiser from torch_reference.py; the motion
VAE, style encoder and style decoder ported here from src/model/vae.rs and style.rs, all on the
same banded attention), recomputes each stage's loss from the dumped draws, checks the loss, the
gradients (relative L2 error per tensor) and the AdamW update against candle, then times forward
(loss), backward and the AdamW step, and prints candle / torch ratios. Only the stage's trained
parameters require gradients, as a PyTorch training script would have it (candle's backward computes
gradients of every variable the loss reaches; that difference is part of what the ratio measures).
See benches/README.md.
"""

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see torch_reference.py

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import load_file  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import torch_reference as tr  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
STAGES = ("vae", "style", "t2m", "sam")
PREFIXES = {
    "vae": lambda n: n.startswith("vae."),
    "style": lambda n: n.startswith("style_encoder.") or n.startswith("style_decoder."),
    "t2m": lambda n: n.startswith("denoiser.") and not n.startswith("denoiser.sam."),
    "sam": lambda n: n.startswith("denoiser.sam."),
}


class Blocks(tr.Denoiser):
    """Host of the pre-LN banded-attention block of any width (torch_reference's attention code)."""

    def __init__(self, params, d, heads, window):  # noqa: super().__init__ reads the denoiser config
        self.p, self.d, self.heads, self.k = params, d, heads, window

    def block(self, x, name, dk=None, dv=None):
        x = x + self.attn_banded(self.ln(x, name + ".ln1"), name + ".attn", dk, dv)
        return x + self.lin(F.silu(self.lin(self.ln(x, name + ".ln2"), name + ".mlp.fc1")),
                            name + ".mlp.fc2")


def mse(a, b):
    return ((a - b) ** 2).mean()


def kl(mu, logvar):
    return 0.5 * ((mu ** 2 + logvar.exp() - logvar) - 1.0).mean()


class Nets:
    """All networks on one parameter dict (full names, as in the VarMap)."""

    def __init__(self, params, step):
        cfg = step["config"]
        self.p = params
        self.cfg = cfg
        v, s = cfg["vae"], cfg["style"]
        self.vae = Blocks(params, v["width"], v["heads"], v["window"])
        self.latent = v["latent_dim"]
        self.se = Blocks(params, s["part_width"], s["heads"], s["window"])
        self.sd = Blocks(params, s["decoder_width"], s["heads"], s["window"])
        self.style_layers, self.decoder_layers = s["layers"], s["decoder_layers"]
        self.slots = step["style_columns"]  # [[name, columns], ...] in code order
        self.columns = [torch.tensor(c, dtype=torch.long) for _, c in self.slots]
        self.traj = slice(*step["trajectory_columns"])
        root = len(self.slots) - 1
        mask = torch.full((len(self.slots), len(self.slots)), -1e30)
        for a in range(len(self.slots)):
            mask[a, a] = 0.0
            mask[a, root] = 0.0
        self.part_mask = mask
        den = {k[len("denoiser."):]: t for k, t in params.items() if k.startswith("denoiser.")}
        self.den = tr.Denoiser(den, cfg)

    def lin(self, x, name):
        return F.linear(x, self.p[name + ".weight"], self.p[name + ".bias"])

    def ln(self, x, name):
        return F.layer_norm(x, (x.shape[-1],), self.p[name + ".weight"], self.p[name + ".bias"], 1e-5)

    # --- motion VAE (src/model/vae.rs) --------------------------------------------------------

    def down(self, x, name):
        b, l, c = x.shape
        xp = F.pad(x, (0, 0, 1, 1))
        a = xp[:, 0:l].reshape(b, l // 2, 2 * c)
        z = xp[:, 2:l + 2].reshape(b, l // 2, 2 * c)
        return self.lin(torch.cat([a, z], -1), name + ".proj")

    def up(self, x, name):
        def windows(h):
            n = h.shape[1]
            hp = F.pad(h, (0, 0, 1, 1))
            return torch.cat([hp[:, 0:n], hp[:, 1:n + 1], hp[:, 2:n + 2]], -1)

        b, l, c = x.shape
        if self.cfg["vae"].get("upsample", "sub_pixel") == "linear":
            # Linear interpolation at i -/+ 1/4 (ends repeated), then a kernel-3 convolution.
            prev = torch.cat([x[:, :1], x[:, :-1]], 1)
            nxt = torch.cat([x[:, 1:], x[:, -1:]], 1)
            h = torch.stack([0.75 * x + 0.25 * prev, 0.75 * x + 0.25 * nxt], 2).reshape(b, 2 * l, c)
            return self.lin(windows(h), name + ".proj")
        y = self.lin(windows(x), name + ".proj")
        return y.reshape(b, 2 * l, y.shape[-1] // 2)

    def vae_encode(self, x):
        h = self.lin(x, "vae.enc.in_proj")
        for i in range(2):
            h = self.vae.block(h, f"vae.enc.blocks.{i}")
            h = self.down(h, f"vae.enc.down.{i}")
        stats = self.lin(self.ln(h, "vae.enc.ln_out"), "vae.enc.to_stats")
        return stats[..., :self.latent], stats[..., self.latent:]

    def vae_decode(self, z):
        h = self.lin(z, "vae.dec.in_proj")
        for i in range(2):
            h = self.up(h, f"vae.dec.up.{i}")
            h = self.vae.block(h, f"vae.dec.blocks.{i}")
        return self.lin(self.ln(h, "vae.dec.ln_out"), "vae.dec.out_proj")

    # --- style encoder and decoder (src/model/style.rs) ---------------------------------------

    def mixing(self, x, name):
        m, s, d = x.shape
        h = self.se.heads
        dh = d // h
        y = self.ln(x, name + ".ln")

        def split(t):
            return t.reshape(m, s, h, dh).transpose(1, 2)

        q = split(self.lin(y, name + ".q") / math.sqrt(dh))
        k = split(self.lin(y, name + ".k"))
        v = split(self.lin(y, name + ".v"))
        att = torch.softmax(q @ k.transpose(-1, -2) + self.part_mask, dim=-1)
        out = (att @ v).transpose(1, 2).reshape(m, s, d)
        return x + self.lin(out, name + ".o")

    def style_encode(self, x):
        b, f, _ = x.shape
        s = len(self.slots)
        w = self.se.d
        emb = self.p["style_encoder.slot_embed"]
        parts = [self.lin(x[..., cols], f"style_encoder.input.{name}") + emb[i]
                 for i, ((name, _), cols) in enumerate(zip(self.slots, self.columns))]
        h = torch.stack(parts, 1).reshape(b * s, f, w)
        for i in range(self.style_layers):
            h = self.se.block(h, f"style_encoder.layers.{i}.temporal")
            hp = h.reshape(b, s, f, w).transpose(1, 2).reshape(b * f, s, w)
            hp = self.mixing(hp, f"style_encoder.layers.{i}.mixing")
            h = hp.reshape(b, f, s, w).transpose(1, 2).reshape(b * s, f, w)
        pooled = self.ln(h, "style_encoder.ln_out").mean(1)
        stats = self.lin(pooled, "style_encoder.head").reshape(b, s, 2 * w)
        return stats[..., :w].reshape(b, s * w), stats[..., w:].reshape(b, s * w)

    def erase(self, code):
        """The style code's content eraser, per slot: x - E (x - c) (StyleEncoder::erase)."""
        b = code.shape[0]
        proj, center = self.p["style_encoder.eraser.proj"], self.p["style_encoder.eraser.center"]
        s, w = center.shape
        d = (code.reshape(b, s, w) - center[None]).transpose(0, 1)  # (s, b, w)
        e = d @ proj.transpose(1, 2)
        return code - e.transpose(0, 1).reshape(b, s * w)

    def style_decode(self, traj, code, text):
        cond = (self.lin(code, "style_decoder.code_proj")
                + self.lin(text, "style_decoder.text_proj"))[:, None]
        h = self.lin(traj, "style_decoder.traj_proj") + cond
        for i in range(self.decoder_layers):
            h = self.sd.block(h, f"style_decoder.blocks.{i}")
        return self.lin(self.ln(h, "style_decoder.ln_out"), "style_decoder.out_proj")

    # --- denoiser (torch_reference.Denoiser) ------------------------------------------------------

    def denoise(self, z_t, t, text, text_mask, style=None, style_mask=None):
        d = self.den
        g = d.gpe(z_t.shape[1], d.gpe_length)[None]
        if style is None:
            m = text_mask[..., None]
            text_in = text * m + (1.0 - m) * d.p["null_text"]
            cond = d.lin(text_in, "text_proj") + d.lin(g[..., None], "gpe_proj")
            sam = None
        else:
            cond, sam = d.prepare(text, text_mask, style, style_mask, g)
        return d.step(z_t, t, cond, sam, "banded")


def stage_loss(stage, nets, b, rec, recipe):
    """batch_loss of src/train/stages.rs from the dumped draws `b`; fills `rec` with intermediates."""
    x = b["x"]
    if stage == "vae":
        mu, lv = nets.vae_encode(x)
        z = mu + (lv * 0.5).exp() * b["eps"]
        return mse(nets.vae_decode(z), x) + kl(mu, lv) * recipe["vae_kl"]
    if stage == "style":
        m = b["part_mask"]
        noisy = x * (1.0 - m) + b["part_noise"] * m
        mu, lv = nets.style_encode(noisy)
        code = mu + (lv * 0.5).exp() * b["eps"]
        rec_x = nets.style_decode(x[..., nets.traj], code, b["text"])
        return mse(rec_x, x) + kl(mu, lv) * recipe["style_kl"]
    with torch.no_grad():
        z0 = nets.vae_encode(x)[0]
    rec["z0"] = z0
    z_t = z0 * b["signal_scale"] + b["noise"] * b["noise_scale"]
    rec["z_t"] = z_t
    t, text, tm = b["t"], b["text"], b["text_mask"]
    if stage == "t2m":
        return mse(nets.denoise(z_t, t, text, tm), z0)
    bsz, n, _ = z_t.shape
    with torch.no_grad():
        codes = []
        k = 0
        while f"segment.{k}.x" in b:
            mu, lv = nets.style_encode(b[f"segment.{k}.x"])
            codes.append(nets.erase(mu + (lv * 0.5).exp() * b[f"segment.{k}.eps"]))
            k += 1
        rows = []
        for r in range(bsz):
            a, bb, ka = (int(v) for v in b["segments"][r].tolist())
            rows.append(torch.cat([codes[a].expand(ka, -1), codes[bb].expand(n - ka, -1)], 0))
        style = torch.stack(rows, 0)
        sx = nets.erase(nets.style_encode(b["other_x"])[0])
    rec["style"], rec["other_code"] = style, sx
    pred = nets.denoise(z_t, t, text, tm, style, b["style_mask"])
    recon = mse(pred, z0)
    sx_tok = sx[:, None].expand(bsz, n, sx.shape[1])
    pred_x = nets.denoise(z_t, t, text, tm, sx_tok, torch.ones(bsz, n))
    s_gen = nets.erase(nets.style_encode(nets.vae_decode(pred_x))[0])
    l_sty = ((s_gen - sx) ** 2).sum(-1).sqrt().mean()
    rec["recon_loss"], rec["style_loss"] = recon, l_sty
    return recon + l_sty * recipe["style_loss_weight"]


def rel(a, b):
    return ((a - b).norm() / b.norm().clamp_min(1e-30)).item()


def timed(fn, warmup, repeats):
    for _ in range(warmup):
        fn()
    parts = []
    for _ in range(repeats):
        parts.append(fn())
    return [statistics.median(p[i] for p in parts) for i in range(len(parts[0]))]


class StageRun:
    def __init__(self, stage, d):
        self.stage = stage
        self.step = json.loads((d / "step.json").read_text())
        self.weights = load_file(d / "weights.safetensors")
        self.batch = load_file(d / "batch.safetensors")
        self.grads = load_file(d / "grads.safetensors")
        self.after = load_file(d / "after.safetensors")
        self.trained = self.step["trained"]
        assert all(PREFIXES[stage](n) for n in self.trained), "unexpected trained set"

    def fresh(self):
        params = {k: v.clone().to(torch.float32) for k, v in self.weights.items()}
        for n in self.trained:
            params[n].requires_grad_(True)
        s = self.step
        opt = torch.optim.AdamW([params[n] for n in self.trained], lr=s["lr"],
                                betas=(s["beta1"], s["beta2"]), eps=s["eps"],
                                weight_decay=s["weight_decay"])
        return params, Nets(params, s), opt

    def check(self):
        """Loss, intermediates, gradients and the AdamW update of the first step against candle."""
        params, nets, opt = self.fresh()
        rec = {}
        loss = stage_loss(self.stage, nets, self.batch, rec, self.step["recipe"])
        out = {"loss_candle": self.batch["loss"].item(), "loss_torch": loss.item()}
        out["loss_rel"] = abs(out["loss_torch"] - out["loss_candle"]) / abs(out["loss_candle"])
        out["intermediates_max_abs"] = {
            k: (v - self.batch[k]).abs().max().item() for k, v in rec.items() if k in self.batch}
        loss.backward()
        g_rel = {n: rel(params[n].grad, self.grads[n]) for n in self.trained}
        flat_t = torch.cat([params[n].grad.flatten() for n in self.trained])
        flat_c = torch.cat([self.grads[n].flatten() for n in self.trained])
        out["grad_rel_global"] = rel(flat_t, flat_c)
        # Per tensor, relative to the tensor's own norm; tensors whose gradient is below 1e-4 of the
        # global norm (numerically nothing, e.g. biases after a normalization) use the global norm.
        floor = 1e-4 * flat_c.norm().item()
        worst = max(self.trained, key=lambda n: (params[n].grad - self.grads[n]).norm().item()
                    / max(self.grads[n].norm().item(), floor))
        out["grad_rel_worst"] = ((params[worst].grad - self.grads[worst]).norm().item()
                                 / max(self.grads[worst].norm().item(), floor))
        out["grad_rel_worst_tensor"] = worst
        out["grad_rel_median"] = statistics.median(g_rel.values())
        before = {n: params[n].detach().clone() for n in self.trained}
        opt.step()
        lr = self.step["lr"]
        upd = max(((params[n].detach() - before[n]) - (self.after[n] - before[n])).abs().max().item()
                  for n in self.trained)
        out["adamw_update_max_abs_over_lr"] = upd / lr
        return out

    def torch_grads(self, autocast):
        """Loss and flat gradient of the trained parameters, in fp32 or under bf16 autocast."""
        params, nets, _ = self.fresh()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            loss = stage_loss(self.stage, nets, self.batch, {}, self.step["recipe"])
        loss.float().backward()
        return loss.item(), {n: params[n].grad.float() for n in self.trained}

    def autocast_error(self):
        """How far PyTorch's own bf16 autocast lands from its fp32 step: the scale of error that bf16
        matrix products bring, against which candle's bf16 products are judged."""
        l32, g32 = self.torch_grads(False)
        lbf, gbf = self.torch_grads(True)
        flat32 = torch.cat([g32[n].flatten() for n in self.trained])
        flatbf = torch.cat([gbf[n].flatten() for n in self.trained])
        floor = 1e-4 * flat32.norm().item()
        worst = max((gbf[n] - g32[n]).norm().item() / max(g32[n].norm().item(), floor)
                    for n in self.trained)
        return {"loss_rel": abs(lbf - l32) / abs(l32), "grad_rel_global": rel(flatbf, flat32),
                "grad_rel_worst": worst}

    def time(self, warmup, repeats, autocast=False):
        params, nets, opt = self.fresh()
        recipe = self.step["recipe"]

        def one():
            t0 = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                loss = stage_loss(self.stage, nets, self.batch, {}, recipe)
            loss.item()
            t1 = time.perf_counter()
            loss.backward()
            t2 = time.perf_counter()
            opt.step()
            opt.zero_grad(set_to_none=True)
            t3 = time.perf_counter()
            return [(t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3, (t3 - t0) * 1e3]

        return timed(one, warmup, repeats)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dump", type=Path, default=REPO / "target/torch-train-reference")
    ap.add_argument("--bin", type=Path, default=REPO / "target/release/flexmogen")
    ap.add_argument("--data", type=Path, default=REPO / "data/built")
    ap.add_argument("--model", type=Path, default=REPO / "assets/models/default")
    ap.add_argument("--stage", action="append", choices=STAGES,
                    help="stages to run (repeatable; default all four)")
    ap.add_argument("--no-run", action="store_true", help="reuse the dump in --dump")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tol", type=float, default=1e-3, help="relative tolerance of loss and gradients")
    args = ap.parse_args()
    stages = args.stage or list(STAGES)
    torch.set_num_threads(args.threads)
    omp = os.environ["OMP_WAIT_POLICY"]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, OMP_WAIT_POLICY={omp}; "
          f"candle with RAYON_NUM_THREADS={args.threads}")
    if not args.no_run:
        cmd = [str(args.bin), "bench", "--train", "--train-dump", str(args.dump), "--data",
               str(args.data), "--model", str(args.model), "--steps", str(args.repeats),
               "--warmup", str(args.warmup)]
        for s in stages:
            cmd += ["--stage", s]
        env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
        subprocess.run(cmd, check=True, env=env)
    report = json.loads((args.dump / "candle_train.json").read_text())
    candle = {s["stage"]: s for s in report["stages"]}
    products = report.get("matrix_products", "f32")
    print(f"candle's matrix products: {products}")
    results = {}
    ok = True
    for stage in stages:
        run = StageRun(stage, args.dump / stage)
        chk = run.check()
        ac = run.autocast_error()
        fwd, bwd, adam, step = run.time(args.warmup, args.repeats)
        afwd, abwd, aadam, astep = run.time(args.warmup, args.repeats, autocast=True)
        c = candle[stage]
        res = {"check": chk, "autocast_vs_fp32": ac,
               "torch_ms": {"forward": fwd, "backward": bwd, "optimizer": adam, "step": step},
               "torch_autocast_ms": {"forward": afwd, "backward": abwd, "optimizer": aadam,
                                     "step": astep},
               "candle_ms": {k: c[k]["median_ms"] for k in ("forward", "backward", "optimizer",
                                                              "step")},
               "load_torch": os.getloadavg()[0]}
        # f32 and bf16x3 products must match torch's fp32 step within --tol; one bf16 product per
        # matrix product is held to what torch's own bf16 autocast does (within 1.5x of its error).
        if products == "bf16":
            bound = {k: max(args.tol, 1.5 * ac[k]) for k in ("loss_rel", "grad_rel_global",
                                                              "grad_rel_worst")}
        else:
            bound = {k: args.tol for k in ("loss_rel", "grad_rel_global", "grad_rel_worst")}
        res["bounds"] = bound
        good = all(chk[k] <= bound[k] for k in bound)
        res["pass"] = good
        ok &= good
        results[stage] = res
        inter = ", ".join(f"{k} {v:.2g}" for k, v in chk["intermediates_max_abs"].items())
        print(f"\n{stage} ({c['batch']} x {c['frames']}, {c['parameters']} trained): loss candle "
              f"{chk['loss_candle']:.6g} torch {chk['loss_torch']:.6g} (rel {chk['loss_rel']:.2g}); "
              f"grads rel L2 global {chk['grad_rel_global']:.2g}, median tensor "
              f"{chk['grad_rel_median']:.2g}, worst {chk['grad_rel_worst']:.2g} "
              f"({chk['grad_rel_worst_tensor']}); AdamW update max-abs diff "
              f"{chk['adamw_update_max_abs_over_lr']:.2g} lr; {'PASS' if good else 'FAIL'}")
        if inter:
            print(f"  detached intermediates vs candle, max-abs: {inter}")
        print(f"  torch bf16 autocast vs torch fp32: loss rel {ac['loss_rel']:.2g}, grads rel L2 "
              f"global {ac['grad_rel_global']:.2g}, worst {ac['grad_rel_worst']:.2g}; bounds "
              f"loss {bound['loss_rel']:.2g}, global {bound['grad_rel_global']:.2g}, worst "
              f"{bound['grad_rel_worst']:.2g}")
    print(f"\nmedian ms of {args.repeats} steps after {args.warmup} warm-up, {args.threads} threads "
          f"(candle / torch ratio in brackets):")
    print(f"  {'stage':>6} {'forward':>22} {'backward':>22} {'AdamW':>20} {'step':>22}")
    for stage, r in results.items():
        cells = []
        for k, wdt in (("forward", 22), ("backward", 22), ("optimizer", 20), ("step", 22)):
            c, t = r["candle_ms"][k], r["torch_ms"][k]
            cells.append(f"{c:.1f} / {t:.1f} ({c / t:.2f}x)".rjust(wdt))
        print(f"  {stage:>6} " + " ".join(cells))
    tc = sum(r["candle_ms"]["step"] for r in results.values())
    tt = sum(r["torch_ms"]["step"] for r in results.values())
    print(f"  {'total':>6} step candle {tc:.1f} ms, torch {tt:.1f} ms ({tc / tt:.2f}x)")
    print("\nstep against torch under bf16 autocast (candle / torch autocast, and torch fp32's speed-up"
          " over autocast):")
    for stage, r in results.items():
        c, a, t = r["candle_ms"]["step"], r["torch_autocast_ms"]["step"], r["torch_ms"]["step"]
        print(f"  {stage:>6} {c:.1f} / {a:.1f} ({c / a:.2f}x); fp32 {t:.1f} ms")
    print("\ncandle's speed-up over torch fp32 per stage (torch ms / candle ms): " + ", ".join(
        f"{s} {r['torch_ms']['step'] / r['candle_ms']['step']:.2f}x" for s, r in results.items()))
    (args.dump / "train_comparison.json").write_text(json.dumps(
        {"stages": results, "torch": torch.__version__, "omp_wait_policy": omp,
         "candle_matrix_products": products,
         "threads": args.threads, "repeats": args.repeats, "warmup": args.warmup}, indent=2))
    print(f"\nloss and gradients within their bounds: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
