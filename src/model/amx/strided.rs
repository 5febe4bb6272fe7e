//! Products of strided operands on the tiles: the B-operand packing that [`super::Packed`] also uses,
//! and training's products (any transposition, packed per call) with the hook that routes candle's
//! f32 products to them.

use super::*;

/// A strided f32 matrix: element `(i, j)` at `v[i·rs + j·cs]`.
#[derive(Clone, Copy, Debug)]
pub struct Strided<'a> {
    pub v: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl Strided<'_> {
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.v[i * self.rs + j * self.cs]
    }
}

/// [`split`] of sixteen lanes: each 32-bit lane of the results holds its bf16 in the low half.
///
/// # Safety
/// The CPU has AVX-512 F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn split16(
    x: std::arch::x86_64::__m512,
) -> (std::arch::x86_64::__m512i, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    let round = |x: __m512| {
        let b = _mm512_castps_si512(x);
        let odd = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
        let r = _mm512_srli_epi32::<16>(_mm512_add_epi32(
            _mm512_add_epi32(b, _mm512_set1_epi32(0x7fff)),
            odd,
        ));
        // NaN stays NaN (as `bf16`).
        let nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(x, x);
        _mm512_mask_mov_epi32(r, nan, _mm512_set1_epi32(0x7fc0))
    };
    let hi = round(x);
    let back = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(hi));
    (hi, round(_mm512_sub_ps(x, back)))
}

/// Sixteen bf16 lanes (low halves of `v`) stored as u16 at `dst`, the first `cnt` of them.
///
/// # Safety
/// AVX-512 F and BW; `dst` valid for `cnt` u16.
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
pub(super) unsafe fn store16(v: std::arch::x86_64::__m512i, dst: *mut u16, cnt: usize) {
    use std::arch::x86_64::*;
    let mask = if cnt >= 16 { 0xffff } else { (1u16 << cnt) - 1 };
    _mm512_mask_cvtepi32_storeu_epi16(dst as *mut i16, mask, v);
}

/// Rows `r0..r0 + real` of a strided `a` whose rows are not contiguous (column-major, or the
/// strided views batched products hand over) → bf16 rows of `kp`, sixteen k values per gather.
/// `hi` and `lo` are zeroed beforehand.
///
/// # Safety
/// AVX-512 F and BW; `a` holds every element of rows `< m` and columns `< k`.
#[target_feature(enable = "avx512f,avx512bw")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn convert_a_columns(
    a: Strided,
    k: usize,
    kp: usize,
    r0: usize,
    real: usize,
    hi: &mut [u16],
    mut lo: Option<&mut [u16]>,
) {
    use std::arch::x86_64::*;
    let cs = a.cs as i32;
    let idx = _mm512_mullo_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        _mm512_set1_epi32(cs),
    );
    // Blocks of 16 rows × 16 k: in a column-major `a` the block's 16 columns are 16 cache lines,
    // which stay in L1 while its 16 rows gather from them.
    for rb in (0..real).step_by(16) {
        for kk in (0..k).step_by(16) {
            let cnt = 16.min(k - kk);
            let mask = if cnt >= 16 { 0xffff } else { (1u16 << cnt) - 1 };
            for r in rb..(rb + 16).min(real) {
                let base = a.v.as_ptr().add((r0 + r) * a.rs + kk * a.cs);
                let x = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), mask, idx, base);
                let (h, l) = split16(x);
                store16(h, hi.as_mut_ptr().add(r * kp + kk), cnt);
                if let Some(lo) = lo.as_deref_mut() {
                    store16(l, lo.as_mut_ptr().add(r * kp + kk), cnt);
                }
            }
        }
    }
}

/// One tile row of VNNI pairs from `x0` (even k) and `x1` (odd k) lanes: `h0 | h1 << 16` per lane.
///
/// # Safety
/// AVX-512 F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn pairs16(
    x0: std::arch::x86_64::__m512,
    x1: std::arch::x86_64::__m512,
) -> (std::arch::x86_64::__m512i, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    let ((h0, l0), (h1, l1)) = (split16(x0), split16(x1));
    (
        _mm512_or_si512(h0, _mm512_slli_epi32::<16>(h1)),
        _mm512_or_si512(l0, _mm512_slli_epi32::<16>(l1)),
    )
}

