//! Fused CPU kernels for softmax and layer norm, on the calling thread, with their own backward.
//!
//! Sampling: candle-nn's fused CPU versions split their rows with rayon. Sampling runs with a
//! one-thread rayon pool (`crate::configure_inference_threads`) and spreads each step over its own
//! threads (the inference floor's chunked and sharded passes), so every such call from those threads was handed
//! to the one rayon worker and waited for it: the threads queued behind each other at every
//! normalization and softmax.
//!
//! Training: candle-nn's fused versions have no backward pass, so training composed them from ~5
//! (softmax) and ~9 (layer norm) element-wise ops, each a pass over memory and a graph node with its
//! own backward ops. Here each is one pass forward and one backward (checked against
//! finite differences and against the composed ops in tests/model/kernels_grad.rs).
//!
//! f32 on the CPU only; anything else takes candle's ops.

use super::isa::{self, Isa};
use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};

pub(super) fn contiguous<'a>(s: &'a CpuStorage, l: &Layout) -> Option<&'a [f32]> {
    match (s, l.contiguous_offsets()) {
        (CpuStorage::F32(v), Some((a, b))) => Some(&v[a..b]),
        _ => None,
    }
}

/// The three inputs of a custom op as f32 slices, or an error naming `what`.
fn contiguous3<'a>(what: &str, inputs: [(&'a CpuStorage, &Layout); 3]) -> Result<[&'a [f32]; 3]> {
    let [a, b, c] = inputs.map(|(s, l)| contiguous(s, l));
    match (a, b, c) {
        (Some(a), Some(b), Some(c)) => Ok([a, b, c]),
        _ => candle_core::bail!("{what}: f32 contiguous inputs expected"),
    }
}

