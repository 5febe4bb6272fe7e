#!/usr/bin/env python3
"""Independent PyTorch reference of FlexMoGen's latent denoiser (src/model/denoiser.rs and
src/model/attention.rs), checked against candle's output and timed against it.

It reads the model folder (config.json + model.safetensors, parameters `denoiser.*`) and the dump that
`flexmogen bench --reference-dump DIR` writes (inputs.safetensors, output.safetensors,
candle_timing.json), rebuilds the network from the paper's formulas in plain PyTorch, and compares.
By default it runs the Rust binary itself right before timing torch, so both are timed back to back
on the same machine in the same invocation. See benches/README.md.

The network, per token: h0 = W_in z_t + time(t) + W_c c~ + W_g gpe, with c~ the text embedding or the
learned null embedding where the row has no text; then pre-LN blocks x += Attn(LN1 x), x += MLP(LN2 x)
(SiLU); then W_out LN(x). Attention is sliding-window (+-K tokens) with relative position vectors
concatenated into keys and values, k_j^(i) = W^k [x_j || p_{j-i}] + b^k + dK_j (values alike), where
dK = G_K(P_K s) * style_mask is SAM's key bias (shared by all heads).

Three implementations of that attention, all checked against candle and all timed:

* `literal`: the formula as written. For every query i and offset o in -K..K the key input
  [x_{i+o} || p_o] is built and projected with the full W^k = [W^k_x | W^k_p]. No algebraic tricks
  (candle splits W^k and uses skewing); the most independent check, and slow (timed only with
  --time-literal).
* `dense`: the split form (content keys once per token + per-offset position biases), as dense N x N
  logits with a band mask; position terms moved between offset and key layouts with gather/scatter.
* `banded`: the split form on unfolded (N, 2K+1) windows; O(N K), the fairest speed comparison.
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

# PyTorch's OpenMP threads spin while waiting by default; on a machine whose cores are shared with
# other work (the case here) that spinning makes every parallel region wait for descheduled threads
# and torch times come out 10-50x slower and erratic. Sleeping waits are the fair setting there; set
# OMP_WAIT_POLICY=ACTIVE to measure torch's default. Must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import load_file  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
VARIANTS = ("literal", "dense", "banded")


class Denoiser:
    """The denoiser as plain tensor operations on the loaded parameters (no nn.Module needed)."""

    def __init__(self, params, cfg):
        c = cfg["denoiser"]
        self.p = params
        self.d = c["width"]
        self.layers = c["layers"]
        self.heads = c["heads"]
        self.k = c["window"]
        self.gpe_length = float(c["gpe_length"])
        half = self.d // 2
        i = torch.arange(half, dtype=torch.float64)
        self.freqs = torch.exp(-math.log(10000.0) * i / half).to(torch.float32)

    def lin(self, x, name):
        return F.linear(x, self.p[name + ".weight"], self.p[name + ".bias"])

    def ln(self, x, name):
        return F.layer_norm(x, (self.d,), self.p[name + ".weight"], self.p[name + ".bias"], 1e-5)

    @staticmethod
    def gpe(total, length):
        """1 at either end, raised cosine to 0 at `length` tokens from the nearest end, 0 inside."""
        i = torch.arange(total)
        e = torch.minimum(i, (total - 1) - i).to(torch.float32)
        g = 0.5 * (1.0 + torch.cos(math.pi * e / length))
        return torch.where(e >= length, torch.zeros_like(g), g)

    def time_embedding(self, t):
        a = t.to(torch.float32)[:, None] * self.freqs[None, :]
        e = torch.cat([torch.sin(a), torch.cos(a)], dim=1)
        return self.lin(F.silu(self.lin(e, "time.fc1")), "time.fc2")

    def prepare(self, text, text_mask, style, style_mask, gpe):
        """Per-token condition W_c c~ + W_g gpe, and every layer's masked SAM biases (dK, dV)."""
        m = text_mask[..., None]
        text_in = text * m + (1.0 - m) * self.p["null_text"]
        cond = self.lin(text_in, "text_proj") + self.lin(gpe[..., None], "gpe_proj")
        sm = style_mask[..., None]
        sam = []
        for i in range(self.layers):
            s = f"sam.{i}"
            dk = self.lin(self.lin(style, s + ".k_proj"), s + ".k_gate") * sm
            dv = self.lin(self.lin(style, s + ".v_proj"), s + ".v_gate") * sm
            sam.append((dk, dv))
        return cond, sam

    # --- attention ------------------------------------------------------------------------------

    def _heads(self, x):
        b, n, _ = x.shape
        return x.view(b, n, self.heads, -1).transpose(1, 2)  # (B, H, N, dh)

    def _pos_biases(self, a):
        """Per-offset position parts W^k_p p_o and W^v_p p_o, per head: (H, W, dh) each."""
        w = 2 * self.k + 1
        bk = self.p[a + ".rel_pos"] @ self.p[a + ".k_pos"].T  # (W, d)
        bv = self.p[a + ".rel_pos"] @ self.p[a + ".v_pos"].T
        return (bk.view(w, self.heads, -1).transpose(0, 1),
                bv.view(w, self.heads, -1).transpose(0, 1))

    def _window_valid(self, n):
        """(N, W): key i + o - K lies inside the sequence."""
        w = 2 * self.k + 1
        key = torch.arange(n)[:, None] + torch.arange(w)[None, :] - self.k
        return (key >= 0) & (key < n)

    def attn_literal(self, x, a, dk, dv):
        b, n, d = x.shape
        kk, w, h = self.k, 2 * self.k + 1, self.heads
        dh = d // h
        q = self.lin(x, a + ".q") / math.sqrt(dh)
        rel_pos = self.p[a + ".rel_pos"]  # (W, pos_dim), row o + K is p_o
        # Window of every query: x_{i+o}, o = -K..K (zeros outside; masked below).
        xw = F.pad(x, (0, 0, kk, kk)).unfold(1, w, 1).transpose(2, 3)  # (B, N, W, d)
        pw = rel_pos[None, None].expand(b, n, w, rel_pos.shape[1])
        inp = torch.cat([xw, pw], dim=-1)  # [x_j || p_{j-i}]
        wk = torch.cat([self.p[a + ".k.weight"], self.p[a + ".k_pos"]], dim=1)  # W^k = [W^k_x | W^k_p]
        wv = torch.cat([self.p[a + ".v.weight"], self.p[a + ".v_pos"]], dim=1)
        keys = F.linear(inp, wk, self.p[a + ".k.bias"])  # (B, N, W, d)
        vals = F.linear(inp, wv, self.p[a + ".v.bias"])
        if dk is not None:
            keys = keys + F.pad(dk, (0, 0, kk, kk)).unfold(1, w, 1).transpose(2, 3)
            vals = vals + F.pad(dv, (0, 0, kk, kk)).unfold(1, w, 1).transpose(2, 3)
        keys = keys.view(b, n, w, h, dh)
        vals = vals.view(b, n, w, h, dh)
        logits = torch.einsum("bnhd,bnwhd->bhnw", q.view(b, n, h, dh), keys)
        logits = logits.masked_fill(~self._window_valid(n), float("-inf"))
        att = torch.softmax(logits, dim=-1)
        out = torch.einsum("bhnw,bnwhd->bnhd", att, vals).reshape(b, n, d)
        return self.lin(out, a + ".o")

    def _qkv_split(self, x, a, dk, dv):
        dh = self.d // self.heads
        q = self.lin(x, a + ".q") / math.sqrt(dh)
        k = self.lin(x, a + ".k")
        v = self.lin(x, a + ".v")
        if dk is not None:
            k = k + dk
            v = v + dv
        return self._heads(q), self._heads(k), self._heads(v)

    def attn_dense(self, x, a, dk, dv):
        b, n, d = x.shape
        kk, w = self.k, 2 * self.k + 1
        qh, kh, vh = self._qkv_split(x, a, dk, dv)
        bk, bv = self._pos_biases(a)
        off = torch.arange(n)[None, :] - torch.arange(n)[:, None]  # j - i
        band = off.abs() <= kk
        oi = (off + kk).clamp(0, w - 1).expand(b, self.heads, n, n)
        content = qh @ kh.transpose(-1, -2)  # (B, H, N, N)
        rel = torch.gather(torch.einsum("bhnd,hwd->bhnw", qh, bk), 3, oi)
        logits = (content + rel).masked_fill(~band, float("-inf"))
        att = torch.softmax(logits, dim=-1)
        att_rel = torch.zeros(b, self.heads, n, w, dtype=att.dtype).scatter_add_(3, oi, att)  # 0 off-band
        out = att @ vh + torch.einsum("bhnw,hwd->bhnd", att_rel, bv)
        return self.lin(out.transpose(1, 2).reshape(b, n, d), a + ".o")

    def attn_banded(self, x, a, dk, dv):
        b, n, d = x.shape
        kk, w = self.k, 2 * self.k + 1
        qh, kh, vh = self._qkv_split(x, a, dk, dv)
        bk, bv = self._pos_biases(a)
        kw = F.pad(kh, (0, 0, kk, kk)).unfold(2, w, 1)  # (B, H, N, dh, W)
        vw = F.pad(vh, (0, 0, kk, kk)).unfold(2, w, 1)
        logits = torch.einsum("bhnd,bhndw->bhnw", qh, kw) + torch.einsum("bhnd,hwd->bhnw", qh, bk)
        logits = logits.masked_fill(~self._window_valid(n), float("-inf"))
        att = torch.softmax(logits, dim=-1)
        out = torch.einsum("bhnw,bhndw->bhnd", att, vw) + torch.einsum("bhnw,hwd->bhnd", att, bv)
        return self.lin(out.transpose(1, 2).reshape(b, n, d), a + ".o")

    # --- the network ----------------------------------------------------------------------------

    def step(self, z_t, t, cond, sam, variant):
        """One evaluation with prepared conditions (what every sampling step runs)."""
        attn = getattr(self, "attn_" + variant)
        h = self.lin(z_t, "in_proj") + cond + self.time_embedding(t)[:, None, :]
        for i in range(self.layers):
            l = f"layers.{i}"
            dk, dv = sam[i] if sam is not None else (None, None)
            h = h + attn(self.ln(h, l + ".ln1"), l + ".attn", dk, dv)
            h = h + self.lin(F.silu(self.lin(self.ln(h, l + ".ln2"), l + ".mlp.fc1")), l + ".mlp.fc2")
        return self.lin(self.ln(h, "ln_out"), "out_proj")

    def forward(self, inp, variant):
        """From the raw inputs: GPE, prepare, step."""
        g = self.gpe(inp["z_t"].shape[1], self.gpe_length)[None]
        cond, sam = self.prepare(inp["text"], inp["text_mask"], inp["style"], inp["style_mask"], g)
        return self.step(inp["z_t"], inp["t"], cond, sam, variant)


