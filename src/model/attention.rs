//! Sliding-window self-attention with relative position vectors (paper §Temporal attention), the
//! transformer block built on it, and the global position signal.
//!
//! The paper's keys are `k_j^(i) = W^k [x_j ‖ p_{j−i}]` (values likewise). Splitting `W^k = [W^k_x | W^k_p]`
//! gives `k_j^(i) = W^k_x x_j + W^k_p p_{j−i}`: the content part is projected once per token and the
//! position part is a per-offset bias `b^k_o = W^k_p p_o` of only `2K+1` rows. The logits then split as
//! `q_i·k_j + q_i·b^k_{j−i}` and the output as `Σ a_ij v_j + Σ a_ij b^v_{j−i}`; the second terms are
//! computed against the `2K+1` offsets and moved between "relative" and "absolute" layouts with the
//! skewing trick ("shifting bits", Huang et al.'s Music Transformer), as the paper says it does.
//!
//! The band is computed in blocks: queries are cut into blocks of `B` tokens, each block attends the
//! `B + 2K` keys around it, so the cost is O(N·K) (never a dense N×N mask) and the work is a few batched
//! matrix products rather than many element-wise passes. Keys outside the sequence (or outside an
//! optional key mask) are masked.

use super::dense::{dense, Dense};
use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{Init, VarBuilder};

/// Additive logit for masked keys. Finite so that a fully masked row softmaxes to uniform, not NaN.
const MASKED: f64 = -1e30;

/// Query block length used for a half-window `k`: larger blocks mean fewer, bigger matrix products but
/// more wasted logits (`(B + 2K)/(2K + 1)` per query).
fn block_len(k: usize) -> usize {
    (2 * k).max(4)
}

/// Indices and mask shared by every banded-attention layer of one forward pass at one sequence length.
#[derive(Clone, Debug)]
pub struct BandPlan {
    /// Sequence length N.
    pub n: usize,
    /// Half-window K.
    pub window: usize,
    blk: usize,
    nb: usize,
    /// Gather indices into the K-padded sequence: block `b`, column `c` → `b·B + c`. `(nb·L,)`.
    idx: Tensor,
    /// Additive mask `(1, Bm, nb, B, L)`; `Bm` is 1 without a key mask, else the batch.
    mask: Tensor,
    /// Whether a key mask was given (else only the sequence ends mask keys).
    key_masked: bool,
}

impl BandPlan {
    /// `key_mask`: optional `(batch, n)` tensor, 1 for real tokens and 0 for padding.
    pub fn new(n: usize, window: usize, key_mask: Option<&Tensor>, dev: &Device) -> Result<Self> {
        let blk = block_len(window);
        let nb = n.div_ceil(blk).max(1);
        let l = blk + 2 * window;
        let idx: Vec<u32> = (0..nb)
            .flat_map(|b| (0..l).map(move |c| (b * blk + c) as u32))
            .collect();
        let idx = Tensor::from_vec(idx, nb * l, dev)?;
        // band[b, r, c] = 1 where key column c is within ±K of query r and inside the sequence.
        let mut band = vec![0f32; nb * blk * l];
        for b in 0..nb {
            for r in 0..blk {
                for c in r..=(r + 2 * window) {
                    let key = (b * blk + c) as isize - window as isize;
                    if key >= 0 && (key as usize) < n {
                        band[(b * blk + r) * l + c] = 1.0;
                    }
                }
            }
        }
        let band = Tensor::from_vec(band, (1, nb, blk, l), dev)?;
        let valid = match key_mask {
            None => band,
            Some(m) => {
                let bsz = m.dim(0)?;
                let np = nb * blk;
                let m = m.to_dtype(DType::F32)?.contiguous()?.pad_with_zeros(
                    1,
                    window,
                    window + np - n,
                )?;
                let win = m.index_select(&idx, 1)?.reshape((bsz, nb, 1, l))?;
                band.broadcast_mul(&win)?
            }
        };
        let mask = ((valid - 1.0)? * -MASKED)?.unsqueeze(0)?;
        Ok(BandPlan {
            n,
            window,
            blk,
            nb,
            idx,
            mask,
            key_masked: key_mask.is_some(),
        })
    }

