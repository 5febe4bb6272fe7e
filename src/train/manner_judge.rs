//! Manner retrieval: judges of style that know no labels and share nothing with the model's networks,
//! so it can score manners no classifier was trained on. A motion's descriptor is plain statistics of its
//! joint positions in the character's own frame (posture means and spreads per joint), its joint speeds,
//! its travel and turning speed, and its cadence. A generated clip has taken on its reference's manner
//! when its descriptor is nearer its own reference than the other references. A second descriptor,
//! [`movement_descriptor`], reads only how the joints move together.

use crate::motion::features::facing_yaw;
use crate::motion::{rig, Motion};
use glam::{Quat, Vec3};

/// Dimensions of [`descriptor`]: 21 joints × (3 means + 3 spreads + 1 speed), root speed, turn rate,
/// cadence.
pub const DESCRIPTOR_DIM: usize = rig::NUM_JOINTS * 7 + 3;

/// Smallest per-dimension spread used to standardize descriptors (their units are cm, cm per frame,
/// degrees per frame and strides per second).
const SPREAD_FLOOR: f32 = 0.1;
/// The same for [`movement_descriptor`], whose entries are correlations and power shares.
const MOVEMENT_SPREAD_FLOOR: f32 = 0.02;

/// The descriptor of a model-skeleton motion (30 fps).
pub fn descriptor(m: &Motion) -> Vec<f32> {
    let n = m.num_frames().max(1);
    let nj = m.num_joints();
    let p = m.world_positions();
    let mut local = Vec::with_capacity(n * nj);
    let mut yaw = Vec::with_capacity(n);
    let mut last = 0.0;
    for f in 0..m.num_frames() {
        let pose = m.world_pose(f);
        last = facing_yaw(pose.rotations[rig::HIPS], last);
        yaw.push(last);
        let h = pose.positions[rig::HIPS];
        let root = Vec3::new(h.x, 0.0, h.z);
        let inv = Quat::from_rotation_y(last).inverse();
        local.extend(pose.positions.iter().map(|&q| inv * (q - root)));
    }
    let frames = local.len() / nj.max(1);
    let mut out = Vec::with_capacity(DESCRIPTOR_DIM);
    for j in 0..nj {
        let mean = (0..frames).map(|f| local[f * nj + j]).sum::<Vec3>() / frames.max(1) as f32;
        let var = (0..frames)
            .map(|f| (local[f * nj + j] - mean).powf(2.0))
            .sum::<Vec3>()
            / frames.max(1) as f32;
        out.extend(mean.to_array());
        out.extend(var.to_array().map(f32::sqrt));
    }
    let steps = frames.saturating_sub(1).max(1) as f32;
    for j in 0..nj {
        let speed: f32 = (1..frames)
            .map(|f| (p[f * nj + j] - p[(f - 1) * nj + j]).length())
            .sum();
        out.push(speed / steps);
    }
    let hips = |f: usize| p[f * nj + rig::HIPS] * Vec3::new(1.0, 0.0, 1.0);
    out.push(
        (1..frames)
            .map(|f| (hips(f) - hips(f - 1)).length())
            .sum::<f32>()
            / steps,
    );
    let turn: f32 = (1..frames)
        .map(|f| {
            let d = (yaw[f] - yaw[f - 1] + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU)
                - std::f32::consts::PI;
            d.abs().to_degrees()
        })
        .sum();
    out.push(turn / steps);
    out.push(cadence(&local, frames, nj));
    debug_assert_eq!(out.len(), DESCRIPTOR_DIM);
    out
}

/// Strides per second: the lag (8–60 frames) of the strongest autocorrelation of the difference of the
/// two toes' heights; 0 when nothing repeats.
fn cadence(local: &[Vec3], frames: usize, nj: usize) -> f32 {
    let s: Vec<f32> = (0..frames)
        .map(|f| local[f * nj + rig::TOES_L].y - local[f * nj + rig::TOES_R].y)
        .collect();
    let mean = s.iter().sum::<f32>() / frames.max(1) as f32;
    let s: Vec<f32> = s.iter().map(|v| v - mean).collect();
    let energy: f32 = s.iter().map(|v| v * v).sum();
    if energy < 1e-3 {
        return 0.0;
    }
    let mut best = (0.0f32, 0usize);
    for lag in 8..=60.min(frames.saturating_sub(1)) {
        let r: f32 = (lag..frames).map(|f| s[f] * s[f - lag]).sum::<f32>() / energy;
        if r > best.0 {
            best = (r, lag);
        }
    }
    if best.1 == 0 || best.0 < 0.2 {
        0.0
    } else {
        crate::motion::FPS as f32 / best.1 as f32
    }
}

