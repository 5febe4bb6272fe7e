//! Linear layers on Intel AMX tiles: bf16 inputs, f32 accumulation, for sampling.
//!
//! Why: a sampling step is ~1.2 GFLOP of small matrix products (3 rows × 64 tokens, width 256). In
//! f32 on AVX-512 they are half of a step and a core's floor is ~7 ms; an AMX tile product
//! (`tdpbf16ps`, 16×16×32 per instruction) does the same work several times faster.
//!
//! Precision: plain bf16 keeps 8 mantissa bits, so each product is off by up to ~0.4 % of its
//! terms' scale; one step's x̂0 moves by ~0.015 (|x̂0| ≤ 1.7; PyTorch's bf16 autocast: 0.024), and
//! `flexmogen eval` at 20 steps stays inside every 95 % interval of the f32 run (docs/EVAL.md), so
//! it is the default. [`Precision::Bf16x3`] splits every f32 into `hi + lo` (two bf16) and sums
//! `hi·hi + hi·lo + lo·hi`: three tile products, ~16 mantissa bits, x̂0 within 3e-5 of f32.
//!
//! The tile instructions are written with `asm!` (Rust's AMX intrinsics are unstable); the kernel
//! needs Linux's per-process permission for the tile state (`arch_prctl(ARCH_REQ_XCOMP_PERM)`),
//! asked once. Anything that is not an AMX CPU with that permission reports [`available`] false and
//! callers keep candle's f32 product.

use std::arch::asm;
use std::cell::RefCell;
use std::sync::OnceLock;

/// How sampling's linear layers multiply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// candle's f32 product (gemm): the reference.
    F32,
    /// AMX, each operand split into two bf16: ≈ f32.
    Bf16x3,
    /// AMX, one bf16 product: fastest, ~3 significant digits per product.
    Bf16,
}

impl Precision {
    pub fn parse(s: &str) -> Option<Precision> {
        match s.trim().to_ascii_lowercase().as_str() {
            "f32" => Some(Precision::F32),
            "bf16x3" => Some(Precision::Bf16x3),
            "bf16" => Some(Precision::Bf16),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16x3 => "bf16x3",
            Precision::Bf16 => "bf16",
        }
    }
}

/// The precision a sampling model starts with: `FLEXMOGEN_MATMUL` (`f32`, `bf16x3`, `bf16`; read
/// once), else `bf16` where AMX is [`available`] and `f32` elsewhere. A request for AMX on a CPU
/// without it gives `f32`.
pub fn default_precision() -> Precision {
    static P: OnceLock<Precision> = OnceLock::new();
    *P.get_or_init(|| {
        let want = std::env::var("FLEXMOGEN_MATMUL")
            .ok()
            .and_then(|v| Precision::parse(&v))
            .unwrap_or(Precision::Bf16);
        runnable(want)
    })
}

/// `p`, or `f32` where it needs AMX and this CPU has none.
pub fn runnable(p: Precision) -> Precision {
    if p != Precision::F32 && !available() {
        Precision::F32
    } else {
        p
    }
}

/// Whether the kernels use AMX bf16 tile products: the CPU and OS run them ([`super::isa::detected`])
/// and `FLEXMOGEN_ISA` does not force a lower instruction set.
pub fn available() -> bool {
    super::isa::active() == super::isa::Isa::Amx
}

/// bf16 of `x`, rounded to nearest even (NaN stays NaN). Branch-free, so loops over it vectorize.
#[inline(always)]
fn bf16(x: f32) -> u16 {
    let b = x.to_bits();
    let r = ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16;
    if x.is_nan() {
        0x7fc0
    } else {
        r
    }
}

