//! The fused sliding-window attention of sampling: one pass per query over its band, per
//! instruction set (`model::isa`).

use super::{fits, with_f32_slices};
use crate::model::isa::{self, Isa};
use candle_core::{Result, Tensor};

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
    use super::super::{max_gap, test_values};
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        test_values(len, seed, 2000, 10.0)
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