    fn l(&self) -> usize {
        self.blk + 2 * self.window
    }

    fn np(&self) -> usize {
        self.nb * self.blk
    }
}

/// `(…, B, W)` relative-offset layout → `(…, B, L)` key-column layout: row r shifted right by r.
fn skew(rel: &Tensor, blk: usize, l: usize) -> Result<Tensor> {
    let dims = rel.dims().to_vec();
    let pre = &dims[..dims.len() - 2];
    let x = rel.pad_with_zeros(D::Minus1, 0, blk)?; // (…, B, L + 1)
    let mut flat = pre.to_vec();
    flat.push(blk * (l + 1));
    let mut out = pre.to_vec();
    out.extend([blk, l]);
    x.reshape(flat)?.narrow(D::Minus1, 0, blk * l)?.reshape(out)
}

/// Inverse of [`skew`]: `(…, B, L)` → `(…, B, W)`.
fn unskew(x: &Tensor, blk: usize, l: usize, w: usize) -> Result<Tensor> {
    let dims = x.dims().to_vec();
    let pre = &dims[..dims.len() - 2];
    let mut flat = pre.to_vec();
    flat.push(blk * l);
    let mut rows = pre.to_vec();
    rows.extend([blk, l + 1]);
    x.reshape(flat)?
        .pad_with_zeros(D::Minus1, 0, blk)?
        .reshape(rows)?
        .narrow(D::Minus1, 0, w)
}

/// SAM's per-token style biases `(ΔK, ΔV)` of one layer, `(B, N, d)` each, added to the keys and
/// values before attention.
#[derive(Clone, Copy, Debug)]
pub struct SamBias<'a> {
    pub dk: &'a Tensor,
    pub dv: &'a Tensor,
}

/// Multi-head banded self-attention with relative position vectors in keys and values.
#[derive(Clone, Debug)]
pub struct BandedAttention {
    /// Query projection `W^q`.
    pub q: Dense,
    /// Content part `W^k_x` of the key projection (with the key bias).
    pub k: Dense,
    /// Content part `W^v_x` of the value projection (with the value bias).
    pub v: Dense,
    /// Output projection.
    pub o: Dense,
    /// Relative position vectors `p_o`, `o = −K..K`, as rows `(2K+1, pos_dim)`.
    pub rel_pos: Tensor,
    /// Position part `W^k_p` of the key projection, `(d, pos_dim)`.
    pub k_pos: Tensor,
    /// Position part `W^v_p` of the value projection, `(d, pos_dim)`.
    pub v_pos: Tensor,
    pub heads: usize,
    pub window: usize,
    /// `q | k | v` stacked into one `(3d, d)` layer for sampling ([`Self::fuse_qkv`]): one product
    /// instead of three, and the fused band kernel reads it as it is.
    pub qkv: Option<Dense>,
}

/// `q | k | v` as one layer (weights stacked along the output), tile products as `q` has them.
pub(crate) fn stack_qkv(q: &Dense, k: &Dense, v: &Dense) -> Result<Dense> {
    let w = Tensor::cat(&[q.weight(), k.weight(), v.weight()], 0)?;
    // Row-major (in, out) storage seen as (out, in), as every sampling weight (inference floor).
    let w = w.t()?.contiguous()?.t()?;
    let b = match (q.bias(), k.bias(), v.bias()) {
        (Some(a), Some(b), Some(c)) => Some(Tensor::cat(&[a, b, c], 0)?),
        _ => None,
    };
    let mut d = Dense::new(w, b);
    d.set_precision(q.precision());
    Ok(d)
}

impl BandedAttention {
    /// Sampling: build [`Self::qkv`] (a copy of `q`, `k`, `v`; training never calls this).
    pub fn fuse_qkv(&mut self) -> Result<()> {
        self.qkv = Some(stack_qkv(&self.q, &self.k, &self.v)?);
        Ok(())
    }

