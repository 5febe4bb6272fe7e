//! Sliding-window attention as one differentiable op, for training (and any pass without the
//! sampling model's stacked projections).
//!
//! Why: the blocked, skewed composition of `attention::banded_heads` is ~25 graph nodes per layer
//! (head-major copies, padding, gathers, skews, small batched products, the mask add), each a pass
//! over memory forward and more backward; `perf` put a fifth of a t2m training step's main thread in
//! the attention's copies and element-wise passes. Here the forward is one pass over the band, and the
//! backward one more that recomputes the probabilities (the band is `2K + 1` wide, so keeping them
//! would save little) and writes every gradient at once:
//!
//! with `k̃_ij = k_j + dk_j + bk_{j−i}`, `ṽ_ij = v_j + dv_j + bv_{j−i}`, `p_i = softmax_j(q_i·k̃_ij / √dh)`
//! and `out_i = Σ_j p_ij ṽ_ij`, given `g_i = ∂L/∂out_i`:
//! `dp_ij = g_i·ṽ_ij`, `ds_ij = p_ij (dp_ij − Σ_j p_ij dp_ij) / √dh`,
//! `dq_i = Σ_j ds_ij k̃_ij`, `dk_j (and dk's SAM bias, bk_{j−i}) += ds_ij q_i`,
//! `dv_j (and dv_j, bv_{j−i}) += p_ij g_i`.
//!
//! Values and gradients are checked against the composition in tests/model/kernels_grad.rs. Rows of
//! the batch are split over rayon's threads (training's two; a one-thread pool in sampling runs them
//! inline). f32 on the CPU only; anything else, and key-masked batches, keep the composition.

use super::isa::{self, Isa};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};

/// The shapes of one band pass: `rows × n` tokens, `c` channels in heads of `dh`, half-window `k`.
#[derive(Clone, Copy, Debug)]
struct Dims {
    rows: usize,
    n: usize,
    c: usize,
    dh: usize,
    k: usize,
}

impl Dims {
    fn w(&self) -> usize {
        2 * self.k + 1
    }

    /// Checks `qkv (rows, n, 3c)`, `bkv (2K+1, 2c)` and SAM's `dkv (rows, n, 2c)` against each other.
    fn of(
        qkv: &Layout,
        bkv: &Layout,
        dkv: Option<&Layout>,
        heads: usize,
        k: usize,
    ) -> Result<Dims> {
        let (rows, n, c3) = qkv.shape().dims3()?;
        let c = c3 / 3;
        let ok = c3 % 3 == 0
            && heads > 0
            && c % heads == 0
            && bkv.dims() == [2 * k + 1, 2 * c]
            && dkv.is_none_or(|l| l.dims() == [rows, n, 2 * c]);
        if !ok {
            candle_core::bail!(
                "banded attention: qkv {:?}, position parts {:?}, SAM biases {:?}, window {k}, {heads} heads",
                qkv.dims(),
                bkv.dims(),
                dkv.map(|l| l.dims())
            )
        }
        Ok(Dims {
            rows,
            n,
            c,
            dh: c / heads,
            k,
        })
    }
}

fn slice<'a>(what: &str, s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    match super::kernels::contiguous(s, l) {
        Some(v) => Ok(v),
        None => candle_core::bail!("banded attention {what}: f32 contiguous input expected"),
    }
}

/// The band's inputs for one batch row: `qkv (n, 3c)`, SAM's `dkv (n, 2c)` if any, `bkv (W, 2c)`.
#[derive(Clone, Copy)]
struct Inputs<'a> {
    d: Dims,
    qkv: &'a [f32],
    bkv: &'a [f32],
    dkv: Option<&'a [f32]>,
}