/// A whole 32 × 16 block of `b` into one tile (and its remainders), sixteen columns per vector:
/// rows of a row-major `b` are loaded directly, columns of a transposed one gathered.
///
/// # Safety
/// AVX-512 F; the block lies inside `b`; `th`/`tl` hold a tile's 256 u32.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn pack_tile(
    b: Strided,
    kk0: usize,
    nn0: usize,
    th: &mut [u32],
    tl: Option<&mut [u32]>,
) {
    use std::arch::x86_64::*;
    let mut tl = tl;
    let idx = _mm512_mullo_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        _mm512_set1_epi32(b.cs as i32),
    );
    for r in 0..16 {
        let (k0, k1) = (kk0 + 2 * r, kk0 + 2 * r + 1);
        let (x0, x1) = if b.cs == 1 {
            (
                _mm512_loadu_ps(b.v.as_ptr().add(k0 * b.rs + nn0)),
                _mm512_loadu_ps(b.v.as_ptr().add(k1 * b.rs + nn0)),
            )
        } else {
            (
                _mm512_i32gather_ps::<4>(idx, b.v.as_ptr().add(k0 * b.rs + nn0 * b.cs)),
                _mm512_i32gather_ps::<4>(idx, b.v.as_ptr().add(k1 * b.rs + nn0 * b.cs)),
            )
        };
        let (h, l) = pairs16(x0, x1);
        _mm512_storeu_si512(th.as_mut_ptr().add(r * 16) as *mut __m512i, h);
        if let Some(tl) = tl.as_deref_mut() {
            _mm512_storeu_si512(tl.as_mut_ptr().add(r * 16) as *mut __m512i, l);
        }
    }
}

/// The VNNI pair of `x0` (even k) and `x1` (odd k) as one u32, and the pair of their remainders.
#[inline(always)]
pub(super) fn pair(x0: f32, x1: f32) -> (u32, u32) {
    let ((h0, l0), (h1, l1)) = (split(x0), split(x1));
    (h0 as u32 | (h1 as u32) << 16, l0 as u32 | (l1 as u32) << 16)
}

/// Column blocks `cols` (of 16) of `b` `(k, n)` packed into tiles as [`Packed::new`] packs a
/// weight, as u32 pairs (one tile row = 16 pairs); `hi` (and `lo`) start at block `first` (the
/// caller's share of the whole packing). With `vector` (only from [`pack_b`], compiled for
/// AVX-512), whole 32 × 16 blocks are loaded or gathered sixteen columns at a time; edge blocks, and
/// everything without `vector`, take the element-wise path.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn pack_b_impl(
    b: Strided,
    k: usize,
    n: usize,
    kp: usize,
    cols: std::ops::Range<usize>,
    hi: &mut [u32],
    mut lo: Option<&mut [u32]>,
    first: usize,
    vector: bool,
) {
    let kbs = kp / 32;
    const T: usize = TILE_U16 / 2; // u32 pairs per tile
    for nb in cols {
        let full_n = nb * 16 + 16 <= n;
        for kb in 0..kbs {
            let base = ((nb - first) * kbs + kb) * T;
            let full_k = kb * 32 + 32 <= k;
            let (th, mut tl) = (
                &mut hi[base..base + T],
                lo.as_deref_mut().map(|l| &mut l[base..base + T]),
            );
            if vector && full_n && full_k && b.cs * 16 < i32::MAX as usize {
                // SAFETY: `vector` comes only from `pack_b`, compiled for AVX-512, and the block
                // is whole inside `b`.
                unsafe { pack_tile(b, kb * 32, nb * 16, th, tl.as_deref_mut()) };
            } else {
                for r in 0..16 {
                    for c in 0..16 {
                        let nn = nb * 16 + c;
                        let at = |kk: usize| {
                            if kk < k && nn < n {
                                b.at(kk, nn)
                            } else {
                                0.0
                            }
                        };
                        let k0 = kb * 32 + 2 * r;
                        let (h, l) = pair(at(k0), at(k0 + 1));
                        th[r * 16 + c] = h;
                        if let Some(tl) = tl.as_deref_mut() {
                            tl[r * 16 + c] = l;
                        }
                    }
                }
            }
        }
    }
}