/// A backward op's two inputs (a forward value and its gradient) as f32 slices of one size, or an
/// error naming `what`.
fn same_size_pair<'a>(
    what: &str,
    (s1, l1): (&'a CpuStorage, &Layout),
    (s2, l2): (&'a CpuStorage, &Layout),
) -> Result<(&'a [f32], &'a [f32])> {
    let (Some(a), Some(b)) = (contiguous(s1, l1), contiguous(s2, l2)) else {
        candle_core::bail!("{what}: f32 contiguous inputs expected")
    };
    if a.len() != b.len() {
        candle_core::bail!("{what}: shape mismatch")
    }
    Ok((a, b))
}

/// Fills `dst` (rows of `d`) block by block: `f(first row, block)`, returning each block's result in
/// order. With `parallel`, the blocks run on rayon's pool (training: its threads are otherwise idle
/// between matrix products); sampling calls these from its own threads and runs them inline.
fn rows_map<R: Send>(
    parallel: bool,
    d: usize,
    dst: &mut [f32],
    f: impl Fn(usize, &mut [f32]) -> R + Sync,
) -> Vec<R> {
    let rows = dst.len() / d.max(1);
    let threads = if parallel {
        rayon::current_num_threads()
    } else {
        1
    };
    if threads <= 1 || rows < 64 {
        return vec![f(0, dst)];
    }
    let block = rows.div_ceil(threads * 4).max(16);
    use rayon::prelude::*;
    dst.par_chunks_mut(block * d)
        .enumerate()
        .map(|(i, c)| f(i * block, c))
        .collect()
}

struct SoftmaxLastDim {
    parallel: bool,
}

impl CustomOp1 for SoftmaxLastDim {
    fn name(&self) -> &'static str {
        "flexmogen-softmax-last-dim"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let Some(src) = contiguous(s, l) else {
            candle_core::bail!("softmax: f32 contiguous input expected")
        };
        let d = l.dims().last().copied().unwrap_or(1).max(1);
        let mut dst = vec![0f32; src.len()];
        rows_map(self.parallel, d, &mut dst, |r0, block| {
            let src = &src[r0 * d..r0 * d + block.len()];
            for (x, y) in src.chunks_exact(d).zip(block.chunks_exact_mut(d)) {
                let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0f32;
                for (a, b) in x.iter().zip(y.iter_mut()) {
                    *b = (*a - max).exp();
                    sum += *b;
                }
                let inv = 1.0 / sum;
                for b in y.iter_mut() {
                    *b *= inv;
                }
            }
        });
        Ok((CpuStorage::F32(dst), l.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.contiguous()?;
        let op = SoftmaxBwd {
            parallel: self.parallel,
        };
        Ok(Some(res.contiguous()?.apply_op2_no_bwd(&g, &op)?))
    }
}

/// `dx = y ⊙ (g − Σ g ⊙ y)` per row, from the softmax output `y` and its gradient `g`.
struct SoftmaxBwd {
    parallel: bool,
}

impl CustomOp2 for SoftmaxBwd {
    fn name(&self) -> &'static str {
        "flexmogen-softmax-last-dim-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (y, g) = same_size_pair("softmax backward", (s1, l1), (s2, l2))?;
        let d = l1.dims().last().copied().unwrap_or(1).max(1);
        let mut dst = vec![0f32; y.len()];
        rows_map(self.parallel, d, &mut dst, |r0, block| {
            let (y, g) = (
                &y[r0 * d..r0 * d + block.len()],
                &g[r0 * d..r0 * d + block.len()],
            );
            for ((yr, gr), dr) in y
                .chunks_exact(d)
                .zip(g.chunks_exact(d))
                .zip(block.chunks_exact_mut(d))
            {
                let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
                for ((o, a), b) in dr.iter_mut().zip(yr).zip(gr) {
                    *o = a * (b - dot);
                }
            }
        });
        Ok((CpuStorage::F32(dst), l1.shape().clone()))
    }
}

/// Mean and `1 / sqrt(variance + eps)` of one row (the variance over the row, not unbiased).
fn row_stats(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

struct LayerNormOp {
    eps: f32,
    parallel: bool,
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "flexmogen-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let [x, w, b] = contiguous3("layer norm", [(s1, l1), (s2, l2), (s3, l3)])?;
        let d = w.len();
        if d == 0 || b.len() != d || l1.dims().last() != Some(&d) {
            candle_core::bail!("layer norm: weight and bias must match the last dimension")
        }
        let mut dst = vec![0f32; x.len()];
        rows_map(self.parallel, d, &mut dst, |r0, block| {
            let x = &x[r0 * d..r0 * d + block.len()];
            for (xr, yr) in x.chunks_exact(d).zip(block.chunks_exact_mut(d)) {
                let (mean, inv) = row_stats(xr, self.eps);
                for (((y, v), wi), bi) in yr.iter_mut().zip(xr).zip(w).zip(b) {
                    *y = (v - mean) * inv * wi + bi;
                }
            }
        });
        Ok((CpuStorage::F32(dst), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = w.elem_count();
        let rows = x.elem_count() / d.max(1);
        let x = x.contiguous()?;
        let g = grad_res.contiguous()?;
        let out = x
            .apply_op3_no_bwd(
                &w.contiguous()?,
                &g,
                &LayerNormBwd {
                    eps: self.eps,
                    parallel: self.parallel,
                },
            )?
            .reshape((rows + 2, d))?;
        let dx = out.narrow(0, 0, rows)?.reshape(x.shape())?;
        let dw = out.narrow(0, rows, 1)?.reshape(d)?;
        let db = out.narrow(0, rows + 1, 1)?.reshape(d)?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

/// Layer norm's gradients from `x`, the weight and the output gradient `g`, in one pass: rows
/// `0..R` of the `(R + 2, d)` result are `dx`, row `R` is the weight's gradient and row `R + 1`
/// the bias's. With `x̂ = (x − μ)·r`, `ĝ = g ⊙ w`: `dx = r·(ĝ − mean ĝ − x̂·mean(ĝ ⊙ x̂))`,
/// `dw = Σ g ⊙ x̂`, `db = Σ g`.
struct LayerNormBwd {
    eps: f32,
    parallel: bool,
}

impl CustomOp3 for LayerNormBwd {
    fn name(&self) -> &'static str {
        "flexmogen-layer-norm-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let [x, w, g] = contiguous3("layer norm backward", [(s1, l1), (s2, l2), (s3, l3)])?;
        let d = w.len();
        if d == 0 || x.len() != g.len() || x.len() % d != 0 {
            candle_core::bail!("layer norm backward: shape mismatch")
        }
        let rows = x.len() / d;
        let mut out = vec![0f32; (rows + 2) * d];
        let (dx, params) = out.split_at_mut(rows * d);
        let (dw, db) = params.split_at_mut(d);
        let eps = self.eps;
        // Each block of rows writes its dx and returns its share of dw and db.
        let block_grads = |r0: usize, dx: &mut [f32]| {
            let (x, g) = (&x[r0 * d..r0 * d + dx.len()], &g[r0 * d..r0 * d + dx.len()]);
            let (mut dw, mut db) = (vec![0f32; d], vec![0f32; d]);
            let mut xhat = vec![0f32; d];
            let n = d as f32;
            for ((xr, gr), dr) in x
                .chunks_exact(d)
                .zip(g.chunks_exact(d))
                .zip(dx.chunks_exact_mut(d))
            {
                let (mean, r) = row_stats(xr, eps);
                let (mut m1, mut m2) = (0f32, 0f32);
                for (((h, v), gi), wi) in xhat.iter_mut().zip(xr).zip(gr).zip(w) {
                    *h = (v - mean) * r;
                    let gh = gi * wi;
                    m1 += gh;
                    m2 += gh * *h;
                }
                let (m1, m2) = (m1 / n, m2 / n);
                for (((((o, h), gi), wi), dwi), dbi) in dr
                    .iter_mut()
                    .zip(&xhat)
                    .zip(gr)
                    .zip(w)
                    .zip(dw.iter_mut())
                    .zip(db.iter_mut())
                {
                    *o = r * (gi * wi - m1 - h * m2);
                    *dwi += gi * h;
                    *dbi += gi;
                }
            }
            (dw, db)
        };
        for (pw, pb) in rows_map(self.parallel, d, dx, block_grads) {
            for (a, b) in dw.iter_mut().zip(pw) {
                *a += b;
            }
            for (a, b) in db.iter_mut().zip(pb) {
                *a += b;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((rows + 2, d))))
    }
}

/// Whether `t` can take these kernels: f32 on the CPU, contiguous, no gradient tracked.
fn fits(t: &Tensor) -> bool {
    t.device().is_cpu()
        && t.dtype() == candle_core::DType::F32
        && t.is_contiguous()
        && !t.track_op()
}

/// Softmax over the last dimension on the calling thread, or `None` when `x` does not fit.
pub(crate) fn softmax_last_dim(x: &Tensor) -> Option<Result<Tensor>> {
    fits(x).then(|| x.apply_op1_no_bwd(&SoftmaxLastDim { parallel: false }))
}

/// Layer norm over the last dimension on the calling thread, or `None` when the inputs do not fit.
pub(crate) fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f32) -> Option<Result<Tensor>> {
    let op = LayerNormOp {
        eps,
        parallel: false,
    };
    (fits(x) && fits(w) && fits(b)).then(|| x.apply_op3_no_bwd(w, b, &op))
}

/// Whether `t` can take the differentiable kernels: f32 on the CPU (any layout; made contiguous).
pub(super) fn fits_train(t: &Tensor) -> bool {
    t.device().is_cpu() && t.dtype() == candle_core::DType::F32
}

/// Differentiable softmax over the last dimension (one pass each way), or `None` when `x` is not
/// f32 on the CPU.
pub fn softmax_last_dim_train(x: &Tensor) -> Option<Result<Tensor>> {
    fits_train(x).then(|| x.contiguous()?.apply_op1(SoftmaxLastDim { parallel: true }))
}

/// Differentiable layer norm over the last dimension, or `None` when the inputs are not f32 on
/// the CPU.
pub fn layer_norm_train(x: &Tensor, w: &Tensor, b: &Tensor, eps: f32) -> Option<Result<Tensor>> {
    (fits_train(x) && fits_train(w) && fits_train(b)).then(|| {
        x.contiguous()?.apply_op3(
            &w.contiguous()?,
            &b.contiguous()?,
            LayerNormOp {
                eps,
                parallel: true,
            },
        )
    })
}

/// Whether training uses the fused kernels: yes unless `FLEXMOGEN_FUSED=0` (read once), which
/// brings back the composed ops for comparison (`flexmogen bench --train`).
pub fn fused_training() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("FLEXMOGEN_FUSED").map_or(true, |v| v != "0"))
}

/// SiLU through [`silu_train`] where gradients are tracked and the fused kernels are on, else
/// candle's (inference, other devices, `FLEXMOGEN_FUSED=0`).
pub fn silu(x: &Tensor) -> Result<Tensor> {
    if x.track_op() && fused_training() {
        if let Some(y) = silu_train(x) {
            return y;
        }
    }
    x.silu()
}

/// Differentiable SiLU: one pass forward (the vectorized [`silu_in_place`]) and one backward,
/// `dx = g · σ(x) · (1 + x · (1 − σ(x)))`, where candle's `silu` backward composes seven
/// element-wise ops (each a new buffer and a pass): the VAE's and style encoder's MLPs at full
/// frame rate made it a fifth of their backward pass. `None` where `x` is not f32 on the CPU.
pub fn silu_train(x: &Tensor) -> Option<Result<Tensor>> {
    fits_train(x).then(|| x.contiguous()?.apply_op1(Silu))
}

struct Silu;

impl CustomOp1 for Silu {
    fn name(&self) -> &'static str {
        "flexmogen-silu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let Some(src) = contiguous(s, l) else {
            candle_core::bail!("silu: f32 contiguous input expected")
        };
        let mut dst = src.to_vec();
        rows_map(true, 1024.min(dst.len()).max(1), &mut dst, |_, block| {
            silu_in_place(block)
        });
        Ok((CpuStorage::F32(dst), l.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.contiguous()?;
        Ok(Some(arg.contiguous()?.apply_op2_no_bwd(&g, &SiluBwd)?))
    }
}

struct SiluBwd;

impl CustomOp2 for SiluBwd {
    fn name(&self) -> &'static str {
        "flexmogen-silu-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, g) = same_size_pair("silu backward", (s1, l1), (s2, l2))?;
        let mut dst = vec![0f32; x.len()];
        let d = 1024.min(dst.len()).max(1);
        let isa = isa::active();
        rows_map(true, d, &mut dst, |r0, block| {
            let (x, g) = (
                &x[r0 * d..r0 * d + block.len()],
                &g[r0 * d..r0 * d + block.len()],
            );
            silu_grad_on(isa, x, g, block)
        });
        Ok((CpuStorage::F32(dst), l1.shape().clone()))
    }
}