    pub fn new(
        d: usize,
        heads: usize,
        window: usize,
        pos_dim: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let w = 2 * window + 1;
        let pstd = 1.0 / (pos_dim as f64).sqrt();
        Ok(Self {
            q: dense(d, d, vb.pp("q"))?,
            k: dense(d, d, vb.pp("k"))?,
            v: dense(d, d, vb.pp("v"))?,
            o: dense(d, d, vb.pp("o"))?,
            rel_pos: vb.get_with_hints(
                (w, pos_dim),
                "rel_pos",
                Init::Randn {
                    mean: 0.0,
                    stdev: 1.0,
                },
            )?,
            k_pos: vb.get_with_hints(
                (d, pos_dim),
                "k_pos",
                Init::Randn {
                    mean: 0.0,
                    stdev: pstd,
                },
            )?,
            v_pos: vb.get_with_hints(
                (d, pos_dim),
                "v_pos",
                Init::Randn {
                    mean: 0.0,
                    stdev: pstd,
                },
            )?,
            heads,
            window,
            qkv: None,
        })
    }

    /// `x`: `(B, N, d)`; `sam`: SAM's style biases, if any.
    pub fn forward(&self, x: &Tensor, plan: &BandPlan, sam: Option<SamBias>) -> Result<Tensor> {
        let out = banded_heads(
            [&self.q, &self.k, &self.v],
            self.qkv.as_ref(),
            &self.rel_pos,
            &self.k_pos,
            &self.v_pos,
            self.heads,
            x,
            plan,
            sam,
        )?;
        self.o.forward(&out)
    }

    /// [`Self::forward`] through the blocked, skewed composition of tensor ops (the reference the
    /// fused band kernels are tested against).
    pub fn forward_composed(
        &self,
        x: &Tensor,
        plan: &BandPlan,
        sam: Option<SamBias>,
    ) -> Result<Tensor> {
        let bk = self.rel_pos.matmul(&self.k_pos.t()?)?;
        let bv = self.rel_pos.matmul(&self.v_pos.t()?)?;
        let out = banded_composed(
            [&self.q, &self.k, &self.v],
            &bk,
            &bv,
            self.heads,
            x,
            plan,
            sam,
        )?;
        self.o.forward(&out)
    }
}

/// Banded attention of `heads` heads before the output projection: `x` `(B, N, d_in)` → `(B, N, c)`,
/// `c` the projections' output width (`heads × head width`). The weights may be a slice of a layer's
/// heads (rows of `q`, `k`, `v`, `k_pos`, `v_pos`), which is how the inference floor's sharded pass splits a layer
/// over threads; the head width, and so the logit scale, is the same either way. With `qkv` (the
/// three stacked, sampling) and no key mask, one product and the fused band kernel do it all;
/// without it (training, the VAE and style encoder anywhere) the differentiable band op of
/// [`super::band_grad`] does the band.
#[allow(clippy::too_many_arguments)]
pub(crate) fn banded_heads(
    [q, k, v]: [&Dense; 3],
    qkv: Option<&Dense>,
    rel_pos: &Tensor,
    k_pos: &Tensor,
    v_pos: &Tensor,
    h: usize,
    x: &Tensor,
    plan: &BandPlan,
    sam: Option<SamBias>,
) -> Result<Tensor> {
    debug_assert_eq!(x.dim(1)?, plan.n);
    let kw = plan.window;

    // Per-offset position biases, (2K+1, d).
    let bk = rel_pos.matmul(&k_pos.t()?)?;
    let bv = rel_pos.matmul(&v_pos.t()?)?;
    if let (Some(qkv), false) = (qkv, plan.key_masked) {
        let y = qkv.forward(x)?;
        let sam = match sam {
            Some(s) => Some((s.dk.contiguous()?, s.dv.contiguous()?)),
            None => None,
        };
        let sam = sam.as_ref().map(|(a, b)| (a, b));
        if let Some(out) = super::kernels::banded_attention(&y, sam, &bk, &bv, h, kw) {
            return out;
        }
    }
    if !plan.key_masked && super::kernels::fused_training() && super::kernels::fits_train(x) {
        // One product of three times the width instead of three (differentiable: the stacked
        // weight is built per call, a small copy).
        let y = stack_qkv(q, k, v)?.forward(x)?;
        let bkv = Tensor::cat(&[&bk, &bv], 1)?;
        let dkv = match sam {
            Some(s) => Some(Tensor::cat(&[s.dk, s.dv], 2)?),
            None => None,
        };
        if let Some(out) = super::band_grad::banded_attention(&y, &bkv, dkv.as_ref(), h, kw) {
            return out;
        }
    }
    banded_composed([q, k, v], &bk, &bv, h, x, plan, sam)
}

