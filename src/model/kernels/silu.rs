//! SiLU: the differentiable fused op training uses (one pass each way) and the in-place pass the
//! tile products apply to the MLP's hidden layer, per instruction set (`model::isa`).

use super::{contiguous, fits_train, fused_training, rows_map, same_size_pair};
use crate::model::isa::{self, Isa};
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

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

#[cfg(test)]
mod tests {
    use super::super::{max_gap, test_values};
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        test_values(len, seed, 2000, 10.0)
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
}
