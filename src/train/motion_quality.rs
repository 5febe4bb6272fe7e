//! How a motion moves, from joint positions after forward kinematics (not from any network): jerk, the
//! share of joint-speed power at high frequency, gait periodicity and the raw foot slide. They see what
//! a user sees first in the viewport: frame-to-frame shake, feet that flicker or skate, a walk without a
//! steady step.

use crate::motion::features::{CONTACT_MAX_HEIGHT_ANKLE, CONTACT_MAX_HEIGHT_TOE};
use crate::motion::{rig, Motion};
use glam::Vec3;

/// Frequency above which joint speed counts as jitter (Hz): a step cycle is 1–2 Hz, its first few
/// harmonics stay under 6 Hz.
pub const HIGH_FREQUENCY_HZ: f32 = 6.0;
/// Lags of the toe-height autocorrelation searched for the step period (seconds).
pub const GAIT_LAGS_S: (f32, f32) = (0.3, 2.0);
/// A planted foot slides when its toe moves more than this (cm per frame at 30 fps) horizontally.
pub const SLIDE_SPEED: f32 = 1.0;

/// The measures of one motion. `periodicity` is `None` when the clip is too short for the longest lag.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MotionQuality {
    /// Median over joints of the mean ‖third difference of world position‖ (cm per frame³).
    pub jerk: f32,
    /// Share of the joints' speed power spectrum above [`HIGH_FREQUENCY_HZ`] (mean removed).
    pub high_frequency: f32,
    /// Peak of the toe heights' autocorrelation (Pearson, the clip against itself shifted) at lags in
    /// [`GAIT_LAGS_S`], mean of both feet.
    pub periodicity: Option<f32>,
    /// Share of flat-foot frames (toe and ankle within contact height) whose toe slides faster than
    /// [`SLIDE_SPEED`].
    pub slide: Option<f32>,
}

/// All four measures of `m`.
pub fn measure(m: &Motion) -> MotionQuality {
    let p = m.world_positions();
    let nj = m.num_joints();
    let n = m.num_frames();
    let fps = m.fps;
    MotionQuality {
        jerk: jerk(&p, n, nj),
        high_frequency: high_frequency_share(&p, n, nj, fps),
        periodicity: gait_periodicity(&p, n, nj, fps),
        slide: slide_share(&p, n, nj),
    }
}

fn joint(p: &[Vec3], nj: usize, f: usize, j: usize) -> Vec3 {
    p[f * nj + j]
}

fn jerk(p: &[Vec3], n: usize, nj: usize) -> f32 {
    if n < 4 {
        return 0.0;
    }
    let mut per_joint: Vec<f32> = (0..nj)
        .map(|j| {
            let s: f32 = (0..n - 3)
                .map(|f| {
                    let q = |k| joint(p, nj, f + k, j);
                    (q(3) - 3.0 * q(2) + 3.0 * q(1) - q(0)).length()
                })
                .sum();
            s / (n - 3) as f32
        })
        .collect();
    per_joint.sort_by(f32::total_cmp);
    median(&per_joint)
}

fn median(sorted: &[f32]) -> f32 {
    let k = sorted.len();
    if k == 0 {
        0.0
    } else if k % 2 == 1 {
        sorted[k / 2]
    } else {
        0.5 * (sorted[k / 2 - 1] + sorted[k / 2])
    }
}

/// Power spectrum of a real signal at bins 1..=n/2 (plain DFT: clips are a few hundred frames).
fn power_spectrum(x: &[f32]) -> Vec<f64> {
    let n = x.len();
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    (1..=n / 2)
        .map(|k| {
            let (mut re, mut im) = (0f64, 0f64);
            let w = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
            for (t, &v) in x.iter().enumerate() {
                let a = w * t as f64;
                re += (v as f64 - mean) * a.cos();
                im += (v as f64 - mean) * a.sin();
            }
            re * re + im * im
        })
        .collect()
}

fn high_frequency_share(p: &[Vec3], n: usize, nj: usize, fps: f32) -> f32 {
    if n < 8 {
        return 0.0;
    }
    let m = n - 1;
    let (mut high, mut all) = (0f64, 0f64);
    for j in 0..nj {
        let speed: Vec<f32> = (0..m)
            .map(|f| (joint(p, nj, f + 1, j) - joint(p, nj, f, j)).length() * fps)
            .collect();
        for (i, pw) in power_spectrum(&speed).into_iter().enumerate() {
            let hz = (i + 1) as f32 * fps / m as f32;
            all += pw;
            if hz > HIGH_FREQUENCY_HZ {
                high += pw;
            }
        }
    }
    if all > 0.0 {
        (high / all) as f32
    } else {
        0.0
    }
}