impl Inputs<'_> {
    /// Where the effective key (`part` 0) or value (`part` 1) of token `j` of row `r`, head channels
    /// from `h0`, seen from offset index `o`, comes from: its offsets in `qkv`, `dkv` and `bkv`.
    #[inline(always)]
    fn offsets(&self, part: usize, r: usize, j: usize, o: usize, h0: usize) -> [usize; 3] {
        let Dims { n, c, .. } = self.d;
        [
            (r * n + j) * 3 * c + (1 + part) * c + h0,
            (r * n + j) * 2 * c + part * c + h0,
            o * 2 * c + part * c + h0,
        ]
    }

    /// The effective key or value ([`Self::offsets`]) `kv + sam + b`, written into `dst` (`dh`).
    #[inline(always)]
    fn effective(&self, part: usize, r: usize, j: usize, o: usize, h0: usize, dst: &mut [f32]) {
        let dh = self.d.dh;
        let [kv, sam, b] = self.offsets(part, r, j, o, h0);
        let kv = &self.qkv[kv..kv + dh];
        let b = &self.bkv[b..b + dh];
        match self.dkv {
            Some(s) => {
                let sb = &s[sam..sam + dh];
                for (((d, a), b), s) in dst.iter_mut().zip(kv).zip(b).zip(sb) {
                    *d = a + s + b;
                }
            }
            None => {
                for ((d, a), b) in dst.iter_mut().zip(kv).zip(b) {
                    *d = a + b;
                }
            }
        }
    }

    fn q(&self, r: usize, i: usize, h0: usize) -> &[f32] {
        let Dims { n, c, dh, .. } = self.d;
        &self.qkv[(r * n + i) * 3 * c + h0..][..dh]
    }
}

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Sixteen partial sums, so the loop vectorizes (a single chain cannot be reassociated).
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = acc.iter().sum::<f32>();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline(always)]
fn axpy(a: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// Softmax probabilities of query `i`'s band into `p[..cnt]` (its keys `lo..=hi`), with the
/// effective keys kept in `keys` (`cnt × dh`) for the backward pass.
#[inline(always)]
fn probabilities(s: &Inputs, r: usize, i: usize, h0: usize, p: &mut [f32], keys: &mut [f32]) {
    let Dims { n, dh, k, .. } = s.d;
    let (lo, hi) = (i.saturating_sub(k), (i + k).min(n - 1));
    let scale = 1.0 / (dh as f32).sqrt();
    let q = s.q(r, i, h0);
    let mut max = f32::NEG_INFINITY;
    for (t, j) in (lo..=hi).enumerate() {
        let key = &mut keys[t * dh..(t + 1) * dh];
        s.effective(0, r, j, j + k - i, h0, key);
        p[t] = dot(q, key) * scale;
        max = max.max(p[t]);
    }
    normalize(&mut p[..hi + 1 - lo], max);
}

/// Logits whose largest is `max` → softmax probabilities, in place.
#[inline(always)]
fn normalize(p: &mut [f32], max: f32) {
    let mut sum = 0f32;
    for l in p.iter_mut() {
        *l = (*l - max).exp();
        sum += *l;
    }
    let inv = 1.0 / sum;
    for l in p.iter_mut() {
        *l *= inv;
    }
}

/// Forward pass of batch rows `r0..`, `out` their `(rows, n, c)` output.
#[inline(always)]
fn forward_rows(s: &Inputs, r0: usize, out: &mut [f32]) {
    let Dims { n, c, dh, k, .. } = s.d;
    let w = s.d.w();
    let (mut p, mut keys, mut val) = (vec![0f32; w], vec![0f32; w * dh], vec![0f32; dh]);
    for (rr, orow) in out.chunks_exact_mut(n * c).enumerate() {
        let r = r0 + rr;
        for i in 0..n {
            let lo = i.saturating_sub(k);
            let hi = (i + k).min(n - 1);
            for h0 in (0..c).step_by(dh) {
                probabilities(s, r, i, h0, &mut p, &mut keys);
                let dst = &mut orow[i * c + h0..i * c + h0 + dh];
                for (t, j) in (lo..=hi).enumerate() {
                    s.effective(1, r, j, j + k - i, h0, &mut val);
                    axpy(p[t], &val, dst);
                }
            }
        }
    }
}

/// Backward pass of batch rows `r0..`: `dqkv` their `(rows, n, 3c)` gradient (zeroed), `g` the output
/// gradient of all rows; returns this block's share of the position parts' gradient `(W, 2c)`.
#[inline(always)]
fn backward_rows(s: &Inputs, g: &[f32], r0: usize, dqkv: &mut [f32]) -> Vec<f32> {
    let Dims { n, c, dh, k, .. } = s.d;
    let w = s.d.w();
    let scale = 1.0 / (dh as f32).sqrt();
    let mut dbkv = vec![0f32; w * 2 * c];
    let (mut p, mut keys, mut val, mut dp) = (
        vec![0f32; w],
        vec![0f32; w * dh],
        vec![0f32; dh],
        vec![0f32; w],
    );
    for (rr, drow) in dqkv.chunks_exact_mut(n * 3 * c).enumerate() {
        let r = r0 + rr;
        for i in 0..n {
            let lo = i.saturating_sub(k);
            let hi = (i + k).min(n - 1);
            for h0 in (0..c).step_by(dh) {
                probabilities(s, r, i, h0, &mut p, &mut keys);
                let gi = &g[(r * n + i) * c + h0..][..dh];
                let mut sum = 0f32;
                for (t, j) in (lo..=hi).enumerate() {
                    s.effective(1, r, j, j + k - i, h0, &mut val);
                    dp[t] = dot(gi, &val);
                    sum += p[t] * dp[t];
                }
                let q = s.q(r, i, h0);
                for (t, j) in (lo..=hi).enumerate() {
                    let o = j + k - i;
                    let ds = p[t] * (dp[t] - sum) * scale;
                    // dq_i += ds · k̃
                    axpy(
                        ds,
                        &keys[t * dh..(t + 1) * dh],
                        &mut drow[i * 3 * c + h0..][..dh],
                    );
                    // dk_j and bk_o += ds · q_i; dv_j and bv_o += p · g_i
                    axpy(ds, q, &mut drow[j * 3 * c + c + h0..][..dh]);
                    axpy(ds, q, &mut dbkv[o * 2 * c + h0..][..dh]);
                    axpy(p[t], gi, &mut drow[j * 3 * c + 2 * c + h0..][..dh]);
                    axpy(p[t], gi, &mut dbkv[o * 2 * c + c + h0..][..dh]);
                }
            }
        }
    }
    dbkv
}

/// Runs `f(first row, rows' slice)` over blocks of batch rows on rayon's pool, one block per thread
/// (or inline with one thread or one row).
fn over_rows<R: Send>(
    rows: usize,
    row_len: usize,
    dst: &mut [f32],
    f: impl Fn(usize, &mut [f32]) -> R + Sync,
) -> Vec<R> {
    let threads = rayon::current_num_threads().min(rows).max(1);
    if threads == 1 {
        return vec![f(0, dst)];
    }
    let per = rows.div_ceil(threads);
    use rayon::prelude::*;
    dst.par_chunks_mut(per * row_len)
        .enumerate()
        .map(|(b, d)| f(b * per, d))
        .collect()
}

mod avx512;
use avx512::{backward_rows_avx512, forward_rows_avx512};

/// [`forward_rows`] compiled for AVX2 and FMA (its loops are written to vectorize).
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_rows_avx2(s: &Inputs, r0: usize, out: &mut [f32]) {
    forward_rows(s, r0, out)
}

/// [`backward_rows`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn backward_rows_avx2(s: &Inputs, g: &[f32], r0: usize, dqkv: &mut [f32]) -> Vec<f32> {
    backward_rows(s, g, r0, dqkv)
}

