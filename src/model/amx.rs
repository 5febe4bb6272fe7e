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

/// Whether this CPU and OS run AMX bf16 tile products (cpuid, AVX-512 for the conversions, and
/// the kernel's permission for the tile state, asked once).
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        if !(std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw"))
        {
            return false;
        }
        // CPUID.(7,0):EDX bit 22 = AMX-BF16, bit 24 = AMX-TILE.
        let edx = std::arch::x86_64::__cpuid_count(7, 0).edx;
        if edx & (1 << 22) == 0 || edx & (1 << 24) == 0 {
            return false;
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with integer arguments; failure is reported by its return value.
        unsafe {
            libc::syscall(
                libc::SYS_arch_prctl,
                ARCH_REQ_XCOMP_PERM,
                XFEATURE_XTILEDATA,
            ) == 0
        }
    })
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
    /// the pair `W[c][2r], W[c][2r + 1]` of its k block.
    hi: Vec<u16>,
    /// The remainders `W − hi` (only for [`Precision::Bf16x3`]).
    lo: Option<Vec<u16>>,
    /// Per 16-column block, a 16 × 16 tile whose every row is the bias (zeros without one): the
    /// accumulators' start.
    bias_tiles: Vec<f32>,
}

impl Packed {
    /// `wt`: the weight as `(k, n)` row-major (`Wᵀ`, the layout sampling stores linear weights in).
    pub fn new(wt: &[f32], k: usize, n: usize, bias: Option<Vec<f32>>, split_lo: bool) -> Packed {
        assert_eq!(wt.len(), k * n, "weight size");
        let (kp, np) = (k.div_ceil(32) * 32, n.div_ceil(32) * 32);
        let kbs = kp / 32;
        let mut hi = vec![0u16; np * kp];
        let mut lo = split_lo.then(|| vec![0u16; np * kp]);
        for kk in 0..k {
            for nn in 0..n {
                let (h, l) = split(wt[kk * n + nn]);
                let (nb, c) = (nn / 16, nn % 16);
                let (kb, r, p) = (kk / 32, (kk % 32) / 2, kk % 2);
                let i = (nb * kbs + kb) * TILE_U16 + r * 32 + c * 2 + p;
                hi[i] = h;
                if let Some(lo) = lo.as_mut() {
                    lo[i] = l;
                }
            }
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
/// Compiled for AVX-512, so its loops run 16 values at a time.
///
/// # Safety
/// The CPU has AVX-512 F and BW ([`available`] implies both).
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn convert_rows(
    x: &[f32],
    m: usize,
    k: usize,
    kp: usize,
    mp: usize,
    hi: &mut Vec<u16>,
    lo: Option<&mut Vec<u16>>,
) {
    // Every element is written below (values, then zero padding), so buffers only grow.
    let fit = |v: &mut Vec<u16>| {
        if v.len() < mp * kp {
            v.resize(mp * kp, 0);
        }
    };
    fit(hi);
    let pad = |v: &mut [u16]| {
        for r in 0..mp {
            let from = if r < m { r * kp + k } else { r * kp };
            v[from..(r + 1) * kp].fill(0);
        }
    };
    match lo {
        Some(lo) => {
            fit(lo);
            for r in 0..m {
                let src = &x[r * k..(r + 1) * k];
                let (h, l) = (&mut hi[r * kp..r * kp + k], &mut lo[r * kp..r * kp + k]);
                for ((s, h), l) in src.iter().zip(h).zip(l) {
                    (*h, *l) = split(*s);
                }
            }
            pad(lo);
        }
        None => {
            for r in 0..m {
                let src = &x[r * k..(r + 1) * k];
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
    let kbs = kp / 32;
    let mp = m.div_ceil(32) * 32;
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        let (ahi, alo) = &mut *s;
        // SAFETY: `available()` was asserted above.
        unsafe { convert_rows(x, m, p.k, kp, mp, ahi, three.then_some(&mut *alo)) };
        let sa = kp * 2;
        let mut c = [[0f32; 256]; 4];
        let out_ptr = out.as_mut_ptr();
        // SAFETY: `available()` granted the tile state; every pointer below stays inside `ahi`/
        // `alo` (mp × kp), the packed tiles (np/16 × kbs tiles), the bias tiles (np/16), `c`, and
        // `out` (tiles stored there only when all 16 × 16 of them are inside m × n).
        unsafe {
            asm!("ldtilecfg [{}]", in(reg) TILE_CONFIG.0.as_ptr(), options(nostack, readonly));
            for mb in (0..mp).step_by(32) {
                for nb in (0..np).step_by(32) {
                    // The accumulators start at the bias (every row of a bias tile is the bias).
                    let bt = |j: usize| p.bias_tiles.as_ptr().add((nb / 16 + j) * 256);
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
                    let tile =
                        |v: &Vec<u16>, j: usize| v.as_ptr().add((nb / 16 + j) * kbs * TILE_U16);
                    let a_hi = ahi.as_ptr().add(mb * kp);
                    if three {
                        let lo = p.lo.as_ref().expect("checked");
                        // Small terms first: hi·lo, lo·hi, then hi·hi.
                        block_pass(a_hi, sa, tile(lo, 0), tile(lo, 1), kbs);
                        block_pass(
                            alo.as_ptr().add(mb * kp),
                            sa,
                            tile(&p.hi, 0),
                            tile(&p.hi, 1),
                            kbs,
                        );
                    }
                    block_pass(a_hi, sa, tile(&p.hi, 0), tile(&p.hi, 1), kbs);
                    // Tiles: 0 = rows 0–15 × cols 0–15, 1 = rows 0–15 × cols 16–31, 2, 3 the next
                    // rows. Whole tiles go straight into `out`, edge tiles through `c`.
                    let whole =
                        |t: usize| mb + (t / 2) * 16 + 16 <= m && nb + (t % 2) * 16 + 16 <= n;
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
                            out[row * n + c0..row * n + c0 + cols]
                                .copy_from_slice(&ct[r * 16..r * 16 + cols]);
                        }
                    }
                }
            }
            asm!("tilerelease", options(nostack, nomem));
        }
    });
}