/// The band as blocked, skewed tensor ops: key-masked batches, other devices, `FLEXMOGEN_FUSED=0`,
/// and the reference both fused kernels are tested against.
#[allow(clippy::too_many_arguments)]
fn banded_composed(
    [q, k, v]: [&Dense; 3],
    bk: &Tensor,
    bv: &Tensor,
    h: usize,
    x: &Tensor,
    plan: &BandPlan,
    sam: Option<SamBias>,
) -> Result<Tensor> {
    let (b, n, _) = x.dims3()?;
    let kw = plan.window;
    let w = 2 * kw + 1;
    let (blk, nb, l, np) = (plan.blk, plan.nb, plan.l(), plan.np());
    let mut k = k.forward(x)?;
    let d = k.dim(2)?;
    let dh = d / h;
    let scale = 1.0 / (dh as f64).sqrt();
    let q = (q.forward(x)? * scale)?;
    let mut v = v.forward(x)?;
    if let Some(s) = sam {
        k = (k + s.dk)?;
        v = (v + s.dv)?;
    }
    // (B, N, d) → (H, B, N, dh), contiguous.
    let heads = |t: Tensor| -> Result<Tensor> {
        t.reshape((b, n, h, dh))?
            .permute((2, 0, 1, 3))?
            .contiguous()
    };
    let mut qh = heads(q)?;
    if np > n {
        qh = qh.pad_with_zeros(2, 0, np - n)?;
    }
    let kh = heads(k)?.pad_with_zeros(2, kw, kw + np - n)?;
    let vh = heads(v)?.pad_with_zeros(2, kw, kw + np - n)?;
    // Batched products take at most one batch dimension here: flatten (H, B, nb).
    let hb = h * b * nb;
    let k_win = kh.index_select(&plan.idx, 2)?.reshape((hb, l, dh))?;
    let v_win = vh.index_select(&plan.idx, 2)?.reshape((hb, l, dh))?;

    // Position biases per head.
    let bk = bk.reshape((w, h, dh))?.permute((1, 2, 0))?.contiguous()?; // (H, dh, W)
    let bv = bv.reshape((w, h, dh))?.permute((1, 0, 2))?.contiguous()?; // (H, W, dh)

    let q_blk = qh.reshape((hb, blk, dh))?;
    let content = q_blk.matmul(&k_win.t()?)?.reshape((h, b, nb, blk, l))?;
    let rel = qh.reshape((h, b * np, dh))?.matmul(&bk)?; // (H, B·Np, W)
    let rel = skew(&rel.reshape((h, b, nb, blk, w))?, blk, l)?;
    let logits = (content + rel)?.broadcast_add(&plan.mask)?;
    let att = softmax_last_dim(&logits)?;

    let out = att
        .reshape((hb, blk, l))?
        .matmul(&v_win)?
        .reshape((h, b, np, dh))?;
    let att_rel = unskew(&att, blk, l, w)?.reshape((h, b * np, w))?;
    let out_rel = att_rel.matmul(&bv)?.reshape((h, b, np, dh))?;
    (out + out_rel)?
        .narrow(2, 0, n)?
        .permute((1, 2, 0, 3))?
        .reshape((b, n, d))
}

/// Position-wise feed-forward network with SiLU: candle's CPU `gelu` is about ten times slower than
/// `silu` (measured: 4.0 vs 0.4 ms on a 150 × 1024 activation) and was the largest cost of a step.
#[derive(Clone, Debug)]
pub struct Mlp {
    pub fc1: Dense,
    pub fc2: Dense,
}

impl Mlp {
    pub fn new(d: usize, hidden: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            fc1: dense(d, hidden, vb.pp("fc1"))?,
            fc2: dense(hidden, d, vb.pp("fc2"))?,
        })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.fc2.forward(&self.fc1.forward_silu(x)?)
    }
}