fn forward_on(isa: Isa, s: &Inputs) -> Vec<f32> {
    let Dims { rows, n, c, .. } = s.d;
    let mut out = vec![0f32; rows * n * c];
    let isa = isa.here();
    over_rows(rows, n * c, &mut out, |r0, o| match isa {
        // SAFETY: `Isa::here` keeps to what the CPU runs.
        Isa::Avx512 | Isa::Amx => unsafe { forward_rows_avx512(s, r0, o) },
        Isa::Avx2 => unsafe { forward_rows_avx2(s, r0, o) },
        Isa::Generic => forward_rows(s, r0, o),
    });
    out
}

/// `(dqkv (rows, n, 3c), dbkv (W, 2c))`.
fn backward_on(isa: Isa, s: &Inputs, g: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let Dims { rows, n, c, .. } = s.d;
    let mut dqkv = vec![0f32; rows * n * 3 * c];
    let isa = isa.here();
    let parts = over_rows(rows, n * 3 * c, &mut dqkv, |r0, d| match isa {
        // SAFETY: `Isa::here` keeps to what the CPU runs.
        Isa::Avx512 | Isa::Amx => unsafe { backward_rows_avx512(s, g, r0, d) },
        Isa::Avx2 => unsafe { backward_rows_avx2(s, g, r0, d) },
        Isa::Generic => backward_rows(s, g, r0, d),
    });
    let mut dbkv = vec![0f32; s.d.w() * 2 * c];
    for part in parts {
        for (a, b) in dbkv.iter_mut().zip(part) {
            *a += b;
        }
    }
    (dqkv, dbkv)
}

/// The op over `(qkv, bkv)` (no SAM biases) or `(qkv, bkv, dkv)`.
#[derive(Clone, Copy)]
struct BandOp {
    heads: usize,
    window: usize,
}

impl BandOp {
    fn fwd(&self, ins: &[(&CpuStorage, &Layout)]) -> Result<(CpuStorage, Shape)> {
        let d = Dims::of(
            ins[0].1,
            ins[1].1,
            ins.get(2).map(|x| x.1),
            self.heads,
            self.window,
        )?;
        let s = Inputs {
            d,
            qkv: slice("qkv", ins[0].0, ins[0].1)?,
            bkv: slice("position parts", ins[1].0, ins[1].1)?,
            dkv: match ins.get(2) {
                Some((st, l)) => Some(slice("SAM biases", st, l)?),
                None => None,
            },
        };
        Ok((
            CpuStorage::F32(forward_on(isa::active(), &s)),
            Shape::from((d.rows, d.n, d.c)),
        ))
    }

