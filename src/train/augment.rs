//! Manner augmentation: new manners made label-free from any clip of the model skeleton, by transforms
//! of its joint rotations that forward kinematics keeps a valid motion. Twelve real manners are few
//! points for a style space; a transform sampled fresh per batch gives a continuum.
//!
//! A [`Manner`] is, per body part, a posture offset (every joint of the part turned further along the
//! axis it swings about in this clip, so the pose stays in the plane the joint really moves in), a swing amplitude (each joint's rotation scaled about its mean over the clip), a left/right
//! asymmetry of that amplitude, and a tempo (a time warp; the root travels the same path faster or
//! slower). After the transform the root is lowered or raised so that the lowest foot point over the
//! clip stays where it was, so the feet stay on the ground; foot contacts come from the positions when
//! the clip is encoded, so they are recomputed too. The caption does not change: the action is the same.
//!
//! Magnitudes come in two disjoint ranges ([`Range`]): training draws from the inner one, evaluation
//! of how well a model recovers a transform it never trained on from the outer one.
//!
//! Offsets about arbitrary axes would turn joints in ways the data never does (a knee sideways, a
//! twist the capture never has): the features of those rotations sit tens of standard deviations
//! outside the data. A joint whose swing over the clip is under 2° gets no offset.

use crate::io::retarget::resample;
use crate::motion::foot_lock::lowest_foot;
use crate::motion::rig::{self, BodyPart, PerPart};
use crate::motion::Motion;
use glam::{Quat, Vec3};

use super::batch::{Rng, Window};
use crate::motion::features::{self, Features, FEATURE_DIM};

/// Which magnitudes a sampled manner takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Range {
    /// Posture offsets up to 12°, amplitudes 0.7–1.4, tempo 0.85–1.2, asymmetry up to 0.15.
    Train,
    /// Beyond those: offsets 15–22°, amplitudes 0.5–0.6 or 1.6–1.8, tempo 0.7–0.8 or 1.3–1.4,
    /// asymmetry 0.2–0.3. No training batch draws from it.
    HeldOut,
}

/// One made manner.
#[derive(Clone, Debug, PartialEq)]
pub struct Manner {
    /// Signed angle (radians) every joint of the part turns further along its own swing axis.
    pub posture: PerPart<f32>,
    /// Scale of each joint's swing about its mean rotation over the clip (1 = as captured).
    pub amplitude: PerPart<f32>,
    /// The left side's amplitude is multiplied by `1 + asymmetry`, the right side's by `1 − asymmetry`.
    pub asymmetry: f32,
    /// Playback speed of the action (1 = as captured; 1.2 = 20 % faster, fewer frames).
    pub tempo: f32,
}

impl Default for Manner {
    /// The identity: the clip as captured.
    fn default() -> Self {
        Manner {
            posture: PerPart::from_fn(|_| 0.0),
            amplitude: PerPart::from_fn(|_| 1.0),
            asymmetry: 0.0,
            tempo: 1.0,
        }
    }
}

fn uniform(rng: &mut Rng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.uniform()
}

/// Uniform in `lo..hi` or in `−hi..−lo`.
fn either_side(rng: &mut Rng, lo: f32, hi: f32) -> f32 {
    let v = uniform(rng, lo, hi);
    if rng.uniform() < 0.5 {
        -v
    } else {
        v
    }
}

impl Manner {
    /// A manner drawn from `range`. Each part gets its own offset and amplitude; the root part's
    /// posture stays (turning the whole body would change the path, not the manner).
    pub fn sample(rng: &mut Rng, range: Range) -> Manner {
        let deg = std::f32::consts::PI / 180.0;
        let angle = |rng: &mut Rng| match range {
            Range::Train => uniform(rng, -12.0, 12.0) * deg,
            Range::HeldOut => either_side(rng, 15.0, 22.0) * deg,
        };
        let posture = PerPart::from_fn(|p| if p == BodyPart::Root { 0.0 } else { angle(rng) });
        let amplitude = PerPart::from_fn(|_| match range {
            Range::Train => uniform(rng, 0.7, 1.4),
            Range::HeldOut if rng.uniform() < 0.5 => uniform(rng, 0.5, 0.6),
            Range::HeldOut => uniform(rng, 1.6, 1.8),
        });
        let (asymmetry, tempo) = match range {
            Range::Train => (uniform(rng, -0.15, 0.15), uniform(rng, 0.85, 1.2)),
            Range::HeldOut => (
                either_side(rng, 0.2, 0.3),
                if rng.uniform() < 0.5 {
                    uniform(rng, 0.7, 0.8)
                } else {
                    uniform(rng, 1.3, 1.4)
                },
            ),
        };
        Manner {
            posture,
            amplitude,
            asymmetry,
            tempo,
        }
    }