/// `v ← v·σ(v)` (SiLU) in place, eight or sixteen values at a time where the CPU has AVX2 or
/// AVX-512: sampling's tile products apply it to the MLP's hidden layer as they write it, where
/// candle's `silu` was a tenth of a step in libm's scalar `expf`. Within ~1e-6 of `x / (1 + e^-x)`
/// (tests/model/amx.rs).
pub fn silu_in_place(v: &mut [f32]) {
    silu_in_place_on(isa::active(), v)
}

/// [`silu_in_place`] on instruction set `isa`, which the CPU must run ([`isa::runnable`]; a higher
/// one than [`isa::detected`] falls back to the best it has).
pub fn silu_in_place_on(isa: Isa, v: &mut [f32]) {
    match isa.here() {
        // SAFETY: `Isa::here` keeps to what the CPU runs.
        Isa::Avx512 | Isa::Amx => unsafe { silu_avx512(v) },
        Isa::Avx2 => unsafe { silu_avx2(v) },
        Isa::Generic => silu_scalar(v),
    }
}

/// SiLU's backward ([`silu_grad`]) on instruction set `isa` (as [`silu_in_place_on`]).
pub fn silu_grad_on(isa: Isa, x: &[f32], g: &[f32], o: &mut [f32]) {
    assert!(
        x.len() >= o.len() && g.len() >= o.len(),
        "silu backward sizes"
    );
    match isa.here() {
        // SAFETY: `Isa::here` keeps to what the CPU runs; the slices are long enough (asserted).
        Isa::Avx512 | Isa::Amx => unsafe { silu_grad_avx512(x, g, o) },
        Isa::Avx2 => unsafe { silu_grad_avx2(x, g, o) },
        Isa::Generic => silu_grad(x, g, o),
    }
}

