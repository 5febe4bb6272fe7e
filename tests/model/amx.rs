//! AMX tile products against the plain f32 product, at the denoiser's sizes and at ragged ones.
//! On a CPU without AMX the tests say so and check nothing else.

use flexmogen::model::amx::{self, Packed};
use flexmogen::model::SeededRng;

fn values(rng: &mut SeededRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.normal() as f32).collect()
}

/// Largest error relative to the scale `Σ|x||w|` of each output.
fn worst(m: usize, k: usize, n: usize, three: bool) -> f32 {
    let mut rng = SeededRng::new(7 + (m * k * n) as u64);
    let x = values(&mut rng, m * k);
    let wt = values(&mut rng, k * n);
    let bias = values(&mut rng, n);
    let p = Packed::new(&wt, k, n, Some(bias.clone()), true);
    let mut out = vec![0f32; m * n];
    amx::matmul(&x, m, &p, three, &mut out);
    let mut worst = 0f32;
    for i in 0..m {
        for j in 0..n {
            let (mut exact, mut scale) = (bias[j] as f64, bias[j].abs() as f64);
            for t in 0..k {
                let prod = x[i * k + t] as f64 * wt[t * n + j] as f64;
                exact += prod;
                scale += prod.abs();
            }
            worst = worst.max(((out[i * n + j] as f64 - exact).abs() / scale) as f32);
        }
    }
    worst
}

const SIZES: [(usize, usize, usize); 5] = [
    (192, 256, 1024), // a step's MLP input projection, 3 rows × 64 tokens
    (150, 1024, 256), // its output projection at 200 frames
    (50, 32, 256),    // the latent input projection
    (33, 48, 40),     // nothing a multiple of the tile sizes
    (1, 256, 32),     // one token
];

#[test]
fn three_products_match_f32_to_about_sixteen_bits() {
    if !amx::available() {
        eprintln!("no AMX on this CPU: tile products not tested");
        return;
    }
    for (m, k, n) in SIZES {
        let e = worst(m, k, n, true);
        assert!(e < 3e-5, "bf16x3 {m}×{k}×{n}: relative error {e}");
    }
}

#[test]
fn one_product_is_within_bf16_rounding() {
    if !amx::available() {
        eprintln!("no AMX on this CPU: tile products not tested");
        return;
    }
    for (m, k, n) in SIZES {
        let e = worst(m, k, n, false);
        // Each input rounded to 8 mantissa bits: ≤ 2 · 2^-9 of the scale, and well above bf16x3's.
        assert!(e < 4e-3 && e > 1e-4, "bf16 {m}×{k}×{n}: relative error {e}");
    }
}

#[test]
fn fused_silu_matches_the_formula() {
    let xs: Vec<f32> = (-2000..=2000)
        .map(|i| i as f32 * 0.05)
        .chain([-1e4, 1e4, 0.0])
        .collect();
    let mut ys = xs.clone();
    flexmogen::model::kernels::silu_in_place(&mut ys);
    for (x, y) in xs.iter().zip(&ys) {
        let exact = *x as f64 / (1.0 + (-*x as f64).exp());
        let err = (*y as f64 - exact).abs() / exact.abs().max(1e-30);
        assert!(
            err < 1e-6 || (*y as f64 - exact).abs() < 1e-30,
            "silu({x}) = {y}, exact {exact}"
        );
    }
}

/// Training's products (`amx::matmul_strided`, every transposition candle hands gemm): against an
/// f64 product, at a linear layer's forward (x · Wᵀ), its input gradient (dy · W) and its weight
/// gradient (dyᵀ · x) at training's sizes, and at ragged ones.
#[test]
fn strided_products_match_f32_in_every_layout() {
    use flexmogen::model::amx::Strided;
    if !amx::available() {
        eprintln!("no AMX on this CPU: tile products not tested");
        return;
    }
    let mut rng = SeededRng::new(11);
    for (m, k, n) in [
        (640, 256, 768),
        (768, 640, 256),
        (33, 48, 40),
        (70, 1, 50),
        (5, 300, 3),
    ] {
        let a = values(&mut rng, m * k);
        let b = values(&mut rng, k * n);
        // The same values stored row-major and transposed.
        let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        // And a view whose rows are not contiguous either way, as batched products hand over:
        // element (i, j) at 2i + 2mj, every other value unused.
        let mut spread = vec![f32::NAN; 2 * m * k];
        for i in 0..m {
            for j in 0..k {
                spread[2 * i + 2 * m * j] = a[i * k + j];
            }
        }
        let layouts_a = [
            Strided {
                v: &a,
                rs: k,
                cs: 1,
            },
            Strided {
                v: &at,
                rs: 1,
                cs: m,
            },
            Strided {
                v: &spread,
                rs: 2,
                cs: 2 * m,
            },
        ];
        let layouts_b = [
            Strided {
                v: &b,
                rs: n,
                cs: 1,
            },
            Strided {
                v: &bt,
                rs: 1,
                cs: k,
            },
        ];
        // The exact product and each output's scale Σ|a||b|, once per size (the debug suite runs
        // this too).
        let (mut exact, mut scale) = (vec![0f64; m * n], vec![0f64; m * n]);
        for i in 0..m {
            for t in 0..k {
                let x = a[i * k + t] as f64;
                for j in 0..n {
                    let prod = x * b[t * n + j] as f64;
                    exact[i * n + j] += prod;
                    scale[i * n + j] += prod.abs();
                }
            }
        }
        for (ia, sa) in layouts_a.iter().enumerate() {
            for (ib, sb) in layouts_b.iter().enumerate() {
                for three in [true, false] {
                    let mut out = vec![f32::NAN; m * n];
                    amx::matmul_strided(m, n, k, *sa, *sb, three, &mut out);
                    let worst = out
                        .iter()
                        .zip(exact.iter().zip(&scale))
                        .map(|(o, (e, s))| (*o as f64 - e).abs() / s)
                        .fold(0f64, f64::max);
                    // bf16 keeps 8 significant bits: each input within 2^-8, a product 2^-7.
                    let bound = if three { 3e-5 } else { 8e-3 };
                    assert!(
                        worst < bound,
                        "{m}×{k}×{n}, a layout {ia}, b layout {ib}, three {three}: error {worst}"
                    );
                }
            }
        }
    }
}
