//! Single-threaded CPU kernels for the sampling path's softmax and layer norm.
//!
//! candle-nn's fused CPU versions split their rows with rayon. Sampling runs with a one-thread rayon
//! pool (`crate::configure_inference_threads`) and spreads each step over its own threads
//! ([`super::chunked`], [`super::sharded`]), so every such call from those threads was handed to the
//! one rayon worker and waited for it: the threads queued behind each other at every normalization
//! and softmax. These run on the calling thread. Forward only, f32, contiguous; anything else (and
//! training, which needs gradients) takes candle's ops.

use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor};

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout) -> Option<&'a [f32]> {
    match (s, l.contiguous_offsets()) {
        (CpuStorage::F32(v), Some((a, b))) => Some(&v[a..b]),
        _ => None,
    }
}

struct SoftmaxLastDim;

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
        for (x, y) in src.chunks_exact(d).zip(dst.chunks_exact_mut(d)) {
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
        Ok((CpuStorage::F32(dst), l.shape().clone()))
    }
}

struct LayerNormOp {
    eps: f32,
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
        let (Some(x), Some(w), Some(b)) = (contiguous(s1, l1), contiguous(s2, l2), contiguous(s3, l3))
        else {
            candle_core::bail!("layer norm: f32 contiguous inputs expected")
        };
        let d = w.len();
        if d == 0 || b.len() != d || l1.dims().last() != Some(&d) {
            candle_core::bail!("layer norm: weight and bias must match the last dimension")
        }
        let mut dst = vec![0f32; x.len()];
        let n = d as f32;
        for (xr, yr) in x.chunks_exact(d).zip(dst.chunks_exact_mut(d)) {
            let mean = xr.iter().sum::<f32>() / n;
            let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
            let inv = 1.0 / (var + self.eps).sqrt();
            for (((y, v), wi), bi) in yr.iter_mut().zip(xr).zip(w).zip(b) {
                *y = (v - mean) * inv * wi + bi;
            }
        }
        Ok((CpuStorage::F32(dst), l1.shape().clone()))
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
    fits(x).then(|| x.apply_op1_no_bwd(&SoftmaxLastDim))
}

/// Layer norm over the last dimension on the calling thread, or `None` when the inputs do not fit.
pub(crate) fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f32) -> Option<Result<Tensor>> {
    (fits(x) && fits(w) && fits(b)).then(|| x.apply_op3_no_bwd(w, b, &LayerNormOp { eps }))
}
