//! The band pass's forward and backward with AVX-512 intrinsics, for head widths of whole vectors
//! of 16 (the plain loops of the parent module otherwise).

use super::{backward_rows, forward_rows, normalize, Dims, Inputs};

/// Head widths the vector kernels take: whole vectors of 16, at most 8 of them kept in registers.
fn vector_width(dh: usize) -> bool {
    dh.is_multiple_of(16) && dh <= 128
}

/// Pointers into one batch row's effective keys or values: `kv + sam + b` per channel.
struct Effective {
    kv: *const f32,
    sam: Option<*const f32>,
    b: *const f32,
}

impl Effective {
    /// Lane block `l` (16 channels) of the effective key or value.
    ///
    /// # Safety
    /// AVX-512 F; the three pointers are valid for `16·(l + 1)` values.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn lanes(&self, l: usize) -> std::arch::x86_64::__m512 {
        use std::arch::x86_64::*;
        let x = _mm512_add_ps(
            _mm512_loadu_ps(self.kv.add(16 * l)),
            _mm512_loadu_ps(self.b.add(16 * l)),
        );
        match self.sam {
            Some(p) => _mm512_add_ps(x, _mm512_loadu_ps(p.add(16 * l))),
            None => x,
        }
    }
}

impl Inputs<'_> {
    /// Pointers to the effective key or value ([`Self::offsets`]), for the vector kernels.
    fn effective_ptrs(&self, part: usize, r: usize, j: usize, o: usize, h0: usize) -> Effective {
        let [kv, sam, b] = self.offsets(part, r, j, o, h0);
        Effective {
            kv: self.qkv[kv..].as_ptr(),
            sam: self.dkv.map(|s| s[sam..].as_ptr()),
            b: self.bkv[b..].as_ptr(),
        }
    }
}

/// Softmax probabilities of query `i`'s band (head channels `h0..`) into `p[..cnt]`, vector form.
///
/// # Safety
/// AVX-512 F; `vector_width(dh)`.
#[target_feature(enable = "avx512f")]
unsafe fn probabilities_avx512(s: &Inputs, r: usize, i: usize, h0: usize, p: &mut [f32]) {
    use std::arch::x86_64::*;
    let Dims { n, dh, k, .. } = s.d;
    let lanes = dh / 16;
    let (lo, hi) = (i.saturating_sub(k), (i + k).min(n - 1));
    let scale = 1.0 / (dh as f32).sqrt();
    let qp = s.q(r, i, h0).as_ptr();
    let mut q = [_mm512_setzero_ps(); 8];
    for (l, v) in q.iter_mut().enumerate().take(lanes) {
        *v = _mm512_loadu_ps(qp.add(16 * l));
    }
    let mut max = f32::NEG_INFINITY;
    for (t, j) in (lo..=hi).enumerate() {
        let e = s.effective_ptrs(0, r, j, j + k - i, h0);
        let mut acc = _mm512_setzero_ps();
        for (l, qv) in q.iter().enumerate().take(lanes) {
            acc = _mm512_fmadd_ps(*qv, e.lanes(l), acc);
        }
        p[t] = _mm512_reduce_add_ps(acc) * scale;
        max = max.max(p[t]);
    }
    normalize(&mut p[..hi + 1 - lo], max);
}

/// [`forward_rows`] with AVX-512 intrinsics (`vector_width(dh)`).
///
/// # Safety
/// AVX-512 F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn forward_rows_avx512(s: &Inputs, r0: usize, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let Dims { n, c, dh, k, .. } = s.d;
    if !vector_width(dh) {
        return forward_rows(s, r0, out);
    }
    let lanes = dh / 16;
    let mut p = vec![0f32; s.d.w()];
    for (rr, orow) in out.chunks_exact_mut(n * c).enumerate() {
        let r = r0 + rr;
        for i in 0..n {
            let lo = i.saturating_sub(k);
            let hi = (i + k).min(n - 1);
            for h0 in (0..c).step_by(dh) {
                probabilities_avx512(s, r, i, h0, &mut p);
                let mut acc = [_mm512_setzero_ps(); 8];
                for (t, j) in (lo..=hi).enumerate() {
                    let e = s.effective_ptrs(1, r, j, j + k - i, h0);
                    let pt = _mm512_set1_ps(p[t]);
                    for (l, a) in acc.iter_mut().enumerate().take(lanes) {
                        *a = _mm512_fmadd_ps(pt, e.lanes(l), *a);
                    }
                }
                let dst = orow[i * c + h0..i * c + h0 + dh].as_mut_ptr();
                for (l, a) in acc.iter().enumerate().take(lanes) {
                    _mm512_storeu_ps(dst.add(16 * l), *a);
                }
            }
        }
    }
}

