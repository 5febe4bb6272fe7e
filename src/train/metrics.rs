//! Evaluation metrics of DESIGN.md's protocol that are plain arithmetic: foot skating, Fréchet distance,
//! top-k accuracy, and the time-varying style measures (leak, delay, fail). The classifiers that feed them
//! live in `train::classifier`.

use crate::motion::{rig, Motion};

/// A foot is on the ground when its toe joint is this low (cm) ...
pub const SKATE_HEIGHT: f32 = 5.0;
/// ... and skates when it slides more than this far (cm) horizontally in one frame at 30 fps.
pub const SKATE_DISTANCE: f32 = 2.5;

/// Share of frames in which a grounded foot slides (DESIGN.md: within 5 cm of the ground, moving more than
/// 2.5 cm in a frame, over all frames). Height is measured at the toe joint, which sits 4.2 cm above the
/// floor when the foot is flat in the data set.
pub fn foot_skating_ratio(motion: &Motion) -> f32 {
    let n = motion.num_frames();
    if n < 2 {
        return 0.0;
    }
    let p = motion.world_positions();
    let j = motion.num_joints();
    let mut skating = 0;
    for f in 0..n - 1 {
        let slides = [rig::TOES_L, rig::TOES_R].iter().any(|&t| {
            let (a, b) = (p[f * j + t], p[(f + 1) * j + t]);
            let horizontal = ((b.x - a.x).powi(2) + (b.z - a.z).powi(2)).sqrt();
            a.y.min(b.y) < SKATE_HEIGHT && horizontal > SKATE_DISTANCE
        });
        skating += slides as usize;
    }
    skating as f32 / (n - 1) as f32
}

/// Whether `label` is among the `k` highest scores.
pub fn in_top_k(scores: &[f32], label: usize, k: usize) -> bool {
    let s = scores[label];
    scores.iter().filter(|&&v| v > s).count() < k
}

/// Top-k accuracy of score rows against labels.
pub fn top_k_accuracy(scores: &[Vec<f32>], labels: &[usize], k: usize) -> f32 {
    if labels.is_empty() {
        return 0.0;
    }
    let hits = scores
        .iter()
        .zip(labels)
        .filter(|(s, &l)| in_top_k(s, l, k))
        .count();
    hits as f32 / labels.len() as f32
}

/// Mean and covariance (row-major d×d) of a set of feature vectors, in f64.
pub fn mean_cov(rows: &[Vec<f32>]) -> (Vec<f64>, Vec<f64>) {
    let d = rows.first().map_or(0, |r| r.len());
    let n = rows.len().max(1) as f64;
    let mut mean = vec![0f64; d];
    for r in rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += *v as f64 / n;
        }
    }
    let mut cov = vec![0f64; d * d];
    for r in rows {
        for a in 0..d {
            let da = r[a] as f64 - mean[a];
            for b in a..d {
                cov[a * d + b] += da * (r[b] as f64 - mean[b]);
            }
        }
    }
    let denom = (rows.len().max(2) - 1) as f64;
    for a in 0..d {
        for b in a..d {
            let v = cov[a * d + b] / denom;
            cov[a * d + b] = v;
            cov[b * d + a] = v;
        }
    }
    (mean, cov)
}