    /// Gradients of `qkv` and `bkv` (and of `dkv`, the k | v part of qkv's).
    fn grads(&self, args: &[&Tensor], grad: &Tensor) -> Result<(Tensor, Tensor)> {
        let grad = grad.contiguous()?;
        let mut all: Vec<&Tensor> = args.to_vec();
        all.push(&grad);
        let what = "banded attention backward";
        let (dqkv, dbkv, d) = super::kernels::with_f32_slices(what, &all, |v, l| {
            let dkv_l = (args.len() == 3).then(|| &l[2]);
            let d = Dims::of(&l[0], &l[1], dkv_l, self.heads, self.window)?;
            let s = Inputs {
                d,
                qkv: v[0],
                bkv: v[1],
                dkv: (args.len() == 3).then(|| v[2]),
            };
            let g = v[args.len()];
            if g.len() != d.rows * d.n * d.c {
                candle_core::bail!(
                    "banded attention backward: gradient {:?}",
                    l[args.len()].dims()
                )
            }
            let (a, b) = backward_on(isa::active(), &s, g);
            Ok((a, b, d))
        })?;
        let dev = args[0].device();
        Ok((
            Tensor::from_vec(dqkv, (d.rows, d.n, 3 * d.c), dev)?,
            Tensor::from_vec(dbkv, (d.w(), 2 * d.c), dev)?,
        ))
    }
}

impl CustomOp2 for BandOp {
    fn name(&self) -> &'static str {
        "flexmogen-banded-attention"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        self.fwd(&[(s1, l1), (s2, l2)])
    }

    fn bwd(
        &self,
        qkv: &Tensor,
        bkv: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (a, b) = self.grads(&[qkv, bkv], grad)?;
        Ok((Some(a), Some(b)))
    }
}

impl CustomOp3 for BandOp {
    fn name(&self) -> &'static str {
        "flexmogen-banded-attention-sam"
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
        self.fwd(&[(s1, l1), (s2, l2), (s3, l3)])
    }

    fn bwd(
        &self,
        qkv: &Tensor,
        bkv: &Tensor,
        dkv: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (a, b) = self.grads(&[qkv, bkv, dkv], grad)?;
        let c = a.dim(2)? / 3;
        let dsam = a.narrow(2, c, 2 * c)?;
        Ok((Some(a), Some(b), Some(dsam)))
    }
}

/// Banded attention before the output projection: `qkv` `(B, N, 3c)` (the stacked projections),
/// the position parts `bkv = bk | bv` `(2K+1, 2c)`, SAM's biases `dkv = dk | dv` `(B, N, 2c)` if
/// any → `(B, N, c)`, differentiable in all of them. `None` where an input is not f32 on the CPU.
pub fn banded_attention(
    qkv: &Tensor,
    bkv: &Tensor,
    dkv: Option<&Tensor>,
    heads: usize,
    window: usize,
) -> Option<Result<Tensor>> {
    let fits = super::kernels::fits_train;
    if !(fits(qkv) && fits(bkv) && dkv.is_none_or(fits)) {
        return None;
    }
    let op = BandOp { heads, window };
    Some((|| {
        let (qkv, bkv) = (qkv.contiguous()?, bkv.contiguous()?);
        match dkv {
            Some(dkv) => qkv.apply_op3(&bkv, &dkv.contiguous()?, op),
            None => qkv.apply_op2(&bkv, op),
        }
    })())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::model::kernels::test_values(len, seed, 1000, 1.0)
    }

    /// Every instruction set this CPU runs gives the generic pass's output and gradients (head
    /// widths on and off the vector kernels' multiples, with and without SAM biases).
    #[test]
    fn every_instruction_set_matches_the_generic_pass() {
        for (dh, sam) in [(32, true), (16, false), (12, true)] {
            let d = Dims {
                rows: 2,
                n: 9,
                c: 2 * dh,
                dh,
                k: 3,
            };
            let (qkv, bkv, dkv) = (
                values(d.rows * d.n * 3 * d.c, 1),
                values(d.w() * 2 * d.c, 2),
                values(d.rows * d.n * 2 * d.c, 3),
            );
            let s = Inputs {
                d,
                qkv: &qkv,
                bkv: &bkv,
                dkv: sam.then_some(&dkv[..]),
            };
            let g = values(d.rows * d.n * d.c, 4);
            let want = forward_on(Isa::Generic, &s);
            let (want_dq, want_db) = backward_on(Isa::Generic, &s, &g);
            let close = crate::model::kernels::max_gap;
            for isa in isa::runnable() {
                let got = forward_on(isa, &s);
                let (dq, db) = backward_on(isa, &s, &g);
                assert!(close(&got, &want) < 1e-5, "{isa:?} dh {dh}: forward");
                assert!(close(&dq, &want_dq) < 1e-4, "{isa:?} dh {dh}: dqkv");
                assert!(close(&db, &want_db) < 1e-4, "{isa:?} dh {dh}: dbkv");
            }
        }
    }
}