#[inline(always)]
fn from_bf16(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// `(hi, lo)` with `hi + lo ≈ x` to ~16 mantissa bits.
#[inline(always)]
fn split(x: f32) -> (u16, u16) {
    let hi = bf16(x);
    (hi, bf16(x - from_bf16(hi)))
}

/// Rows of 16 u16 pairs in one B tile (32 K values × 16 columns, VNNI order).
const TILE_U16: usize = 16 * 32;

/// A linear layer's weight packed for tile products: `y = x Wᵀ + b`, `W` `(n, k)`.
#[derive(Debug)]
pub struct Packed {
    k: usize,
    n: usize,
    /// K padded to 32, N to 32.
    kp: usize,
    np: usize,
    /// `[n block of 16][k block of 32]` tiles; tile row `r` holds, for each of its 16 columns `c`,
    /// the pair `W[c][2r], W[c][2r + 1]` of its k block, as one u32 (what [`pack_b`] writes).
    hi: Vec<u32>,
    /// The remainders `W − hi` (only for [`Precision::Bf16x3`]).
    lo: Option<Vec<u32>>,
    /// Per 16-column block, a 16 × 16 tile whose every row is the bias (zeros without one): the
    /// accumulators' start.
    bias_tiles: Vec<f32>,
}

impl Packed {
    /// `wt`: the weight as `(k, n)` row-major (`Wᵀ`, the layout sampling stores linear weights in).
    pub fn new(wt: &[f32], k: usize, n: usize, bias: Option<Vec<f32>>, split_lo: bool) -> Packed {
        assert_eq!(wt.len(), k * n, "weight size");
        let (kp, np) = (k.div_ceil(32) * 32, n.div_ceil(32) * 32);
        let pairs = np * kp / 2;
        let mut hi = vec![0u32; pairs];
        let mut lo = split_lo.then(|| vec![0u32; pairs]);
        let b = Strided {
            v: wt,
            rs: n,
            cs: 1,
        };
        let blocks = 0..np / 16;
        if super::isa::active() >= super::isa::Isa::Avx512 {
            // SAFETY: the instruction set says the CPU has AVX-512 F and BW.
            unsafe { pack_b(b, k, n, kp, blocks, &mut hi, lo.as_deref_mut(), 0) };
        } else {
            pack_b_impl(b, k, n, kp, blocks, &mut hi, lo.as_deref_mut(), 0, false);
        }
        let mut bias_tiles = vec![0f32; np * 16];
        if let Some(b) = &bias {
            for (nn, &v) in b.iter().enumerate().take(n) {
                let (nb, c) = (nn / 16, nn % 16);
                for r in 0..16 {
                    bias_tiles[nb * 256 + r * 16 + c] = v;
                }
            }
        }
        Packed {
            k,
            n,
            kp,
            np,
            hi,
            lo,
            bias_tiles,
        }
    }

    pub fn k(&self) -> usize {
        self.k
    }

    pub fn n(&self) -> usize {
        self.n
    }

    /// Whether this packing carries the remainders three-product precision needs.
    pub fn has_lo(&self) -> bool {
        self.lo.is_some()
    }
}

/// 64-byte tile configuration: palette 1, eight tiles of 16 rows × 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

const TILE_CONFIG: TileConfig = {
    let mut c = [0u8; 64];
    c[0] = 1;
    let mut t = 0;
    while t < 8 {
        c[16 + 2 * t] = 64; // colsb, little-endian u16
        c[48 + t] = 16; // rows
        t += 1;
    }
    TileConfig(c)
};

thread_local! {
    /// Per-thread conversion buffers for the activations (hi, lo), reused across calls.
    static SCRATCH: RefCell<(Vec<u16>, Vec<u16>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// Activations `(m, k)` → bf16 rows of `kp` (zero-padded), `mp` rows (zero rows below `m`).
///
/// # Safety
/// The CPU has AVX-512 F and BW ([`available`] implies both).
unsafe fn convert_rows(
    x: &[f32],
    m: usize,
    k: usize,
    kp: usize,
    mp: usize,
    hi: &mut Vec<u16>,
    lo: Option<&mut Vec<u16>>,
) {
    // Every element is written (values, then zero padding), so buffers only grow.
    let fit = |v: &mut Vec<u16>| {
        if v.len() < mp * kp {
            v.resize(mp * kp, 0);
        }
    };
    fit(hi);
    let lo = lo.map(|l| {
        fit(l);
        &mut l[..mp * kp]
    });
    convert_into(x, k, m, k, kp, mp, &mut hi[..mp * kp], lo)
}

/// `rows` rows of `k` values, `rs` apart in `x`, → bf16 rows of `kp` (zero-padded), `mp` rows in
/// all (zero rows below `rows`) in `hi` (and their remainders in `lo`). Compiled for AVX-512, so
/// its loops run 16 values at a time.
///
/// # Safety
/// The CPU has AVX-512 F and BW ([`available`] implies both).
#[target_feature(enable = "avx512f,avx512bw")]
#[allow(clippy::too_many_arguments)]
unsafe fn convert_into(
    x: &[f32],
    rs: usize,
    rows: usize,
    k: usize,
    kp: usize,
    mp: usize,
    hi: &mut [u16],
    lo: Option<&mut [u16]>,
) {
    let pad = |v: &mut [u16]| {
        for r in 0..mp {
            let from = if r < rows { r * kp + k } else { r * kp };
            v[from..(r + 1) * kp].fill(0);
        }
    };
    match lo {
        Some(lo) => {
            for r in 0..rows {
                let src = &x[r * rs..r * rs + k];
                let (h, l) = (&mut hi[r * kp..r * kp + k], &mut lo[r * kp..r * kp + k]);
                for ((s, h), l) in src.iter().zip(h).zip(l) {
                    (*h, *l) = split(*s);
                }
            }
            pad(lo);
        }
        None => {
            for r in 0..rows {
                let src = &x[r * rs..r * rs + k];
                for (s, h) in src.iter().zip(&mut hi[r * kp..r * kp + k]) {
                    *h = bf16(*s);
                }
            }
        }
    }
    pad(hi);
}

/// Accumulates one 32×32 block over `kbs` k blocks: C tiles 0–3 += A(tiles 4, 5) · B(tiles 6, 7).
///
/// # Safety
/// Tiles configured by [`TILE_CONFIG`]; `a` points at 32 rows of `kbs × 32` bf16 with row stride
/// `sa` bytes; `b0`, `b1` at `kbs` consecutive 1 KiB tiles each.
unsafe fn block_pass(a: *const u16, sa: usize, b0: *const u16, b1: *const u16, kbs: usize) {
    let a2 = a.add(sa / 2 * 16);
    asm!(
        "2:",
        "tileloadd tmm4, [{a} + {sa}*1]",
        "tileloadd tmm5, [{a2} + {sa}*1]",
        "tileloadd tmm6, [{b0} + {s64}*1]",
        "tileloadd tmm7, [{b1} + {s64}*1]",
        "tdpbf16ps tmm0, tmm4, tmm6",
        "tdpbf16ps tmm1, tmm4, tmm7",
        "tdpbf16ps tmm2, tmm5, tmm6",
        "tdpbf16ps tmm3, tmm5, tmm7",
        "add {a}, 64",
        "add {a2}, 64",
        "add {b0}, 1024",
        "add {b1}, 1024",
        "dec {n}",
        "jnz 2b",
        a = inout(reg) a => _,
        a2 = inout(reg) a2 => _,
        b0 = inout(reg) b0 => _,
        b1 = inout(reg) b1 => _,
        n = inout(reg) kbs => _,
        sa = in(reg) sa,
        s64 = in(reg) 64usize,
        options(nostack, readonly),
    );
}

/// [`block_pass`] of the three products `hi·lo + hi·hi + lo·hi` in one sweep: per k block six
/// tile loads for twelve products (three separate passes load twelve), since loads from L2, not
/// the products, bound a pass.
///
/// # Safety
/// As [`block_pass`], for `a = [hi, lo]` rows and `b_hi`, `b_lo` tiles.
unsafe fn block_pass3(
    [a, al]: [*const u16; 2],
    sa: usize,
    [b0, b1]: [*const u16; 2],
    [l0, l1]: [*const u16; 2],
    kbs: usize,
) {
    let a2 = a.add(sa / 2 * 16);
    let al2 = al.add(sa / 2 * 16);
    asm!(
        "2:",
        "tileloadd tmm4, [{a} + {sa}*1]",
        "tileloadd tmm5, [{a2} + {sa}*1]",
        "tileloadd tmm6, [{l0} + {s64}*1]",
        "tileloadd tmm7, [{l1} + {s64}*1]",
        "tdpbf16ps tmm0, tmm4, tmm6",
        "tdpbf16ps tmm1, tmm4, tmm7",
        "tdpbf16ps tmm2, tmm5, tmm6",
        "tdpbf16ps tmm3, tmm5, tmm7",
        "tileloadd tmm6, [{b0} + {s64}*1]",
        "tileloadd tmm7, [{b1} + {s64}*1]",
        "tdpbf16ps tmm0, tmm4, tmm6",
        "tdpbf16ps tmm1, tmm4, tmm7",
        "tdpbf16ps tmm2, tmm5, tmm6",
        "tdpbf16ps tmm3, tmm5, tmm7",
        "tileloadd tmm4, [{al} + {sa}*1]",
        "tileloadd tmm5, [{al2} + {sa}*1]",
        "tdpbf16ps tmm0, tmm4, tmm6",
        "tdpbf16ps tmm1, tmm4, tmm7",
        "tdpbf16ps tmm2, tmm5, tmm6",
        "tdpbf16ps tmm3, tmm5, tmm7",
        "add {a}, 64",
        "add {a2}, 64",
        "add {al}, 64",
        "add {al2}, 64",
        "add {b0}, 1024",
        "add {b1}, 1024",
        "add {l0}, 1024",
        "add {l1}, 1024",
        "dec {n}",
        "jnz 2b",
        a = inout(reg) a => _,
        a2 = inout(reg) a2 => _,
        al = inout(reg) al => _,
        al2 = inout(reg) al2 => _,
        b0 = inout(reg) b0 => _,
        b1 = inout(reg) b1 => _,
        l0 = inout(reg) l0 => _,
        l1 = inout(reg) l1 => _,
        n = inout(reg) kbs => _,
        sa = in(reg) sa,
        s64 = in(reg) 64usize,
        options(nostack, readonly),
    );
}

/// `out (m, n) = x (m, k) · Wᵀ + b` with `p`'s weights; three tile products when `p` has
/// remainders and `three` is set, else one.
///
/// # Panics
/// If AMX is not [`available`] or the sizes disagree (callers check both).
pub fn matmul(x: &[f32], m: usize, p: &Packed, three: bool, out: &mut [f32]) {
    assert!(
        available(),
        "AMX tile products are not available on this CPU"
    );
    assert_eq!(x.len(), m * p.k, "activation size");
    assert_eq!(out.len(), m * p.n, "output size");
    let three = three && p.lo.is_some();
    let (kp, np, n) = (p.kp, p.np, p.n);
    let mp = m.div_ceil(32) * 32;
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        let (ahi, alo) = &mut *s;
        // SAFETY: `available()` was asserted above.
        unsafe { convert_rows(x, m, p.k, kp, mp, ahi, three.then_some(&mut *alo)) };
        let b = Operand {
            hi: as_u16(&p.hi),
            lo: if three {
                p.lo.as_deref().map(as_u16)
            } else {
                None
            },
        };
        let a = Operand {
            hi: ahi,
            lo: three.then_some(&alo[..]),
        };
        // SAFETY: `available()`; `a` holds `mp × kp` values, `b` `np/16 × kp/32` tiles, the bias
        // tiles `np/16`, and `out` `m × n`.
        unsafe { tile_rows(a, kp, m, b, np, n, Some(&p.bias_tiles), out) };
    });
}

/// One side of a tile product: bf16 values, and their remainders for three products.
#[derive(Clone, Copy)]
struct Operand<'a> {
    hi: &'a [u16],
    lo: Option<&'a [u16]>,
}