def timed(fn, warmup, repeats):
    """(median wall ms, mean process-CPU ms) per call, after warm-up."""
    for _ in range(warmup):
        fn()
    wall = []
    c0 = time.process_time()
    for _ in range(repeats):
        s = time.perf_counter()
        fn()
        wall.append((time.perf_counter() - s) * 1e3)
    return statistics.median(wall), (time.process_time() - c0) * 1e3 / repeats


def load_avg():
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def torch_worker(args):
    """One round of the torch side (a fresh process): the checks against the dump (with --check)
    and the timings, as JSON on stdout."""
    torch.set_num_threads(args.threads)
    cfg = json.loads((args.model / "config.json").read_text())
    params = {k[len("denoiser."):]: v.to(torch.float32)
              for k, v in load_file(args.model / "model.safetensors").items()
              if k.startswith("denoiser.")}
    net = Denoiser(params, cfg)
    timed_variants = VARIANTS if args.time_literal else VARIANTS[1:]
    precisions = args.matmul.split(",")
    candle = {p: json.loads((args.dump / p / "candle_timing.json").read_text()) for p in precisions}
    inp = load_file(args.dump / precisions[0] / "inputs.safetensors")
    outs = {p: load_file(args.dump / p / "output.safetensors") for p in precisions}
    out = outs[precisions[0]]
    res = {"timed_variants": timed_variants}
    with torch.inference_mode():
        if args.check:
            log = []
            gates = max(params[f"sam.{i}.{g}_gate.weight"].abs().max().item()
                        for i in range(net.layers) for g in "kv")
            log.append(f"torch {torch.__version__}, {torch.get_num_threads()} threads; "
                       f"{len(params)} denoiser tensors from {args.model}; "
                       f"max |SAM gate weight| = {gates:.3g}")
            g = net.gpe(inp["z_t"].shape[1], net.gpe_length)[None]
            gpe_diff = (g - inp["gpe"]).abs().max().item()
            cond, sam = net.prepare(inp["text"], inp["text_mask"], inp["style"],
                                    inp["style_mask"], g)
            cond_diff = (cond - out["cond"]).abs().max().item()
            log.append(f"inputs: z_t {tuple(inp['z_t'].shape)}, t = {inp['t'].tolist()}, "
                       f"rows {inp['text'].shape[0]}, text tokens per row "
                       f"{inp['text_mask'].sum(1).tolist()}, style tokens per row "
                       f"{inp['style_mask'].sum(1).tolist()}")
            log.append(f"gpe (recomputed) vs dump: max-abs {gpe_diff:.3g}; "
                       f"prepared condition vs candle: max-abs {cond_diff:.3g}")
            diffs = {}
            ref = out["x0"]
            # How far each condition path moves candle's output: the check is only as strong as
            # these are large compared with the tolerance.
            log.append(f"candle rows: |G(c,0) - G(0,0)| max {(ref[1] - ref[0]).abs().max().item():.3g}, "
                       f"|G(0,s) - G(0,0)| max {(ref[2] - ref[0]).abs().max().item():.3g}")
            for v in VARIANTS:
                y = net.forward(inp, v)
                diffs[v] = (y - ref).abs().max().item()
                log.append(f"x0 [{v:>7}] vs candle: max-abs {diffs[v]:.3g} "
                           f"(|x0| max {ref.abs().max().item():.3g}, shape {tuple(y.shape)})")
            # candle's reduced-precision products against torch's fp32 (dense) output.
            y = net.forward(inp, "dense")
            reduced = {p: (outs[p]["x0"] - y).abs().max().item() for p in precisions}
            for p in precisions:
                log.append(f"x0 candle [{p:>6}] vs torch dense fp32: max-abs {reduced[p]:.3g}")
            with torch.autocast("cpu", dtype=torch.bfloat16):
                yb = net.forward(inp, "dense").float()
            reduced["torch_bf16_autocast"] = (yb - y).abs().max().item()
            log.append(f"x0 torch dense bf16 autocast vs torch dense fp32: max-abs "
                       f"{reduced['torch_bf16_autocast']:.3g}")
            res["check"] = {"log": log, "diffs": diffs, "gpe_diff": gpe_diff,
                            "cond_diff": cond_diff, "reduced": reduced}
        g = inp["gpe"]
        cond, sam = net.prepare(inp["text"], inp["text_mask"], inp["style"], inp["style_mask"], g)
        for p in precisions:
            c = candle[p]
            res.update({f"candle {p}_step": c["step_ms_median"], f"candle {p}_full": c["full_ms_median"],
                        f"candle {p}_step_cpu": c["step_cpu_ms_mean"]})
        res.update({"load_candle": candle[precisions[0]]["load_average"], "load_torch": load_avg()})
        for v in timed_variants:
            res[v + "_step"], res[v + "_step_cpu"] = timed(
                lambda: net.step(inp["z_t"], inp["t"], cond, sam, v), args.warmup, args.repeats)
            res[v + "_full"], _ = timed(lambda: net.forward(inp, v), args.warmup, args.repeats)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                res[v + " bf16_step"], res[v + " bf16_step_cpu"] = timed(
                    lambda: net.step(inp["z_t"], inp["t"], cond, sam, v), args.warmup, args.repeats)
                res[v + " bf16_full"], _ = timed(lambda: net.forward(inp, v), args.warmup,
                                                 args.repeats)
    print(json.dumps(res))
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=REPO / "assets/models/default")
    ap.add_argument("--dump", type=Path, default=REPO / "target/torch-reference")
    ap.add_argument("--bin", type=Path, default=REPO / "target/release/flexmogen")
    ap.add_argument("--no-run", action="store_true",
                    help="use the dump already in --dump instead of running the binary first")
    ap.add_argument("--rounds", type=int, default=5,
                    help="candle-then-torch timing rounds, alternated (medians over rounds reported)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--matmul", default="f32,bf16x3,bf16",
                    help="candle's linear-layer precisions to time (FLEXMOGEN_MATMUL), the first "
                         "checked against --tol; on a CPU without AMX the others run as f32")
    ap.add_argument("--time-literal", action="store_true",
                    help="also time the literal variant (checked always; ~50x slower than banded)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--check", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.worker:
        return torch_worker(args)

    omp = os.environ["OMP_WAIT_POLICY"]
    print(f"OMP_WAIT_POLICY={omp}; candle runs with FLEXMOGEN_THREADS={args.threads} "
          "(its step split over that many threads, one thread per matrix product)")
    rounds = []
    first = None
    for r in range(max(1, args.rounds)):
        for p in ([] if args.no_run else args.matmul.split(",")):
            cmd = [str(args.bin), "bench", "--reference-dump", str(args.dump / p),
                   "--model", str(args.model), "--repeats", str(args.repeats)]
            env = dict(os.environ, FLEXMOGEN_THREADS=str(args.threads), RAYON_NUM_THREADS="1",
                       FLEXMOGEN_MATMUL=p)
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
        # torch runs in a child process of its own: with OMP_WAIT_POLICY=ACTIVE its thread pool
        # spins on the cores after its work is done, and in this process it would still be spinning
        # while the next round's candle binary runs, slowing candle (it needs both cores).
        cmd = [sys.executable, __file__, "--worker", "--model", str(args.model), "--dump",
               str(args.dump), "--repeats", str(args.repeats), "--warmup", str(args.warmup),
               "--threads", str(args.threads), "--matmul", args.matmul] \
            + (["--check"] if r == 0 else []) \
            + (["--time-literal"] if args.time_literal else [])
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        if r == 0:
            first = res.pop("check")
            for line in first["log"]:
                print(line)
        rounds.append(res)
        timed_variants = res.pop("timed_variants")
        print(f"round {r + 1}: "
              + ", ".join(f"candle {p} {res['candle ' + p + '_step']:.2f}"
                          for p in args.matmul.split(","))
              + f" ms (load {res['load_candle']:.2f}); "
              + ", ".join(f"torch {v} {res[v + '_step']:.2f}, {v} bf16 {res[v + ' bf16_step']:.2f}"
                          for v in timed_variants)
              + f" ms (load {res['load_torch']:.2f})")
    diffs, gpe_diff, cond_diff = first["diffs"], first["gpe_diff"], first["cond_diff"]
    precisions = args.matmul.split(",")
    inp = load_file(args.dump / precisions[0] / "inputs.safetensors")

    med = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    print(f"\nper forward, 3 rows x {inp['z_t'].shape[1]} tokens, median over {args.repeats} "
          f"after {args.warmup} warm-up, median of {len(rounds)} round(s), {args.threads} threads:")
    base = "dense" if "dense" in timed_variants else timed_variants[0]
    print(f"  {'':>20} {'step ms':>9} {'step cpu ms':>12} {'full ms':>9} "
          f"{'torch ' + base + ' fp32 / this':>24}")
    names = [f"candle {p}" for p in precisions] \
        + [n for v in timed_variants for n in (v, v + " bf16")]
    for n in names:
        label = n if n.startswith("candle") else "torch " + n + (" autocast" if "bf16" in n else "")
        print(f"  {label:>20} {med[n + '_step']:9.2f} {med[n + '_step_cpu']:12.2f} "
              f"{med[n + '_full']:9.2f} {med[base + '_step'] / med[n + '_step']:24.2f}")
    print("  (step = one evaluation with conditions and SAM biases prepared once, as every sampling "
          "step; full = from the raw inputs)")
    worst = max(diffs.values())
    ok = worst <= args.tol and gpe_diff <= 1e-6
    print(f"\nmax-abs difference to candle {precisions[0]}: {worst:.3g} (tolerance {args.tol:g}): "
          f"{'PASS' if ok else 'FAIL'}")
    for p, d in first["reduced"].items():
        print(f"  {p:>20} vs torch dense fp32: max-abs {d:.3g}")
    summary = {"max_abs_diff": diffs, "gpe_diff": gpe_diff, "cond_diff": cond_diff,
               "reduced_precision_diff": first["reduced"],
               "medians": med, "rounds": rounds, "torch": torch.__version__,
               "omp_wait_policy": omp,
               "threads": args.threads, "repeats": args.repeats}
    (args.dump / "comparison.json").write_text(json.dumps(summary, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