/// σ(x) without a branch or a libm call, so a loop of it vectorizes: `e^-x` as `2^n · p(r)` with
/// `n` rounded by the 1.5·2²³ trick and `2^n` built from its exponent bits, the same polynomial as
/// [`sigmoid16`].
#[inline(always)]
fn sigmoid_poly(x: f32) -> f32 {
    let t = (-x).clamp(-87.0, 88.0);
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2²³: adding it rounds to the nearest integer
    let n = (t * std::f32::consts::LOG2_E + ROUND) - ROUND;
    let r = t - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let mut p = 1.0 / 720.0;
    for k in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p * r + k;
    }
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    1.0 / (1.0 + p * scale)
}

/// `x · σ(x)` eight lanes at a time: the portable [`sigmoid_poly`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn silu_avx2(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x *= sigmoid_poly(*x);
    }
}

/// [`silu_grad`] with [`sigmoid_poly`], compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn silu_grad_avx2(x: &[f32], g: &[f32], o: &mut [f32]) {
    for ((o, &x), &g) in o.iter_mut().zip(x).zip(g) {
        let s = sigmoid_poly(x);
        *o = g * s * (1.0 + x * (1.0 - s));
    }
}

/// σ(x) of sixteen lanes: `e^-x` as `2^n · p(r)` (`vscalefps`), and the division as a reciprocal
/// estimate plus one Newton step (a `vdivps` per vector was most of the cost).
///
/// # Safety
/// The CPU has AVX-512 F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn sigmoid16(x: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let c = |x: f32| _mm512_set1_ps(x);
    let t = _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(c(0.0), x), c(-87.0)), c(88.0));
    // Round to nearest (imm 8: nearest, exceptions suppressed).
    let n = _mm512_roundscale_ps::<0x08>(_mm512_mul_ps(t, c(std::f32::consts::LOG2_E)));
    let r = _mm512_fnmadd_ps(n, c(0.693_145_75), t);
    let r = _mm512_fnmadd_ps(n, c(1.428_606_8e-6), r);
    let mut p = c(1.0 / 720.0);
    for k in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = _mm512_fmadd_ps(p, r, c(k));
    }
    let d = _mm512_add_ps(c(1.0), _mm512_scalef_ps(p, n));
    let rc = _mm512_rcp14_ps(d);
    _mm512_mul_ps(rc, _mm512_fnmadd_ps(d, rc, c(2.0)))
}