/// `*p += a·x` for one vector of 16.
///
/// # Safety
/// AVX-512 F; `p` valid for 16 values.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn add_scaled(p: *mut f32, a: std::arch::x86_64::__m512, x: std::arch::x86_64::__m512) {
    use std::arch::x86_64::*;
    _mm512_storeu_ps(p, _mm512_fmadd_ps(a, x, _mm512_loadu_ps(p)));
}

/// [`backward_rows`] with AVX-512 intrinsics (`vector_width(dh)`).
///
/// # Safety
/// AVX-512 F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn backward_rows_avx512(
    s: &Inputs,
    g: &[f32],
    r0: usize,
    dqkv: &mut [f32],
) -> Vec<f32> {
    use std::arch::x86_64::*;
    let Dims { n, c, dh, k, .. } = s.d;
    if !vector_width(dh) {
        return backward_rows(s, g, r0, dqkv);
    }
    let w = s.d.w();
    let lanes = dh / 16;
    let scale = 1.0 / (dh as f32).sqrt();
    let mut dbkv = vec![0f32; w * 2 * c];
    let (mut p, mut dp) = (vec![0f32; w], vec![0f32; w]);
    for (rr, drow) in dqkv.chunks_exact_mut(n * 3 * c).enumerate() {
        let r = r0 + rr;
        let d = drow.as_mut_ptr();
        for i in 0..n {
            let lo = i.saturating_sub(k);
            let hi = (i + k).min(n - 1);
            for h0 in (0..c).step_by(dh) {
                probabilities_avx512(s, r, i, h0, &mut p);
                let gp = g[(r * n + i) * c + h0..][..dh].as_ptr();
                let qp = s.q(r, i, h0).as_ptr();
                let (mut gv, mut qv) = ([_mm512_setzero_ps(); 8], [_mm512_setzero_ps(); 8]);
                for l in 0..lanes {
                    gv[l] = _mm512_loadu_ps(gp.add(16 * l));
                    qv[l] = _mm512_loadu_ps(qp.add(16 * l));
                }
                let mut sum = 0f32;
                for (t, j) in (lo..=hi).enumerate() {
                    let e = s.effective_ptrs(1, r, j, j + k - i, h0);
                    let mut acc = _mm512_setzero_ps();
                    for (l, gl) in gv.iter().enumerate().take(lanes) {
                        acc = _mm512_fmadd_ps(*gl, e.lanes(l), acc);
                    }
                    dp[t] = _mm512_reduce_add_ps(acc);
                    sum += p[t] * dp[t];
                }
                let mut dq = [_mm512_setzero_ps(); 8];
                for (t, j) in (lo..=hi).enumerate() {
                    let o = j + k - i;
                    let ds = _mm512_set1_ps(p[t] * (dp[t] - sum) * scale);
                    let pt = _mm512_set1_ps(p[t]);
                    let key = s.effective_ptrs(0, r, j, o, h0);
                    let (dk, dv) = (d.add(j * 3 * c + c + h0), d.add(j * 3 * c + 2 * c + h0));
                    let (dbk, dbv) = (
                        dbkv.as_mut_ptr().add(o * 2 * c + h0),
                        dbkv.as_mut_ptr().add(o * 2 * c + c + h0),
                    );
                    for l in 0..lanes {
                        dq[l] = _mm512_fmadd_ps(ds, key.lanes(l), dq[l]);
                        add_scaled(dk.add(16 * l), ds, qv[l]);
                        add_scaled(dbk.add(16 * l), ds, qv[l]);
                        add_scaled(dv.add(16 * l), pt, gv[l]);
                        add_scaled(dbv.add(16 * l), pt, gv[l]);
                    }
                }
                let dqp = d.add(i * 3 * c + h0);
                for (l, v) in dq.iter().enumerate().take(lanes) {
                    _mm512_storeu_ps(
                        dqp.add(16 * l),
                        _mm512_add_ps(*v, _mm512_loadu_ps(dqp.add(16 * l))),
                    );
                }
            }
        }
    }
    dbkv
}