pub fn layer_norm(d: usize, vb: VarBuilder) -> Result<LayerNorm> {
    Ok(LayerNorm {
        weight: vb.get_with_hints(d, "weight", Init::Const(1.0))?,
        bias: vb.get_with_hints(d, "bias", Init::Const(0.0))?,
        eps: 1e-5,
    })
}

/// Pre-LN transformer block: `x + Attn(LN(x))`, then `x + MLP(LN(x))`.
#[derive(Clone, Debug)]
pub struct Block {
    pub ln1: LayerNorm,
    pub attn: BandedAttention,
    pub ln2: LayerNorm,
    pub mlp: Mlp,
}

impl Block {
    pub fn new(
        d: usize,
        heads: usize,
        window: usize,
        pos_dim: usize,
        mlp_ratio: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self {
            ln1: layer_norm(d, vb.pp("ln1"))?,
            attn: BandedAttention::new(d, heads, window, pos_dim, vb.pp("attn"))?,
            ln2: layer_norm(d, vb.pp("ln2"))?,
            mlp: Mlp::new(d, d * mlp_ratio, vb.pp("mlp"))?,
        })
    }

    pub fn forward(&self, x: &Tensor, plan: &BandPlan, sam: Option<SamBias>) -> Result<Tensor> {
        let x = (x + self.attn.forward(&self.ln1.forward(x)?, plan, sam)?)?;
        &x + self.mlp.forward(&self.ln2.forward(&x)?)?
    }
}

/// Global position signal (GPE) for tokens `start..start + len` of a sequence of `total` tokens:
/// 1 at either end, a raised cosine down to exactly 0 at `length` tokens from the nearest end, 0 inside.
/// It is always computed from the full sequence, so chunks of a long sequence see the same signal.
/// The exact zero in the middle keeps long sequences translation-invariant away from their ends.
pub fn gpe(total: usize, start: usize, len: usize, length: f32) -> Vec<f32> {
    (start..start + len)
        .map(|i| {
            let e = i.min(total.saturating_sub(1).saturating_sub(i)) as f32;
            if e >= length {
                0.0
            } else {
                0.5 * (1.0 + (std::f32::consts::PI * e / length).cos())
            }
        })
        .collect()
}

/// Layer norm that picks a fused kernel for inference and, when gradients are tracked, a fused
/// kernel with its own backward ([`super::kernels`]) or plain tensor ops: candle-nn's fused kernel
/// has no backward pass, so training through it silently stops the gradient at the first
/// normalization (everything before it never learns).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub weight: Tensor,
    pub bias: Tensor,
    pub eps: f64,
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let eps = self.eps as f32;
        if !(x.track_op() || self.weight.track_op()) && x.is_contiguous() {
            if let Some(y) = super::kernels::layer_norm(x, &self.weight, &self.bias, eps) {
                return y;
            }
            return candle_nn::ops::layer_norm(x, &self.weight, &self.bias, eps);
        }
        if super::kernels::fused_training() {
            if let Some(y) = super::kernels::layer_norm_train(x, &self.weight, &self.bias, eps) {
                return y;
            }
        }
        self.forward_composed(x)
    }
}

impl LayerNorm {
    /// The layer norm as plain differentiable tensor ops (other devices and dtypes; the reference
    /// the fused kernel is tested against).
    pub fn forward_composed(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        xc.broadcast_div(&(var + self.eps)?.sqrt()?)?
            .broadcast_mul(&self.weight)?
            .broadcast_add(&self.bias)
    }
}

/// Softmax over the last dimension: fused kernels (with their own backward when gradients are
/// tracked, [`super::kernels`]), candle's ops elsewhere.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    if x.track_op() {
        if super::kernels::fused_training() {
            if let Some(y) = super::kernels::softmax_last_dim_train(x) {
                return y;
            }
        }
        candle_nn::ops::softmax(x, D::Minus1)
    } else if let Some(y) = super::kernels::softmax_last_dim(x) {
        y
    } else {
        candle_nn::ops::softmax_last_dim(x)
    }
}