/// Sixteen lanes at a time, `x · σ(x)` ([`sigmoid16`]).
///
/// # Safety
/// The CPU has AVX-512 F (the slice bounds the loads and stores).
#[target_feature(enable = "avx512f")]
unsafe fn silu_avx512(v: &mut [f32]) {
    use std::arch::x86_64::*;
    let mut chunks = v.chunks_exact_mut(16);
    for ch in &mut chunks {
        let x = _mm512_loadu_ps(ch.as_ptr());
        _mm512_storeu_ps(ch.as_mut_ptr(), _mm512_mul_ps(x, sigmoid16(x)));
    }
    silu_scalar(chunks.into_remainder())
}

/// SiLU's backward `o = g · σ(x) · (1 + x · (1 − σ(x)))` for one block.
fn silu_grad(x: &[f32], g: &[f32], o: &mut [f32]) {
    for ((o, &x), &g) in o.iter_mut().zip(x).zip(g) {
        let s = 1.0 / (1.0 + (-x).exp());
        *o = g * s * (1.0 + x * (1.0 - s));
    }
}

/// [`silu_grad`] sixteen lanes at a time ([`sigmoid16`]).
///
/// # Safety
/// The CPU has AVX-512 F, and `x` and `g` are at least as long as `o` (the loads read them at `o`'s
/// offsets).
#[target_feature(enable = "avx512f")]
unsafe fn silu_grad_avx512(x: &[f32], g: &[f32], o: &mut [f32]) {
    use std::arch::x86_64::*;
    let one = _mm512_set1_ps(1.0);
    let whole = o.len() / 16 * 16;
    for i in (0..whole).step_by(16) {
        let xv = _mm512_loadu_ps(x.as_ptr().add(i));
        let s = sigmoid16(xv);
        let t = _mm512_fmadd_ps(xv, _mm512_sub_ps(one, s), one);
        let gv = _mm512_loadu_ps(g.as_ptr().add(i));
        _mm512_storeu_ps(
            o.as_mut_ptr().add(i),
            _mm512_mul_ps(_mm512_mul_ps(gv, s), t),
        );
    }
    silu_grad(&x[whole..], &g[whole..], &mut o[whole..])
}

fn silu_scalar(v: &mut [f32]) {
    for x in v {
        *x /= 1.0 + (-*x).exp();
    }
}