fn gait_periodicity(p: &[Vec3], n: usize, nj: usize, fps: f32) -> Option<f32> {
    let lo = (GAIT_LAGS_S.0 * fps).round() as usize;
    let hi = (GAIT_LAGS_S.1 * fps).round() as usize;
    if n < hi + 8 {
        return None;
    }
    let mut sum = 0f32;
    for toe in [rig::TOES_L, rig::TOES_R] {
        let h: Vec<f64> = (0..n).map(|f| joint(p, nj, f, toe).y as f64).collect();
        // Pearson correlation of the signal with itself `lag` frames later (at most 1).
        let corr = |lag: usize| {
            let (a, b) = (&h[..n - lag], &h[lag..]);
            let m = a.len() as f64;
            let (ma, mb) = (a.iter().sum::<f64>() / m, b.iter().sum::<f64>() / m);
            let (mut sab, mut saa, mut sbb) = (0f64, 0f64, 0f64);
            for (x, y) in a.iter().zip(b) {
                sab += (x - ma) * (y - mb);
                saa += (x - ma) * (x - ma);
                sbb += (y - mb) * (y - mb);
            }
            if saa < 1e-9 || sbb < 1e-9 {
                0.0
            } else {
                sab / (saa * sbb).sqrt()
            }
        };
        let best = (lo..=hi).map(corr).fold(f64::MIN, f64::max);
        sum += best as f32;
    }
    Some(sum / 2.0)
}

fn slide_share(p: &[Vec3], n: usize, nj: usize) -> Option<f32> {
    if n < 2 {
        return None;
    }
    let (mut flat, mut sliding) = (0usize, 0usize);
    for f in 0..n - 1 {
        for (ankle, toe) in [(rig::FOOT_L, rig::TOES_L), (rig::FOOT_R, rig::TOES_R)] {
            let (t0, t1) = (joint(p, nj, f, toe), joint(p, nj, f + 1, toe));
            let a = joint(p, nj, f, ankle);
            if t0.y < CONTACT_MAX_HEIGHT_TOE && a.y < CONTACT_MAX_HEIGHT_ANKLE {
                flat += 1;
                let horizontal = ((t1.x - t0.x).powi(2) + (t1.z - t0.z).powi(2)).sqrt();
                sliding += (horizontal > SLIDE_SPEED) as usize;
            }
        }
    }
    (flat > 0).then(|| sliding as f32 / flat as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A walk-like motion: hips travel at a steady speed, each toe lifts in a 1 s cycle, half a cycle
    /// apart, and stays put on the ground between lifts.
    fn stepping(frames: usize) -> Motion {
        let sk = rig::skeleton();
        let mut m = Motion::rest(sk, 30.0, frames);
        for f in 0..frames {
            let ph = f as f32 / 30.0 * std::f32::consts::TAU;
            m.translations_mut(f)[rig::HIPS] = Vec3::new(0.0, 90.0, 2.0 * f as f32);
            let r = m.rotations_mut(f);
            r[rig::UPPER_LEG_L] = glam::Quat::from_rotation_z(0.3 * ph.sin());
            r[rig::UPPER_LEG_R] = glam::Quat::from_rotation_z(-0.3 * ph.sin());
        }
        m
    }

    #[test]
    fn jitter_raises_jerk_and_high_frequency_power() {
        let smooth = stepping(120);
        let mut shaky = smooth.clone();
        for f in 0..120 {
            let s = if f % 2 == 0 { 1.0 } else { -1.0 };
            shaky.translations_mut(f)[rig::HIPS].z += s;
        }
        let (a, b) = (measure(&smooth), measure(&shaky));
        // ±1 cm alternating along the travel: third difference 8 cm per frame³ at every joint, and
        // the speed alternates between 0 and 4 cm per frame.
        assert!(a.jerk < 0.5, "{a:?}");
        assert!((b.jerk - 8.0).abs() < 0.6, "{b:?}");
        assert!(a.high_frequency < 0.05, "{a:?}");
        assert!(b.high_frequency > 0.5, "{b:?}");
    }

    #[test]
    fn a_steady_cycle_is_periodic_and_noise_is_not() {
        let m = stepping(200);
        let q = measure(&m);
        assert!(q.periodicity.unwrap() > 0.9, "{q:?}");
        let mut noisy = m.clone();
        let mut s = 1u32;
        for f in 0..200 {
            for j in [rig::UPPER_LEG_L, rig::UPPER_LEG_R] {
                s = s.wrapping_mul(1664525).wrapping_add(1013904223);
                let a = (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
                noisy.rotations_mut(f)[j] = glam::Quat::from_rotation_z(a);
            }
        }
        let r = measure(&noisy);
        assert!(r.periodicity.unwrap() < 0.5, "{r:?}");
        assert!(measure(&stepping(40)).periodicity.is_none());
    }
}
