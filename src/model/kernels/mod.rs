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
//! f32 on the CPU only; anything else takes candle's ops. SiLU (`silu`) and the sampling band pass
//! (`band`) have their own files.

mod band;
mod silu;

pub(crate) use band::banded_attention;
pub use silu::{silu, silu_grad_on, silu_in_place, silu_in_place_on, silu_train};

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

/// Test inputs: `len` values spread over `-half..half` in `steps` levels, from a multiplicative hash.
#[cfg(test)]
pub(crate) fn test_values(len: usize, seed: u32, steps: u32, half: f32) -> Vec<f32> {
    (0..len)
        .map(|i| {
            ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % steps) as f32
                / steps as f32
                * 2.0
                * half
                - half
        })
        .collect()
}

/// The largest absolute difference of two slices.
#[cfg(test)]
pub(crate) fn max_gap(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}