/// Sliding-window attention of one pass, fused: `qkv` `(B, N, 3c)` (the stacked projections
/// `q | k | v`, `c` = heads × head width), SAM's per-token biases `dk`, `dv` `(B, N, c)` if any,
/// per-offset position parts `bk`, `bv` `(2K+1, c)` → `(B, N, c)`, with
/// `out_i = Σ_j a_ij (v_j + dv_j + bv_{j−i})`, `a_i = softmax_j(q_i·(k_j + dk_j + bk_{j−i}) / √dh)`
/// over `|j − i| ≤ K` inside the sequence.
///
/// The same arithmetic as the blocked, skewed composition of `attention::banded_heads` (the
/// reference, and what training and key-masked batches run), without its copies into head-major
/// and padded layouts, its gathers, bias adds and small matrix products: a fifth of a sampling
/// step once the linear layers ran on tiles. `None` where the inputs are not f32 CPU tensors.
pub(crate) fn banded_attention(
    qkv: &Tensor,
    sam: Option<(&Tensor, &Tensor)>,
    bk: &Tensor,
    bv: &Tensor,
    heads: usize,
    window: usize,
) -> Option<Result<Tensor>> {
    let mut all = vec![qkv, bk, bv];
    if let Some((dk, dv)) = sam {
        all.extend([dk, dv]);
    }
    if !all.iter().all(|t| fits(t)) {
        return None;
    }
    Some((|| {
        let (b, n, c3) = qkv.dims3()?;
        let c = c3 / 3;
        let w = 2 * window + 1;
        let sam_ok = sam.is_none_or(|(dk, dv)| dk.dims() == [b, n, c] && dv.dims() == [b, n, c]);
        if c3 % 3 != 0
            || c % heads.max(1) != 0
            || bk.dims() != [w, c]
            || bv.dims() != [w, c]
            || !sam_ok
        {
            candle_core::bail!(
            "banded attention: qkv {:?}, position parts {:?} {:?}, window {window}, {heads} heads",
            qkv.dims(),
            bk.dims(),
            bv.dims()
        )
        }
        let inputs: Vec<&Tensor> = [
            Some(qkv),
            Some(bk),
            Some(bv),
            sam.map(|s| s.0),
            sam.map(|s| s.1),
        ]
        .into_iter()
        .flatten()
        .collect();
        let out = with_f32_slices("banded attention", &inputs, |slices, _| {
            let band = Band {
                n,
                c,
                dh: c / heads.max(1),
                window,
                qkv: slices[0],
                bk: slices[1],
                bv: slices[2],
                dk: slices.get(3).copied(),
                dv: slices.get(4).copied(),
            };
            let mut out = vec![0f32; b * n * c];
            band_rows_on(isa::active(), &band, &mut out);
            Ok(out)
        })?;
        Tensor::from_vec(out, (b, n, c), qkv.device())
    })())
}

/// Runs `f` on the f32 contents (and layouts) of `ts`, each contiguous on the CPU, holding their
/// storages' read guards for as long as it runs; an error naming `what` otherwise.
pub(super) fn with_f32_slices<R>(
    what: &str,
    ts: &[&Tensor],
    f: impl FnOnce(&[&[f32]], &[Layout]) -> Result<R>,
) -> Result<R> {
    let guards: Vec<_> = ts.iter().map(|t| t.storage_and_layout()).collect();
    let mut slices = Vec::with_capacity(ts.len());
    let mut layouts = Vec::with_capacity(ts.len());
    for (st, l) in &guards {
        match (&**st, l.contiguous_offsets()) {
            (candle_core::Storage::Cpu(CpuStorage::F32(v)), Some((a, b))) => slices.push(&v[a..b]),
            _ => candle_core::bail!("{what}: f32 contiguous CPU inputs expected"),
        }
        layouts.push((*l).clone());
    }
    f(&slices, &layouts)
}

struct Band<'a> {
    n: usize,
    c: usize,
    dh: usize,
    window: usize,
    /// `(rows, n, 3c)`.
    qkv: &'a [f32],
    bk: &'a [f32],
    bv: &'a [f32],
    /// `(rows, n, c)` each, or none.
    dk: Option<&'a [f32]>,
    dv: Option<&'a [f32]>,
}