/// [`pack_b_impl`] compiled for AVX-512.
///
/// # Safety
/// The CPU has AVX-512 F and BW ([`available`] implies both).
#[target_feature(enable = "avx512f,avx512bw")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn pack_b(
    b: Strided,
    k: usize,
    n: usize,
    kp: usize,
    cols: std::ops::Range<usize>,
    hi: &mut [u32],
    lo: Option<&mut [u32]>,
    first: usize,
) {
    pack_b_impl(b, k, n, kp, cols, hi, lo, first, true)
}

/// u32 pairs seen as the bf16 values a tile loads (u32's alignment covers u16's).
pub(super) fn as_u16(v: &[u32]) -> &[u16] {
    // SAFETY: same allocation, twice the length in half-size elements, alignment 4 ≥ 2.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const u16, v.len() * 2) }
}

/// Rows `r0..r0 + rows` of `a` `(m, k)` as bf16 rows of `kp` (zero-padded, zero rows past `m`).
///
/// # Safety
/// The CPU has AVX-512 F and BW ([`available`] implies both).
#[target_feature(enable = "avx512f,avx512bw")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn convert_a(
    a: Strided,
    m: usize,
    k: usize,
    kp: usize,
    r0: usize,
    rows: usize,
    hi: &mut [u16],
    mut lo: Option<&mut [u16]>,
) {
    let real = rows.min(m.saturating_sub(r0));
    if a.cs == 1 || k == 1 {
        let x = &a.v[(r0 * a.rs).min(a.v.len())..];
        convert_into(x, a.rs, real, k, kp, rows, hi, lo);
        return;
    }
    hi[..rows * kp].fill(0);
    if let Some(l) = lo.as_deref_mut() {
        l[..rows * kp].fill(0);
    }
    if a.cs * 16 < i32::MAX as usize {
        // Rows that are not contiguous (a transposed operand, as in a weight's gradient, or a
        // batched view): sixteen k values of a row per gather.
        convert_a_columns(a, k, kp, r0, real, hi, lo);
        return;
    }
    for r in 0..real {
        for kk in 0..k {
            let (h, l) = split(a.at(r0 + r, kk));
            hi[r * kp + kk] = h;
            if let Some(lo) = lo.as_deref_mut() {
                lo[r * kp + kk] = l;
            }
        }
    }
}