/// Dimensions of [`movement_descriptor`]: correlations among 6 speed signals (15), the hips' bounce
/// power in 6 bands, and 6 correlations of the hands' and feet's forward swing.
pub const MOVEMENT_DIM: usize = 15 + BOUNCE_BANDS.len() + SWING_PAIRS.len();

/// Bands (Hz) of the hips' vertical bounce power, each as a share of the power from 0.5 to 6 Hz.
const BOUNCE_BANDS: [(f32, f32); 6] = [
    (0.5, 1.0),
    (1.0, 1.5),
    (1.5, 2.0),
    (2.0, 3.0),
    (3.0, 4.0),
    (4.0, 6.0),
];

/// Joint pairs whose forward (character-frame) swings are correlated: arm against arm, arm against
/// the opposite and the same leg, leg against leg.
const SWING_PAIRS: [(usize, usize); 6] = [
    (rig::HAND_L, rig::HAND_R),
    (rig::HAND_L, rig::TOES_R),
    (rig::HAND_R, rig::TOES_L),
    (rig::HAND_L, rig::TOES_L),
    (rig::HAND_R, rig::TOES_R),
    (rig::TOES_L, rig::TOES_R),
];

fn correlation(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    if n < 2 {
        return 0.0;
    }
    let (ma, mb) = (
        a[..n].iter().sum::<f32>() / n as f32,
        b[..n].iter().sum::<f32>() / n as f32,
    );
    let (mut sab, mut saa, mut sbb) = (0f32, 0f32, 0f32);
    for k in 0..n {
        let (x, y) = (a[k] - ma, b[k] - mb);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    if saa < 1e-9 || sbb < 1e-9 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// How the joints move together, not where they are: a judge that posture statistics (the manner
/// term's and [`descriptor`]'s) cannot satisfy by construction. The correlations among the five body
/// parts' speeds and the hips' vertical speed (in the character's frame), the spectrum of the hips'
/// bounce, and the correlations of the hands' and feet's forward swings. Every entry is scale-free
/// (a correlation or a power share), so a stooped or a small-stepping copy of a walk reads the same.
pub fn movement_descriptor(m: &Motion) -> Vec<f32> {
    let n = m.num_frames();
    let nj = m.num_joints();
    let mut local = Vec::with_capacity(n * nj);
    let mut last = 0.0;
    for f in 0..n {
        let pose = m.world_pose(f);
        last = facing_yaw(pose.rotations[rig::HIPS], last);
        let h = pose.positions[rig::HIPS];
        let inv = Quat::from_rotation_y(last).inverse();
        local.extend(
            pose.positions
                .iter()
                .map(|&q| inv * (q - Vec3::new(h.x, 0.0, h.z))),
        );
    }
    let at = |f: usize, j: usize| local[f * nj + j];
    let steps = n.saturating_sub(1);
    let mut signals: Vec<Vec<f32>> = rig::BodyPart::ALL
        .iter()
        .map(|part| {
            (0..steps)
                .map(|f| {
                    let js = part.joints();
                    js.iter()
                        .map(|&j| (at(f + 1, j) - at(f, j)).length())
                        .sum::<f32>()
                        / js.len().max(1) as f32
                })
                .collect()
        })
        .collect();
    signals.push(
        (0..steps)
            .map(|f| at(f + 1, rig::HIPS).y - at(f, rig::HIPS).y)
            .collect(),
    );
    let mut out = Vec::with_capacity(MOVEMENT_DIM);
    for a in 0..signals.len() {
        for b in a + 1..signals.len() {
            out.push(correlation(&signals[a], &signals[b]));
        }
    }
    let bounce: Vec<f32> = (0..n).map(|f| at(f, rig::HIPS).y).collect();
    out.extend(band_shares(&bounce, crate::motion::FPS as f32));
    for (a, b) in SWING_PAIRS {
        let za: Vec<f32> = (0..n).map(|f| at(f, a).z).collect();
        let zb: Vec<f32> = (0..n).map(|f| at(f, b).z).collect();
        out.push(correlation(&za, &zb));
    }
    debug_assert_eq!(out.len(), MOVEMENT_DIM);
    out
}

/// Shares of a signal's power (mean removed, plain DFT) in [`BOUNCE_BANDS`].
fn band_shares(x: &[f32], fps: f32) -> [f32; 6] {
    let n = x.len();
    let mut out = [0f32; 6];
    if n < 8 {
        return out;
    }
    let mean = x.iter().sum::<f32>() / n as f32;
    let mut total = 0f64;
    for k in 1..=n / 2 {
        let hz = k as f32 * fps / n as f32;
        if !(0.5..6.0).contains(&hz) {
            continue;
        }
        let w = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (mut re, mut im) = (0f64, 0f64);
        for (t, &v) in x.iter().enumerate() {
            re += (v - mean) as f64 * (w * t as f64).cos();
            im += (v - mean) as f64 * (w * t as f64).sin();
        }
        let p = re * re + im * im;
        total += p;
        if let Some(b) = BOUNCE_BANDS
            .iter()
            .position(|(lo, hi)| hz >= *lo && hz < *hi)
        {
            out[b] += p as f32;
        }
    }
    if total > 0.0 {
        out.iter_mut().for_each(|v| *v /= total as f32);
    }
    out
}

/// Per-dimension spread of `refs`, floored: descriptors are compared in these units.
pub fn spreads(refs: &[Vec<f32>]) -> Vec<f32> {
    let n = refs.len().max(1) as f32;
    let dim = refs.first().map_or(0, Vec::len);
    (0..dim)
        .map(|k| {
            let mean = refs.iter().map(|r| r[k]).sum::<f32>() / n;
            let var = refs.iter().map(|r| (r[k] - mean).powi(2)).sum::<f32>() / n;
            var.sqrt().max(if dim == DESCRIPTOR_DIM {
                SPREAD_FLOOR
            } else {
                MOVEMENT_SPREAD_FLOOR
            })
        })
        .collect()
}

/// Root-mean-square standardized difference of two descriptors.
pub fn distance(a: &[f32], b: &[f32], spread: &[f32]) -> f32 {
    let s: f32 = a
        .iter()
        .zip(b)
        .zip(spread)
        .map(|((x, y), s)| ((x - y) / s).powi(2))
        .sum();
    (s / a.len().max(1) as f32).sqrt()
}

/// How well each query finds its own reference (`queries[i]` was made from `refs[i]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Retrieval {
    /// Share of queries whose nearest reference is their own.
    pub top1: f32,
    pub top3: f32,
    /// Mean over queries of d(own) / mean d(others): 1 when the reference has no effect.
    pub ratio: f32,
    /// Mean pairwise distance among the queries and among the references.
    pub spread_queries: f32,
    pub spread_refs: f32,
    /// Per query: whether its own reference ranked first.
    pub hits: Vec<bool>,
}

pub fn retrieval(queries: &[Vec<f32>], refs: &[Vec<f32>]) -> Retrieval {
    assert_eq!(queries.len(), refs.len(), "one query per reference");
    let sp = spreads(refs);
    let n = refs.len();
    let (mut top1, mut top3, mut ratio) = (0usize, 0usize, 0f32);
    let mut hits = Vec::with_capacity(n);
    for (i, q) in queries.iter().enumerate() {
        let d: Vec<f32> = refs.iter().map(|r| distance(q, r, &sp)).collect();
        let rank = d.iter().filter(|&&x| x < d[i]).count();
        top1 += (rank == 0) as usize;
        top3 += (rank < 3) as usize;
        hits.push(rank == 0);
        let others: f32 = d
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, x)| x)
            .sum::<f32>()
            / (n - 1).max(1) as f32;
        ratio += d[i] / others.max(1e-6);
    }
    let pairwise = |xs: &[Vec<f32>]| -> f32 {
        let mut s = 0.0;
        let mut k = 0;
        for a in 0..xs.len() {
            for b in a + 1..xs.len() {
                s += distance(&xs[a], &xs[b], &sp);
                k += 1;
            }
        }
        s / k.max(1) as f32
    };
    let nf = n.max(1) as f32;
    Retrieval {
        top1: top1 as f32 / nf,
        top3: top3 as f32 / nf,
        ratio: ratio / nf,
        spread_queries: pairwise(queries),
        spread_refs: pairwise(refs),
        hits,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(stride: f32, stoop: f32, frames: usize) -> Motion {
        let mut m = Motion::rest(rig::skeleton(), 30.0, frames);
        for f in 0..frames {
            let ph = f as f32 * std::f32::consts::TAU / stride;
            m.translations_mut(f)[rig::HIPS] = Vec3::new(0.0, 90.0, 2.0 * f as f32);
            let r = m.rotations_mut(f);
            r[1] = Quat::from_rotation_z(stoop); // Spine
            r[rig::UPPER_LEG_L] = Quat::from_rotation_z(0.4 * ph.sin());
            r[rig::UPPER_LEG_R] = Quat::from_rotation_z(0.4 * ph.sin());
        }
        m
    }

    #[test]
    fn cadence_reads_the_stride() {
        let d = descriptor(&walk(30.0, 0.0, 120));
        assert_eq!(d.len(), DESCRIPTOR_DIM);
        assert!(
            (d[DESCRIPTOR_DIM - 1] - 1.0).abs() < 0.05,
            "{}",
            d[DESCRIPTOR_DIM - 1]
        );
        // Root speed 2 cm per frame, no turning.
        assert!((d[DESCRIPTOR_DIM - 3] - 2.0).abs() < 1e-3);
        assert!(d[DESCRIPTOR_DIM - 2].abs() < 1e-3);
    }

    #[test]
    fn movement_reads_coordination_not_posture() {
        let a = movement_descriptor(&walk(30.0, 0.0, 150));
        assert_eq!(a.len(), MOVEMENT_DIM);
        assert!(a.iter().all(|v| v.is_finite()));
        // A stooped copy moves the same way.
        let b = movement_descriptor(&walk(30.0, 0.4, 150));
        let d: f32 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(d < 0.05, "{d}");
        // Forward swings: the right leg turned with the left, then against it, correlate with
        // opposite signs, fully.
        let swing = |sign: f32| {
            let mut m = walk(30.0, 0.0, 150);
            for f in 0..150 {
                let ph = f as f32 * std::f32::consts::TAU / 30.0;
                let r = m.rotations_mut(f);
                r[rig::UPPER_LEG_L] = Quat::from_rotation_y(0.4 * ph.sin());
                r[rig::UPPER_LEG_R] = Quat::from_rotation_y(sign * 0.4 * ph.sin());
            }
            movement_descriptor(&m)[MOVEMENT_DIM - 1]
        };
        let (with, against) = (swing(1.0), swing(-1.0));
        assert!(
            with.abs() > 0.9 && (with + against).abs() < 1e-3,
            "{with} {against}"
        );
    }

    #[test]
    fn retrieval_finds_own_manner_and_not_chance() {
        let manners = [(30.0, 0.0), (20.0, 0.3), (45.0, -0.3), (60.0, 0.6)];
        let refs: Vec<Vec<f32>> = manners
            .iter()
            .map(|&(s, st)| descriptor(&walk(s, st, 150)))
            .collect();
        // Other takes: slightly different, same manner.
        let same: Vec<Vec<f32>> = manners
            .iter()
            .map(|&(s, st)| descriptor(&walk(s * 1.03, st + 0.02, 120)))
            .collect();
        let r = retrieval(&same, &refs);
        assert_eq!(r.top1, 1.0);
        assert!(r.ratio < 0.7, "{}", r.ratio);
        // One manner for every query: no better than chance, ratio near or above 1 on average.
        let one: Vec<Vec<f32>> = (0..4).map(|_| same[0].clone()).collect();
        let r = retrieval(&one, &refs);
        assert_eq!(r.top1, 0.25);
        assert!(r.spread_queries < 1e-6);
    }
}