/// [`band_rows`] with AVX-512 intrinsics where the head width is a multiple of 16: each logit is
/// one fused pass over `q_i · (k_j + dk_j + bk_o)` and one reduction, each value row one pass.
///
/// # Safety
/// The CPU has AVX-512 F, and `s` holds the shapes its fields say (`qkv` of `rows × n × 3c`, the
/// SAM biases of `rows × n × c`, `bk` and `bv` of `2·window + 1` offsets × `c`), which the
/// banded-attention op checks before it calls this: the loads are unchecked pointer reads.
#[target_feature(enable = "avx512f")]
unsafe fn band_rows_avx512(s: &Band, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let (n, c, dh) = (s.n, s.c, s.dh);
    if dh % 16 != 0 || n == 0 {
        return band_rows(s, out);
    }
    let scale = 1.0 / (dh as f32).sqrt();
    let mut logit = vec![0f32; 2 * s.window + 1];
    let rows = s.qkv.len() / (n * 3 * c);
    let lanes = dh / 16;
    let zeros = vec![0f32; c];
    for r in 0..rows {
        for i in 0..n {
            let lo = i.saturating_sub(s.window);
            let hi = (i + s.window).min(n - 1);
            let o0 = lo + s.window - i; // offset index of key `lo`
            let tok = |j: usize| (r * n + j) * 3 * c;
            // SAM biases of token j (zeros without style).
            let sam = |d: Option<&[f32]>, j: usize| match d {
                Some(d) => d[(r * n + j) * c..(r * n + j + 1) * c].as_ptr(),
                None => zeros.as_ptr(),
            };
            for h0 in (0..c).step_by(dh) {
                let qi = s.qkv[tok(i) + h0..tok(i) + h0 + dh].as_ptr();
                let mut max = f32::NEG_INFINITY;
                for (t, j) in (lo..=hi).enumerate() {
                    let kj = s.qkv[tok(j) + c + h0..tok(j) + c + h0 + dh].as_ptr();
                    let dk = sam(s.dk, j).add(h0);
                    let bo = s.bk[(o0 + t) * c + h0..(o0 + t) * c + h0 + dh].as_ptr();
                    let mut acc = _mm512_setzero_ps();
                    for l in 0..lanes {
                        let kb = _mm512_add_ps(
                            _mm512_add_ps(
                                _mm512_loadu_ps(kj.add(16 * l)),
                                _mm512_loadu_ps(dk.add(16 * l)),
                            ),
                            _mm512_loadu_ps(bo.add(16 * l)),
                        );
                        acc = _mm512_fmadd_ps(_mm512_loadu_ps(qi.add(16 * l)), kb, acc);
                    }
                    let l = _mm512_reduce_add_ps(acc) * scale;
                    logit[t] = l;
                    max = max.max(l);
                }
                let cnt = hi + 1 - lo;
                let mut sum = 0f32;
                for l in &mut logit[..cnt] {
                    *l = (*l - max).exp();
                    sum += *l;
                }
                let inv = 1.0 / sum;
                let dst = out[(r * n + i) * c + h0..(r * n + i) * c + h0 + dh].as_mut_ptr();
                for l in 0..lanes {
                    let mut acc = _mm512_setzero_ps();
                    for (t, j) in (lo..=hi).enumerate() {
                        let vj = s.qkv[tok(j) + 2 * c + h0 + 16 * l..].as_ptr();
                        let dv = sam(s.dv, j).add(h0 + 16 * l);
                        let bo = s.bv[(o0 + t) * c + h0 + 16 * l..].as_ptr();
                        let vb = _mm512_add_ps(
                            _mm512_add_ps(_mm512_loadu_ps(vj), _mm512_loadu_ps(dv)),
                            _mm512_loadu_ps(bo),
                        );
                        acc = _mm512_fmadd_ps(_mm512_set1_ps(logit[t] * inv), vb, acc);
                    }
                    _mm512_storeu_ps(dst.add(16 * l), acc);
                }
            }
        }
    }
}