/// Eigenvalues and eigenvectors (columns, row-major) of a symmetric matrix, by cyclic Jacobi rotations.
pub fn symmetric_eigen(m: &[f64], d: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = m.to_vec();
    let mut v = vec![0f64; d * d];
    for i in 0..d {
        v[i * d + i] = 1.0;
    }
    for _sweep in 0..100 {
        let off: f64 = (0..d)
            .flat_map(|i| (0..d).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * d + j].powi(2))
            .sum();
        let scale: f64 = (0..d)
            .map(|i| a[i * d + i].powi(2))
            .sum::<f64>()
            .max(1e-300);
        if off <= 1e-22 * scale {
            break;
        }
        for p in 0..d {
            for q in p + 1..d {
                let apq = a[p * d + q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q * d + q] - a[p * d + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..d {
                    let (akp, akq) = (a[k * d + p], a[k * d + q]);
                    a[k * d + p] = c * akp - s * akq;
                    a[k * d + q] = s * akp + c * akq;
                }
                for k in 0..d {
                    let (apk, aqk) = (a[p * d + k], a[q * d + k]);
                    a[p * d + k] = c * apk - s * aqk;
                    a[q * d + k] = s * apk + c * aqk;
                }
                for k in 0..d {
                    let (vkp, vkq) = (v[k * d + p], v[k * d + q]);
                    v[k * d + p] = c * vkp - s * vkq;
                    v[k * d + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..d).map(|i| a[i * d + i]).collect(), v)
}

/// Symmetric positive semi-definite square root.
fn sqrt_psd(m: &[f64], d: usize) -> Vec<f64> {
    let (w, v) = symmetric_eigen(m, d);
    let mut out = vec![0f64; d * d];
    for (k, &wk) in w.iter().enumerate() {
        let s = wk.max(0.0).sqrt();
        for i in 0..d {
            for j in 0..d {
                out[i * d + j] += v[i * d + k] * s * v[j * d + k];
            }
        }
    }
    out
}

fn matmul(a: &[f64], b: &[f64], d: usize) -> Vec<f64> {
    let mut out = vec![0f64; d * d];
    for i in 0..d {
        for k in 0..d {
            let aik = a[i * d + k];
            for j in 0..d {
                out[i * d + j] += aik * b[k * d + j];
            }
        }
    }
    out
}

/// Fréchet distance between Gaussians fitted to two feature sets:
/// |μ₁−μ₂|² + tr(Σ₁ + Σ₂ − 2(Σ₁^½ Σ₂ Σ₁^½)^½).
pub fn frechet_distance(a: &[Vec<f32>], b: &[Vec<f32>]) -> f64 {
    let d = a.first().map_or(0, |r| r.len());
    let (ma, ca) = mean_cov(a);
    let (mb, cb) = mean_cov(b);
    let diff: f64 = ma.iter().zip(&mb).map(|(x, y)| (x - y).powi(2)).sum();
    let sa = sqrt_psd(&ca, d);
    let inner = matmul(&matmul(&sa, &cb, d), &sa, d);
    // Symmetrize against rounding before the eigen-decomposition.
    let sym: Vec<f64> = (0..d * d)
        .map(|k| 0.5 * (inner[k] + inner[(k % d) * d + k / d]))
        .collect();
    let (w, _) = symmetric_eigen(&sym, d);
    let tr_sqrt: f64 = w.iter().map(|x| x.max(0.0).sqrt()).sum();
    let tr = |c: &[f64]| (0..d).map(|i| c[i * d + i]).sum::<f64>();
    (diff + tr(&ca) + tr(&cb) - 2.0 * tr_sqrt).max(0.0)
}

/// Measures of a two-style sequence split at frame `b`, from per-window probabilities of the two
/// reference styles (DESIGN.md, time-varying protocol).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SwitchMeasures {
    /// p_other / (p_own + p_other), averaged over both segments.
    pub leak: f32,
    /// Signed frames between `b` and the centre of the first window where B outscores A (None: never).
    pub delay: Option<f32>,
}

/// `windows`: (centre frame, p_A, p_B) for the 41-frame windows at stride 4, in order.
pub fn switch_measures(
    windows: &[(usize, f32, f32)],
    b: usize,
    seg_a: (f32, f32),
    seg_b: (f32, f32),
) -> SwitchMeasures {
    let leak_a = seg_a.1 / (seg_a.0 + seg_a.1).max(1e-12);
    let leak_b = seg_b.0 / (seg_b.0 + seg_b.1).max(1e-12);
    let delay = windows
        .iter()
        .find(|(_, pa, pb)| pb > pa)
        .map(|(c, _, _)| *c as f32 - b as f32);
    SwitchMeasures {
        leak: 0.5 * (leak_a + leak_b),
        delay,
    }
}

/// Test accuracy of a multinomial logistic regression (a linear probe) fitted on `(xa, ya)` by full-batch
/// AdamW from zero weights, inputs standardized with the training set's statistics (deterministic).
pub fn linear_probe(
    xa: &[Vec<f32>],
    ya: &[u32],
    xb: &[Vec<f32>],
    yb: &[u32],
    classes: usize,
) -> candle_core::Result<f32> {
    use candle_core::{DType, Device, Module, Tensor, D};
    use candle_nn::{Optimizer, VarBuilder, VarMap};
    let dev = Device::Cpu;
    let d = xa.first().map_or(0, |r| r.len());
    if d == 0 || xb.is_empty() {
        return Ok(f32::NAN);
    }
    let (mean, cov) = mean_cov(xa);
    let var: Vec<f64> = (0..d).map(|i| cov[i * d + i]).collect();
    let stack = |x: &[Vec<f32>]| {
        let flat: Vec<f32> = x
            .iter()
            .flat_map(|r| {
                r.iter()
                    .zip(&mean)
                    .zip(&var)
                    .map(|((v, m), s)| ((*v as f64 - m) / s.sqrt().max(1e-6)) as f32)
            })
            .collect();
        Tensor::from_vec(flat, (x.len(), d), &dev)
    };
    let (ta, tb) = (stack(xa)?, stack(xb)?);
    let la = Tensor::from_slice(ya, ya.len(), &dev)?;
    // Zero initialization: the problem is convex, so the probe needs no random start, and the
    // evaluation's probe numbers are the same on every run.
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let lin = candle_nn::Linear::new(
        vb.get_with_hints((classes, d), "weight", candle_nn::Init::Const(0.0))?,
        Some(vb.get_with_hints(classes, "bias", candle_nn::Init::Const(0.0))?),
    );
    let mut opt = candle_nn::AdamW::new(
        varmap.all_vars(),
        candle_nn::ParamsAdamW {
            lr: 1e-2,
            weight_decay: 1e-2,
            ..Default::default()
        },
    )?;
    for _ in 0..300 {
        let loss = candle_nn::loss::cross_entropy(&lin.forward(&ta)?, &la)?;
        opt.backward_step(&loss)?;
    }
    let pred = lin.forward(&tb)?.argmax(D::Minus1)?.to_vec1::<u32>()?;
    let hits = pred.iter().zip(yb).filter(|(p, y)| p == y).count();
    Ok(hits as f32 / yb.len() as f32)
}

/// Mean and half-width of the 95 % confidence interval (Student's t) of repeated measurements.
pub fn mean_ci95(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, f64::NAN);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    // Two-sided 97.5 % quantiles of Student's t for n−1 degrees of freedom.
    const T: [f64; 10] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    ];
    let t = if n - 1 <= T.len() { T[n - 2] } else { 1.96 };
    (mean, t * (var / n as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_probe_reads_a_linear_label_and_not_noise() {
        // Label = which of 4 directions a noisy 8-d point lies along; a second, unrelated label is random.
        let mut r = crate::train::batch::Rng(11);
        let mut data = |n: usize| -> (Vec<Vec<f32>>, Vec<u32>, Vec<u32>) {
            let (mut x, mut y, mut z) = (vec![], vec![], vec![]);
            for _ in 0..n {
                let c = r.below(4);
                let row: Vec<f32> = (0..8)
                    .map(|d| (d == c) as u8 as f32 * 3.0 + r.normal())
                    .collect();
                x.push(row);
                y.push(c as u32);
                z.push(r.below(4) as u32);
            }
            (x, y, z)
        };
        let (xa, ya, za) = data(400);
        let (xb, yb, zb) = data(200);
        let real = linear_probe(&xa, &ya, &xb, &yb, 4).unwrap();
        let noise = linear_probe(&xa, &za, &xb, &zb, 4).unwrap();
        assert!(real > 0.9, "{real}");
        assert!(noise < 0.4, "{noise}");
        // Zero start: the same fit every time.
        assert_eq!(real, linear_probe(&xa, &ya, &xb, &yb, 4).unwrap());
    }

    #[test]
    fn top_k() {
        let s = vec![vec![0.1, 0.5, 0.4], vec![0.9, 0.05, 0.05]];
        assert_eq!(top_k_accuracy(&s, &[2, 0], 1), 0.5);
        assert_eq!(top_k_accuracy(&s, &[2, 0], 2), 1.0);
    }

    #[test]
    fn eigen_of_known_matrix() {
        let m = [2.0, 1.0, 1.0, 2.0];
        let (mut w, _) = symmetric_eigen(&m, 2);
        w.sort_by(f64::total_cmp);
        assert!((w[0] - 1.0).abs() < 1e-9 && (w[1] - 3.0).abs() < 1e-9);
    }

    #[test]
    fn frechet_zero_for_same_set_and_grows_with_shift() {
        let mut rng = crate::train::batch::Rng(1);
        let a: Vec<Vec<f32>> = (0..500)
            .map(|_| (0..6).map(|_| rng.normal()).collect())
            .collect();
        assert!(frechet_distance(&a, &a) < 1e-6);
        let b: Vec<Vec<f32>> = a
            .iter()
            .map(|r| r.iter().map(|v| v + 1.0).collect())
            .collect();
        // A pure shift by 1 in 6 dimensions: distance = 6.
        assert!((frechet_distance(&a, &b) - 6.0).abs() < 1e-6);
        let c: Vec<Vec<f32>> = a
            .iter()
            .map(|r| r.iter().map(|v| v * 2.0).collect())
            .collect();
        // Scaling unit variance by 2: tr(I + 4I − 2·2I) = 6 (up to sampling).
        assert!((frechet_distance(&a, &c) - 6.0 * (1.0f64)).abs() < 1.0);
    }

    #[test]
    fn switch_measures_delay_and_leak() {
        let w = vec![
            (80, 0.9, 0.1),
            (96, 0.6, 0.4),
            (104, 0.4, 0.6),
            (120, 0.1, 0.9),
        ];
        let m = switch_measures(&w, 100, (0.8, 0.2), (0.1, 0.9));
        assert_eq!(m.delay, Some(4.0));
        assert!((m.leak - 0.15).abs() < 1e-6);
        let never = switch_measures(&w[..2], 100, (0.8, 0.2), (0.1, 0.9));
        assert_eq!(never.delay, None);
    }

    #[test]
    fn ci95() {
        let (m, h) = mean_ci95(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (h - 4.303 * (1.0f64 / 3.0).sqrt()).abs() < 1e-9);
    }
}