/// `out (m, n) = A · B` (+ the bias tiles' rows): `a` `mp × kp` bf16 rows (`mp` = `m` rounded up
/// to 32, zero rows below `m`), `b` packed as [`Packed`] packs (`np/16` column blocks of `kp/32`
/// tiles). Three products where both sides carry remainders (small terms first), else one.
///
/// # Safety
/// [`available`] is true and the slices hold what is said above.
#[allow(clippy::too_many_arguments)]
unsafe fn tile_rows(
    a: Operand,
    kp: usize,
    m: usize,
    b: Operand,
    np: usize,
    n: usize,
    bias_tiles: Option<&[f32]>,
    out: &mut [f32],
) {
    let kbs = kp / 32;
    let mp = m.div_ceil(32) * 32;
    debug_assert!(a.hi.len() >= mp * kp && b.hi.len() >= np * kp && out.len() >= m * n);
    let three = a.lo.is_some() && b.lo.is_some();
    let sa = kp * 2;
    let mut c = [[0f32; 256]; 4];
    let out_ptr = out.as_mut_ptr();
    asm!("ldtilecfg [{}]", in(reg) TILE_CONFIG.0.as_ptr(), options(nostack, readonly));
    for mb in (0..mp).step_by(32) {
        for nb in (0..np).step_by(32) {
            match bias_tiles {
                // The accumulators start at the bias (every row of a bias tile is the bias).
                Some(bt) => {
                    let bt = |j: usize| bt.as_ptr().add((nb / 16 + j) * 256);
                    asm!(
                        "tileloadd tmm0, [{b0} + {s}*1]",
                        "tileloadd tmm1, [{b1} + {s}*1]",
                        "tileloadd tmm2, [{b0} + {s}*1]",
                        "tileloadd tmm3, [{b1} + {s}*1]",
                        b0 = in(reg) bt(0),
                        b1 = in(reg) bt(1),
                        s = in(reg) 64usize,
                        options(nostack, readonly),
                    );
                }
                None => asm!(
                    "tilezero tmm0",
                    "tilezero tmm1",
                    "tilezero tmm2",
                    "tilezero tmm3",
                    options(nostack, nomem),
                ),
            }
            let tile = |v: &[u16], j: usize| v.as_ptr().add((nb / 16 + j) * kbs * TILE_U16);
            let a_hi = a.hi.as_ptr().add(mb * kp);
            match (three, a.lo, b.lo) {
                (true, Some(alo), Some(blo)) => block_pass3(
                    [a_hi, alo.as_ptr().add(mb * kp)],
                    sa,
                    [tile(b.hi, 0), tile(b.hi, 1)],
                    [tile(blo, 0), tile(blo, 1)],
                    kbs,
                ),
                _ => block_pass(a_hi, sa, tile(b.hi, 0), tile(b.hi, 1), kbs),
            }
            // Tiles: 0 = rows 0–15 × cols 0–15, 1 = rows 0–15 × cols 16–31, 2, 3 the next
            // rows. Whole tiles go straight into `out`, edge tiles through `c`.
            let whole = |t: usize| mb + (t / 2) * 16 + 16 <= m && nb + (t % 2) * 16 + 16 <= n;
            let dst = |t: usize, ct: &mut [f32; 256]| -> (*mut f32, usize) {
                if whole(t) {
                    (
                        out_ptr.add((mb + (t / 2) * 16) * n + nb + (t % 2) * 16),
                        n * 4,
                    )
                } else {
                    (ct.as_mut_ptr(), 64)
                }
            };
            let [c0, c1, c2, c3] = &mut c;
            let ((d0, s0), (d1, s1), (d2, s2), (d3, s3)) =
                (dst(0, c0), dst(1, c1), dst(2, c2), dst(3, c3));
            asm!(
                "tilestored [{d0} + {s0}*1], tmm0",
                "tilestored [{d1} + {s1}*1], tmm1",
                "tilestored [{d2} + {s2}*1], tmm2",
                "tilestored [{d3} + {s3}*1], tmm3",
                d0 = in(reg) d0, s0 = in(reg) s0,
                d1 = in(reg) d1, s1 = in(reg) s1,
                d2 = in(reg) d2, s2 = in(reg) s2,
                d3 = in(reg) d3, s3 = in(reg) s3,
                options(nostack),
            );
            for (t, ct) in c.iter().enumerate() {
                if whole(t) {
                    continue;
                }
                let (r0, c0) = (mb + (t / 2) * 16, nb + (t % 2) * 16);
                let cols = 16.min(n.saturating_sub(c0));
                if cols == 0 {
                    continue;
                }
                for r in 0..16.min(m.saturating_sub(r0)) {
                    let row = r0 + r;
                    std::ptr::copy_nonoverlapping(
                        ct.as_ptr().add(r * 16),
                        out_ptr.add(row * n + c0),
                        cols,
                    );
                }
            }
        }
    }
    asm!("tilerelease", options(nostack, nomem));
}

mod strided;
pub use strided::*;