    /// The clip in this manner (model skeleton). Same fps; `tempo` changes the frame count.
    pub fn apply(&self, m: &Motion) -> Motion {
        let mut out = m.clone();
        let n = out.num_frames();
        let nj = out.num_joints();
        if n == 0 {
            return out;
        }
        let ground = lowest_foot(&out);
        for j in 1..nj {
            let part = BodyPart::of_joint(j);
            let side = match part {
                BodyPart::LeftArm => 1.0,
                BodyPart::RightArm => -1.0,
                BodyPart::Legs if j < rig::UPPER_LEG_R => 1.0,
                BodyPart::Legs => -1.0,
                _ => 0.0,
            };
            let amp = self.amplitude[part] * (1.0 + side * self.asymmetry);
            let mean = mean_rotation((0..n).map(|f| m.rotations(f)[j]));
            let offset = swing_axis(mean, (0..n).map(|f| m.rotations(f)[j]))
                .map_or(Quat::IDENTITY, |axis| {
                    Quat::from_axis_angle(axis, self.posture[part])
                });
            for f in 0..n {
                let q = out.rotations(f)[j];
                let swing = mean.inverse() * q;
                let scaled = Quat::IDENTITY.slerp(swing, amp);
                out.rotations_mut(f)[j] = (mean * scaled * offset).normalize();
            }
        }
        let lift = ground - lowest_foot(&out);
        for f in 0..n {
            out.translations_mut(f)[rig::HIPS].y += lift;
        }
        if (self.tempo - 1.0).abs() > 1e-4 {
            let fps = out.fps;
            out.fps = fps * self.tempo;
            out = resample(&out, fps);
        }
        out
    }
}

/// `ws` with each window, with probability `p`, put in a fresh training-range manner (see
/// [`augment_windows_with_manners`]).
pub fn augment_windows(
    ws: &[Window],
    mean: &[f32],
    std: &[f32],
    p: f32,
    rng: &mut Rng,
) -> anyhow::Result<Vec<Window>> {
    Ok(augment_windows_with_manners(ws, mean, std, p, rng)?.0)
}

/// `ws` with each window, with probability `p`, put in a fresh training-range manner, and the manner
/// each took (`None`: as captured), so a reference can be put in the same one. Labels and captions
/// stay (the action is the same).
pub fn augment_windows_with_manners(
    ws: &[Window],
    mean: &[f32],
    std: &[f32],
    p: f32,
    rng: &mut Rng,
) -> anyhow::Result<(Vec<Window>, Vec<Option<Manner>>)> {
    let mut out = Vec::with_capacity(ws.len());
    let mut manners = Vec::with_capacity(ws.len());
    for w in ws {
        if rng.uniform() >= p {
            out.push(w.clone());
            manners.push(None);
            continue;
        }
        let manner = Manner::sample(rng, Range::Train);
        let x = manner.apply_normalized(&w.x, w.frames, mean, std)?;
        out.push(Window { x, ..w.clone() });
        manners.push(Some(manner));
    }
    Ok((out, manners))
}