thread_local! {
    /// Per-thread buffers of [`matmul_strided`]'s left operand (hi, lo).
    static A_ROWS: RefCell<(Vec<u16>, Vec<u16>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// `out (m, n) = a (m, k) · b (k, n)`, both strided (any transposition), on AMX tiles, three
/// products (≈ f32) with `three`, else one (bf16). The rows are split over rayon's pool in blocks
/// of 32; `b` is packed once per call (its column blocks split the same way).
///
/// # Panics
/// If AMX is not [`available`] or `out` is not `m × n`.
#[allow(clippy::too_many_arguments)]
pub fn matmul_strided(
    m: usize,
    n: usize,
    k: usize,
    a: Strided,
    b: Strided,
    three: bool,
    out: &mut [f32],
) {
    use rayon::prelude::*;
    assert!(
        available(),
        "AMX tile products are not available on this CPU"
    );
    assert_eq!(out.len(), m * n, "output size");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        out.fill(0.0);
        return;
    }
    let (kp, np) = (k.div_ceil(32) * 32, n.div_ceil(32) * 32);
    let pairs = np * kp / 2;
    let mut bhi = vec![0u32; pairs];
    let mut blo = if three { vec![0u32; pairs] } else { Vec::new() };
    // Pack `b` by column blocks of 16 over the pool (SAFETY of `pack_b`: `available()`).
    let per = kp * 8;
    let blocks = np / 16;
    let threads = rayon::current_num_threads().max(1);
    let chunk = blocks.div_ceil(threads).max(1);
    let lo_chunks: Vec<Option<&mut [u32]>> = if three {
        blo.chunks_mut(chunk * per).map(Some).collect()
    } else {
        bhi.chunks(chunk * per).map(|_| None).collect()
    };
    bhi.par_chunks_mut(chunk * per)
        .zip(lo_chunks)
        .enumerate()
        .for_each(|(i, (h, l))| {
            let nb0 = i * chunk;
            unsafe { pack_b(b, k, n, kp, nb0..(nb0 + chunk).min(blocks), h, l, nb0) };
        });
    let bop = Operand {
        hi: as_u16(&bhi),
        lo: three.then_some(as_u16(&blo)),
    };
    // Rows in blocks of 32 (a whole number per thread), at least 64 rows a thread.
    let mblocks = m.div_ceil(32);
    let per_thread = mblocks.div_ceil(threads).max(2);
    out.par_chunks_mut(per_thread * 32 * n)
        .enumerate()
        .for_each(|(i, o)| {
            let r0 = i * per_thread * 32;
            let rows = o.len() / n;
            let mp = rows.div_ceil(32) * 32;
            A_ROWS.with(|s| {
                let mut s = s.borrow_mut();
                let (ahi, alo) = &mut *s;
                for v in [&mut *ahi, &mut *alo] {
                    if v.len() < mp * kp {
                        v.resize(mp * kp, 0);
                    }
                }
                // SAFETY: `available()` was asserted (AVX-512 F and BW).
                unsafe { convert_a(a, m, k, kp, r0, mp, ahi, three.then_some(&mut alo[..])) };
                let aop = Operand {
                    hi: ahi,
                    lo: three.then_some(&alo[..]),
                };
                // SAFETY: `available()` was asserted; `aop` holds `mp × kp` values, `bop`
                // `np/16 × kp/32` tiles, `o` `rows × n`.
                unsafe { tile_rows(aop, kp, rows, bop, np, n, None, o) };
            });
        });
}

/// Products smaller than this many multiply-adds stay on gemm (tile set-up and packing would
/// cost more than they save).
pub(super) const TRAINING_MIN_WORK: usize = 1 << 16;

/// 0: none installed; else 1 + the precision's index (see [`training_hook`]).
pub(super) static TRAINING: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// The precision training's matrix products take: `FLEXMOGEN_TRAIN_MATMUL` (`f32`, `bf16x3`,
/// `bf16`), else [`Precision::Bf16`] where AMX is [`available`] (bf16 products with f32 master
/// weights, moments and element-wise work, as PyTorch's bf16 autocast; `f32` elsewhere).
///
/// Why bf16 and not the ≈ f32 `bf16x3`: three products per product cost most of the tiles' gain
/// (t2m step 166 against 152 ms, benches/README.md). One bf16 product moves a step's gradients by
/// 1.3–2.9 % of their norm, less than PyTorch's autocast moves its own (1.7–6.7 %), and
/// `torch_train_reference.py` checks candle's bf16 step against that bound; the same training runs
/// in f32 and bf16 products end at the same loss (benches/README.md, "Training precision").
pub fn training_precision() -> Precision {
    let want = std::env::var("FLEXMOGEN_TRAIN_MATMUL")
        .ok()
        .and_then(|v| Precision::parse(&v))
        .unwrap_or(Precision::Bf16);
    runnable(want)
}

/// Routes every f32 matrix product of candle's CPU backend in this process (forward and backward,
/// any transposition) through [`matmul_strided`] at `p`, or back to gemm with [`Precision::F32`].
/// For training processes: sampling's linear layers have their own packed tiles ([`Packed`]).
pub fn use_for_all_products(p: Precision) {
    let p = runnable(p);
    let code = match p {
        Precision::F32 => 0,
        Precision::Bf16x3 => 1,
        Precision::Bf16 => 2,
    };
    TRAINING.store(code, std::sync::atomic::Ordering::Relaxed);
    candle_core::cpu_backend::set_f32_matmul_hook((code != 0).then_some(training_hook));
}

/// The precision [`use_for_all_products`] set (`f32`: gemm).
pub fn all_products_precision() -> Precision {
    match TRAINING.load(std::sync::atomic::Ordering::Relaxed) {
        1 => Precision::Bf16x3,
        2 => Precision::Bf16,
        _ => Precision::F32,
    }
}

pub(super) fn training_hook(p: &mut candle_core::cpu_backend::F32MatMul) -> bool {
    let three = match all_products_precision() {
        Precision::Bf16x3 => true,
        Precision::Bf16 => false,
        Precision::F32 => return false,
    };
    if p.m * p.n * p.k < TRAINING_MIN_WORK {
        return false;
    }
    let a = Strided {
        v: p.lhs,
        rs: p.lhs_rs,
        cs: p.lhs_cs,
    };
    let b = Strided {
        v: p.rhs,
        rs: p.rhs_rs,
        cs: p.rhs_cs,
    };
    matmul_strided(p.m, p.n, p.k, a, b, three, p.dst);
    true
}