/// `Σ q·(k + b + d)` with sixteen partial sums, so the loop vectorizes for any lane width (a single
/// chain of sums cannot be reassociated).
#[inline(always)]
fn biased_dot(q: &[f32], k: &[f32], b: &[f32], d: Option<&[f32]>) -> f32 {
    let mut acc = [0f32; 16];
    let mut tail = 0f32;
    let whole = q.len() / 16 * 16;
    match d {
        Some(d) => {
            for i in (0..whole).step_by(16) {
                for l in 0..16 {
                    acc[l] += q[i + l] * (k[i + l] + d[i + l] + b[i + l]);
                }
            }
            for i in whole..q.len() {
                tail += q[i] * (k[i] + d[i] + b[i]);
            }
        }
        None => {
            for i in (0..whole).step_by(16) {
                for l in 0..16 {
                    acc[l] += q[i + l] * (k[i + l] + b[i + l]);
                }
            }
            for i in whole..q.len() {
                tail += q[i] * (k[i] + b[i]);
            }
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// `o += a·(v + b + d)`.
#[inline(always)]
fn biased_axpy(a: f32, v: &[f32], b: &[f32], d: Option<&[f32]>, o: &mut [f32]) {
    match d {
        Some(d) => {
            for (((o, v), b), d) in o.iter_mut().zip(v).zip(b).zip(d) {
                *o += a * (v + d + b);
            }
        }
        None => {
            for ((o, v), b) in o.iter_mut().zip(v).zip(b) {
                *o += a * (v + b);
            }
        }
    }
}

/// The band pass in plain Rust (any head width, any CPU), written so that it vectorizes for the
/// instruction set it is compiled for ([`band_rows_avx2`]).
#[inline(always)]
fn band_rows(s: &Band, out: &mut [f32]) {
    let (n, c, dh) = (s.n, s.c, s.dh);
    if n == 0 {
        return;
    }
    let scale = 1.0 / (dh as f32).sqrt();
    let mut logit = vec![0f32; 2 * s.window + 1];
    let rows = s.qkv.len() / (n * 3 * c);
    for r in 0..rows {
        for i in 0..n {
            let lo = i.saturating_sub(s.window);
            let hi = (i + s.window).min(n - 1);
            let o0 = lo + s.window - i;
            let tok = |j: usize| (r * n + j) * 3 * c;
            let at = |j: usize, h0: usize| (r * n + j) * c + h0..(r * n + j) * c + h0 + dh;
            let (dk, dv) = (s.dk, s.dv);
            for h0 in (0..c).step_by(dh) {
                let q = &s.qkv[tok(i) + h0..tok(i) + h0 + dh];
                let mut max = f32::NEG_INFINITY;
                for (t, j) in (lo..=hi).enumerate() {
                    let k = &s.qkv[tok(j) + c + h0..tok(j) + c + h0 + dh];
                    let b = &s.bk[(o0 + t) * c + h0..(o0 + t) * c + h0 + dh];
                    logit[t] = biased_dot(q, k, b, dk.map(|d| &d[at(j, h0)])) * scale;
                    max = max.max(logit[t]);
                }
                let cnt = hi + 1 - lo;
                let mut sum = 0f32;
                for l in &mut logit[..cnt] {
                    *l = (*l - max).exp();
                    sum += *l;
                }
                let inv = 1.0 / sum;
                let dst = &mut out[(r * n + i) * c + h0..(r * n + i) * c + h0 + dh];
                for (t, j) in (lo..=hi).enumerate() {
                    let v = &s.qkv[tok(j) + 2 * c + h0..tok(j) + 2 * c + h0 + dh];
                    let b = &s.bv[(o0 + t) * c + h0..(o0 + t) * c + h0 + dh];
                    biased_axpy(logit[t] * inv, v, b, dv.map(|d| &d[at(j, h0)]), dst);
                }
            }
        }
    }
}

/// [`band_rows`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn band_rows_avx2(s: &Band, out: &mut [f32]) {
    band_rows(s, out)
}

/// The band pass on instruction set `isa` (clamped to what the CPU runs).
fn band_rows_on(isa: Isa, s: &Band, out: &mut [f32]) {
    match isa.here() {
        // SAFETY: `Isa::here` keeps to what the CPU runs; `s` holds the shapes the op checked.
        Isa::Avx512 | Isa::Amx => unsafe { band_rows_avx512(s, out) },
        Isa::Avx2 => unsafe { band_rows_avx2(s, out) },
        Isa::Generic => band_rows(s, out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % 2000) as f32 / 100.0
                    - 10.0
            })
            .collect()
    }

    fn max_gap(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    }

    /// SiLU and its backward on every instruction set this CPU runs agree with libm's within 1e-5
    /// (lengths off the vector widths, and values out to where σ saturates).
    #[test]
    fn silu_on_every_instruction_set_matches_libm() {
        let mut x = values(1003, 7);
        x.extend([-100.0, -87.5, 88.5, 100.0, 0.0]);
        let g = values(x.len(), 9);
        let mut want = x.clone();
        silu_scalar(&mut want);
        let mut want_grad = vec![0f32; x.len()];
        silu_grad(&x, &g, &mut want_grad);
        for isa in isa::runnable() {
            let mut got = x.clone();
            silu_in_place_on(isa, &mut got);
            assert!(max_gap(&got, &want) < 1e-5, "{isa:?}: silu");
            let mut grad = vec![0f32; x.len()];
            silu_grad_on(isa, &x, &g, &mut grad);
            assert!(max_gap(&grad, &want_grad) < 1e-5, "{isa:?}: silu backward");
        }
    }

    /// The sampling band pass on every instruction set this CPU runs gives the generic pass's output.
    #[test]
    fn band_rows_on_every_instruction_set_match_the_generic_pass() {
        for (dh, sam) in [(32, true), (16, false), (12, true)] {
            let (rows, n, c, window) = (2, 11, 2 * dh, 4);
            let qkv: Vec<f32> = values(rows * n * 3 * c, 1)
                .iter()
                .map(|v| v / 10.0)
                .collect();
            let (bk, bv) = (
                values((2 * window + 1) * c, 2),
                values((2 * window + 1) * c, 3),
            );
            let (dk, dv) = (values(rows * n * c, 4), values(rows * n * c, 5));
            let band = Band {
                n,
                c,
                dh,
                window,
                qkv: &qkv,
                bk: &bk,
                bv: &bv,
                dk: sam.then_some(&dk[..]),
                dv: sam.then_some(&dv[..]),
            };
            let mut want = vec![0f32; rows * n * c];
            band_rows(&band, &mut want);
            for isa in isa::runnable() {
                let mut got = vec![0f32; rows * n * c];
                band_rows_on(isa, &band, &mut got);
                assert!(max_gap(&got, &want) < 1e-4, "{isa:?} dh {dh}");
            }
        }
    }
}