impl Manner {
    /// Normalized features `x` (`frames × FEATURE_DIM`, normalized by `mean` and `std`) in this
    /// manner: decoded to motion, transformed, encoded back and looped or cut to `frames`.
    pub fn apply_normalized(
        &self,
        x: &[f32],
        frames: usize,
        mean: &[f32],
        std: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        let raw: Vec<f32> = x
            .iter()
            .enumerate()
            .map(|(i, v)| v * std[i % FEATURE_DIM] + mean[i % FEATURE_DIM])
            .collect();
        let f = Features { data: raw, frames };
        let m = features::decode(&f, crate::motion::FPS as f32, Default::default())?;
        let made = features::encode(&self.apply(&m))?;
        let n = made.frames.max(1);
        Ok((0..frames)
            .flat_map(|t| {
                let row = &made.data[(t % n) * FEATURE_DIM..(t % n + 1) * FEATURE_DIM];
                row.iter()
                    .enumerate()
                    .map(|(c, v)| (v - mean[c]) / std[c])
                    .collect::<Vec<_>>()
            })
            .collect())
    }
}

/// The axis (in the mean's frame) of the largest swing away from `mean`, when it exceeds 2°.
fn swing_axis(mean: Quat, qs: impl Iterator<Item = Quat>) -> Option<Vec3> {
    let (axis, angle) = qs
        .map(|q| (mean.inverse() * q).to_axis_angle())
        .map(|(a, ang)| {
            let ang = if ang > std::f32::consts::PI {
                std::f32::consts::TAU - ang
            } else {
                ang
            };
            (a, ang)
        })
        .fold(
            (Vec3::X, 0.0f32),
            |best, c| if c.1 > best.1 { c } else { best },
        );
    (angle > 2f32.to_radians()).then(|| axis.normalize())
}

