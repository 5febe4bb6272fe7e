//! Concept erasure for the style code (LEACE: Belrose et al. 2023, "LEACE: Perfect linear concept
//! erasure in closed form"). Dataset 2 mixes actions, so the style encoder's mean code also reads the
//! action (the eval's content probe is ~1.0 without it). Per slot, `x' = x − W⁺ P W (x − μ)` with `W`
//! the whitening of the codes and `P` the projection onto `W Σ_xz` (`z` the one-hot content): the
//! codes' cross-covariance with the content becomes zero, so no linear read-out of the action is left,
//! with the least change to everything else (the style).

use super::metrics::{mean_cov, symmetric_eigen};

/// A fitted eraser: per slot `E` (`slots × w × w`, row-major) and `μ` (`slots × w`).
pub struct Eraser {
    pub proj: Vec<f32>,
    pub center: Vec<f32>,
}

/// Fits the eraser on codes (`slots · width` values each) with their content labels.
pub fn fit(codes: &[Vec<f32>], labels: &[usize], classes: usize, slots: usize, w: usize) -> Eraser {
    let mut proj = vec![0f32; slots * w * w];
    let mut center = vec![0f32; slots * w];
    let n = codes.len().max(1) as f64;
    for s in 0..slots {
        let xs: Vec<Vec<f32>> = codes
            .iter()
            .map(|c| c[s * w..(s + 1) * w].to_vec())
            .collect();
        let (mu, cov) = mean_cov(&xs);
        let (vals, vecs) = symmetric_eigen(&cov, w);
        let top = vals.iter().cloned().fold(0f64, f64::max);
        // W = Σ^-1/2 and W⁺ = Σ^1/2 (pseudo-inverse on the numerically null directions).
        let root = |pow: f64| -> Vec<f64> {
            let mut m = vec![0f64; w * w];
            for (k, &l) in vals.iter().enumerate() {
                if l <= 1e-9 * top {
                    continue;
                }
                let f = l.powf(pow);
                for i in 0..w {
                    for j in 0..w {
                        m[i * w + j] += f * vecs[i * w + k] * vecs[j * w + k];
                    }
                }
            }
            m
        };
        let (wh, wp) = (root(-0.5), root(0.5));
        // Σ_xz (w × classes): covariance of the codes with the centred one-hot content.
        let prior: Vec<f64> = (0..classes)
            .map(|c| labels.iter().filter(|&&l| l == c).count() as f64 / n)
            .collect();
        let mut sxz = vec![0f64; w * classes];
        for (x, &l) in xs.iter().zip(labels) {
            for i in 0..w {
                let d = x[i] as f64 - mu[i];
                for (c, p) in prior.iter().enumerate() {
                    sxz[i * classes + c] += d * ((l == c) as u8 as f64 - p) / n;
                }
            }
        }
        let m = matmul(&wh, &sxz, w, w, classes);
        // P: projection onto the column space of M (eigenvectors of M Mᵀ with non-zero eigenvalues).
        let mut mmt = vec![0f64; w * w];
        for i in 0..w {
            for j in 0..w {
                mmt[i * w + j] = (0..classes)
                    .map(|c| m[i * classes + c] * m[j * classes + c])
                    .sum();
            }
        }
        let (pv, pvec) = symmetric_eigen(&mmt, w);
        let ptop = pv.iter().cloned().fold(0f64, f64::max);
        let mut p = vec![0f64; w * w];
        for (k, &l) in pv.iter().enumerate() {
            if l <= 1e-9 * ptop || ptop <= 0.0 {
                continue;
            }
            for i in 0..w {
                for j in 0..w {
                    p[i * w + j] += pvec[i * w + k] * pvec[j * w + k];
                }
            }
        }
        let e = matmul(&matmul(&wp, &p, w, w, w), &wh, w, w, w);
        for (dst, v) in proj[s * w * w..(s + 1) * w * w].iter_mut().zip(&e) {
            *dst = *v as f32;
        }
        for (dst, v) in center[s * w..(s + 1) * w].iter_mut().zip(&mu) {
            *dst = *v as f32;
        }
    }
    Eraser { proj, center }
}

/// `(r × k) · (k × c)`, row-major.
fn matmul(a: &[f64], b: &[f64], r: usize, k: usize, c: usize) -> Vec<f64> {
    let mut out = vec![0f64; r * c];
    for i in 0..r {
        for t in 0..k {
            let x = a[i * k + t];
            if x != 0.0 {
                for j in 0..c {
                    out[i * c + j] += x * b[t * c + j];
                }
            }
        }
    }
    out
}

impl Eraser {
    /// Applies the eraser to one code (the same formula as `StyleEncoder::erase`).
    pub fn apply(&self, code: &[f32], slots: usize, w: usize) -> Vec<f32> {
        let mut out = code.to_vec();
        for s in 0..slots {
            let o = s * w;
            let d: Vec<f32> = (0..w).map(|i| code[o + i] - self.center[o + i]).collect();
            for i in 0..w {
                let row = &self.proj[s * w * w + i * w..s * w * w + (i + 1) * w];
                out[o + i] -= row.iter().zip(&d).map(|(a, b)| a * b).sum::<f32>();
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::batch::Rng;
    use crate::train::metrics::linear_probe;

    #[test]
    fn erasing_content_leaves_no_linear_content_but_keeps_the_style() {
        // Two slots of 8: content and style both written into both slots, plus noise.
        let (slots, w, contents, styles) = (2, 8, 4, 3);
        let mut r = Rng(7);
        let mut draw = |n: usize| {
            let mut out = (vec![], vec![], vec![]);
            for _ in 0..n {
                let (c, s) = (r.below(contents), r.below(styles));
                let code: Vec<f32> = (0..slots * w)
                    .map(|i| {
                        let d = i % w;
                        let v = if d < contents {
                            (d == c) as u8 as f32 * 2.0
                        } else {
                            0.0
                        } + if d >= contents && d - contents < styles {
                            (d - contents == s) as u8 as f32 * 2.0
                        } else {
                            0.0
                        } + (d == 7) as u8 as f32 * (c as f32 - s as f32);
                        v + 0.3 * r.normal()
                    })
                    .collect();
                out.0.push(code);
                out.1.push(c);
                out.2.push(s);
            }
            out
        };
        let (xa, ca, sa) = draw(600);
        let (xb, cb, sb) = draw(300);
        let e = fit(&xa, &ca, contents, slots, w);
        let ea: Vec<Vec<f32>> = xa.iter().map(|x| e.apply(x, slots, w)).collect();
        let eb: Vec<Vec<f32>> = xb.iter().map(|x| e.apply(x, slots, w)).collect();
        let u = |v: &[usize]| v.iter().map(|&x| x as u32).collect::<Vec<_>>();
        let before = linear_probe(&xa, &u(&ca), &xb, &u(&cb), contents).unwrap();
        let after = linear_probe(&ea, &u(&ca), &eb, &u(&cb), contents).unwrap();
        let style = linear_probe(&ea, &u(&sa), &eb, &u(&sb), styles).unwrap();
        assert!(before > 0.95, "{before}");
        assert!(after < 0.4, "content after erasure {after}");
        assert!(style > 0.9, "style after erasure {style}");
    }
}