/// The mean of unit quaternions (sign-aligned to the first, then normalized): close to the Karcher
/// mean for the small spreads of one joint over a clip.
fn mean_rotation(qs: impl Iterator<Item = Quat>) -> Quat {
    let mut first: Option<Quat> = None;
    let mut sum = glam::Vec4::ZERO;
    for q in qs {
        let r = *first.get_or_insert(q);
        let v = glam::Vec4::from(q);
        sum += if r.dot(q) < 0.0 { -v } else { v };
    }
    let s = Quat::from_vec4(sum);
    if s.length_squared() > 1e-12 {
        s.normalize()
    } else {
        Quat::IDENTITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-second walk-like clip: legs and arms swing at 1 Hz, the root moves forward.
    fn walk() -> Motion {
        let mut m = Motion::rest(rig::skeleton(), 30.0, 60);
        for f in 0..60 {
            let ph = f as f32 / 30.0 * std::f32::consts::TAU;
            let r = m.rotations_mut(f);
            r[rig::UPPER_LEG_L] = Quat::from_rotation_z(0.4 * ph.sin());
            r[rig::UPPER_LEG_R] = Quat::from_rotation_z(-0.4 * ph.sin());
            r[6] = Quat::from_rotation_z(0.3 * ph.sin());
            r[10] = Quat::from_rotation_z(-0.3 * ph.sin());
            m.translations_mut(f)[rig::HIPS] = Vec3::new(0.0, 90.0, f as f32 * 4.0);
        }
        m
    }

    fn swing(m: &Motion, j: usize) -> f32 {
        let angles: Vec<f32> = (0..m.num_frames())
            .map(|f| m.rotations(f)[j].to_scaled_axis().z)
            .collect();
        let max = angles.iter().copied().fold(f32::MIN, f32::max);
        let min = angles.iter().copied().fold(f32::MAX, f32::min);
        max - min
    }

    #[test]
    fn the_default_manner_is_the_clip() {
        let m = walk();
        let out = Manner::default().apply(&m);
        assert_eq!(out.num_frames(), m.num_frames());
        for (a, b) in out.rotations.iter().zip(&m.rotations) {
            assert!(a.dot(*b).abs() > 1.0 - 1e-5);
        }
        assert!((lowest_foot(&out) - lowest_foot(&m)).abs() < 1e-3);
    }

    #[test]
    fn amplitude_asymmetry_and_tempo_do_what_they_say() {
        let m = walk();
        let mut manner = Manner::default();
        manner.amplitude[BodyPart::Legs] = 1.5;
        manner.asymmetry = 0.2;
        let out = manner.apply(&m);
        let (l, r) = (swing(&out, rig::UPPER_LEG_L), swing(&out, rig::UPPER_LEG_R));
        let base = swing(&m, rig::UPPER_LEG_L);
        assert!((l / base - 1.5 * 1.2).abs() < 0.05, "left {l} / {base}");
        assert!((r / base - 1.5 * 0.8).abs() < 0.05, "right {r} / {base}");
        // Arms untouched apart from the asymmetry of their amplitude 1.
        assert!((swing(&out, 6) / swing(&m, 6) - 1.2).abs() < 0.05);

        let fast = Manner {
            tempo: 1.5,
            ..Manner::default()
        }
        .apply(&m);
        assert_eq!(fast.num_frames(), 40);
        assert_eq!(fast.fps, 30.0);
        // The same path, in two thirds of the time.
        let end = |x: &Motion| x.root_position(x.num_frames() - 1).z;
        assert!((end(&fast) - end(&m)).abs() < 4.0 * 1.5 + 1e-3);
    }

    #[test]
    fn posture_offsets_move_the_pose_and_keep_the_feet_on_the_ground() {
        let m = walk();
        let mut manner = Manner::default();
        manner.posture[BodyPart::Legs] = 0.3;
        manner.posture[BodyPart::LeftArm] = -0.3;
        let out = manner.apply(&m);
        assert!((lowest_foot(&out) - lowest_foot(&m)).abs() < 1e-3);
        // The left arm's offset moves the hand relative to the hips (the forearm and hand, ~46 cm,
        // turned 0.3 rad further along the elbow's swing).
        let hand = |x: &Motion| {
            let p = x.world_positions();
            p[rig::HAND_L] - p[rig::HIPS]
        };
        let moved = (hand(&out) - hand(&m)).length();
        assert!(moved > 5.0, "hand moved {moved} cm");
        // The spine does not swing in this clip, so it gets no offset.
        assert_eq!(out.rotations(0)[2], m.rotations(0)[2]);
    }

    #[test]
    fn sampled_manners_stay_in_their_ranges_and_the_ranges_are_disjoint() {
        let mut rng = Rng(5);
        for _ in 0..200 {
            let t = Manner::sample(&mut rng, Range::Train);
            let h = Manner::sample(&mut rng, Range::HeldOut);
            assert!((0.85..1.2).contains(&t.tempo) && t.asymmetry.abs() <= 0.15);
            assert!(!(0.8..1.3).contains(&h.tempo) && h.asymmetry.abs() >= 0.2);
            for p in BodyPart::ALL {
                assert!(t.posture[p].abs() <= 12f32.to_radians() + 1e-6);
                assert!((0.7..1.4).contains(&t.amplitude[p]));
                assert!(!(0.6..1.6).contains(&h.amplitude[p]));
                if p != BodyPart::Root {
                    assert!(h.posture[p].abs() >= 15f32.to_radians() - 1e-6);
                }
            }
            assert_eq!(t.posture[BodyPart::Root], 0.0);
        }
    }

    #[test]
    fn windows_keep_their_length_and_labels_and_change_only_when_drawn() {
        let f = features::encode(&walk()).unwrap();
        let w = Window {
            x: f.data.clone(),
            frames: f.frames,
            content: vec![3; f.frames],
            style: vec![1; f.frames],
            caption: vec![7; f.frames],
            clip: vec![0; f.frames],
        };
        let (mean, std) = (vec![0.0; FEATURE_DIM], vec![1.0; FEATURE_DIM]);
        let mut rng = Rng(2);
        let same = augment_windows(std::slice::from_ref(&w), &mean, &std, 0.0, &mut rng).unwrap();
        assert_eq!(same[0].x, w.x);
        let made = augment_windows(&[w.clone(), w.clone()], &mean, &std, 1.0, &mut rng).unwrap();
        for m in &made {
            assert_eq!((m.frames, m.x.len()), (w.frames, w.x.len()));
            assert_eq!((&m.content, &m.caption), (&w.content, &w.caption));
            assert!(m.x.iter().all(|v| v.is_finite()));
            assert_ne!(m.x, w.x);
        }
        assert_ne!(made[0].x, made[1].x, "each window draws its own manner");
    }
}
