//! Foot-contact cleanup: pins a planted foot where it touched down and bends the leg to reach it
//! (analytic two-bone IK), the post-process animators expect before export. The motion VAE decodes
//! feet that glide a few centimetres per frame while the model says they are planted; real capture
//! almost never does that (DESIGN.md's skating ratio: 0.004 on real clips, 0.4 decoded).
//!
//! A foot becomes planted on a frame when it moves slower than [`FootLockOptions::grounded_max_speed`]
//! and either the model's decoded contact channel says so (with the foot low) or its toe is within
//! [`GROUNDED_TOE_HEIGHT`] of the floor; once planted it stays so until it clearly moves or lifts
//! (hysteresis: [`FootLockOptions::stay_max_speed`], [`FootLockOptions::stay_height_margin`]), and
//! contacts of one or two frames are dropped, so a foot at the threshold is not pinned and released on
//! alternate frames. First the root's path is corrected: on frames where a planted foot is also the
//! slower of the two (a stance foot), the root loses that foot's slide beyond what a rolling foot does
//! in capture, and that per-frame correction is low-passed before it is integrated. Then, while
//! planted, the whole foot (ankle and toe) is shifted horizontally so the toe stays where it stopped,
//! keeping the foot's own world rotation (so it can still roll onto the ball); the hip and knee rotations
//! change to put the ankle there, the knee turning only about its bend axis. The pin takes hold over
//! [`FootLockOptions::ramp_in_frames`] and fades after lift-off over
//! [`FootLockOptions::release_frames`], both along smoothsteps: a foot stopped or released within one
//! frame is a jerk spike. A shift never grows past [`FootLockOptions::max_shift`]: past that the pin
//! is dragged along, so a foot the body has left behind slides rather than stretching the leg.

use super::features::{
    Features, CONTACTS, CONTACT_MAX_HEIGHT_ANKLE, CONTACT_MAX_HEIGHT_TOE, CONTACT_MAX_SPEED,
};
use super::fk::WorldPose;
use super::rig::{self, NUM_JOINTS};
use super::Motion;
use glam::{Quat, Vec2, Vec3};

/// Toe height (cm) under which a foot counts as on the floor whatever the contact channel says. The
/// toe joint is 4.2 cm high on a flat foot in the data set; DESIGN.md's skating measure uses 5 cm.
pub const GROUNDED_TOE_HEIGHT: f32 = 5.0;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootLockOptions {
    /// A decoded contact value above this is a contact (the channel is trained on 0/1 labels).
    pub contact_threshold: f32,
    pub grounded_toe_height: f32,
    /// ... while moving slower than this (cm per frame): a low foot that moves faster is swinging
    /// (shuffling gaits barely lift the toe), not sliding.
    pub grounded_max_speed: f32,
    /// Largest horizontal shift of a pinned foot (cm).
    pub max_shift: f32,
    /// Frames over which the shift fades to zero after lift-off (smoothstep, so the foot leaves the
    /// pin without a kink in its path).
    pub release_frames: usize,
    /// Frames over which a new pin takes hold (smoothstep from the foot's own path to the pin): a foot
    /// stopped dead in one frame is a jerk spike.
    pub ramp_in_frames: usize,
    /// Hysteresis: once planted, a foot stays planted while slower than this (cm per frame) ...
    pub stay_max_speed: f32,
    /// ... and no higher than the contact heights plus this (cm), so a foot hovering at the threshold
    /// is not pinned and released on alternate frames.
    pub stay_height_margin: f32,
    /// Contacts shorter than this (frames) are dropped: a one- or two-frame pin only makes a flicker.
    pub min_contact_frames: usize,
    /// Contact gaps this short (frames) are closed, so one noisy frame does not re-pin the foot.
    pub fill_gaps: usize,
    /// Correct the root trajectory from the planted feet before pinning them.
    pub correct_root: bool,
    /// Standard deviation (frames) of the Gaussian low-pass on the root's per-frame correction: the
    /// correction switches with the stance feet, and unfiltered it shakes the whole body.
    pub root_smoothing: f32,
}

impl Default for FootLockOptions {
    fn default() -> Self {
        FootLockOptions {
            contact_threshold: 0.5,
            grounded_toe_height: GROUNDED_TOE_HEIGHT,
            grounded_max_speed: 6.0,
            max_shift: 25.0,
            release_frames: 8,
            ramp_in_frames: 3,
            stay_max_speed: 8.0,
            stay_height_margin: 3.0,
            min_contact_frames: 3,
            fill_gaps: 2,
            correct_root: true,
            root_smoothing: 2.0,
        }
    }
}

/// What a cleanup did, for logs, tests and callers that keep features in step with the motion.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FootLockReport {
    /// World offset added to the root (hips) on every frame by the trajectory correction.
    pub root_offset: Vec<Vec3>,
    /// Frames × feet that were pinned.
    pub planted: usize,
    /// Frames × feet whose leg was changed (pinned or fading out).
    pub adjusted: usize,
    /// Frames × feet where the pin was dragged because it hit `max_shift`.
    pub dragged: usize,
    /// Mean and largest horizontal shift given to an adjusted foot (cm).
    pub mean_shift: f32,
    pub max_shift: f32,
}

/// The lowest height any ankle or toe reaches over the clip (cm): what a transform of the pose must
/// keep for the feet to stay on the floor.
pub fn lowest_foot(m: &Motion) -> f32 {
    let nj = m.num_joints();
    let p = m.world_positions();
    (0..m.num_frames())
        .flat_map(|f| [rig::FOOT_L, rig::TOES_L, rig::FOOT_R, rig::TOES_R].map(|j| p[f * nj + j].y))
        .fold(f32::INFINITY, f32::min)
}

/// The decoded contact channel of each frame as (left, right) values.
pub fn contact_values(features: &Features) -> Vec<[f32; 2]> {
    (0..features.frames)
        .map(|f| {
            let r = features.row(f);
            [r[CONTACTS], r[CONTACTS + 1]]
        })
        .collect()
}

struct Leg {
    upper: usize,
    lower: usize,
    foot: usize,
    toe: usize,
}

const LEGS: [Leg; 2] = [
    Leg {
        upper: rig::UPPER_LEG_L,
        lower: rig::LOWER_LEG_L,
        foot: rig::FOOT_L,
        toe: rig::TOES_L,
    },
    Leg {
        upper: rig::UPPER_LEG_R,
        lower: rig::LOWER_LEG_R,
        foot: rig::FOOT_R,
        toe: rig::TOES_R,
    },
];

/// The cleanup the app applies: [`lock_feet`] with the decoded contacts of `decoded` (the features the
/// motion was decoded from) and the default options.
pub fn clean_up(motion: &mut Motion, decoded: &Features) -> FootLockReport {
    lock_feet(
        motion,
        &contact_values(decoded),
        &FootLockOptions::default(),
    )
}

/// Pins planted feet of a model-skeleton motion in place. `contacts` holds the decoded contact channel
/// per frame (see [`contact_values`]); pass an empty slice to use toe height alone. Motions on another
/// skeleton are left untouched.
pub fn lock_feet(
    motion: &mut Motion,
    contacts: &[[f32; 2]],
    o: &FootLockOptions,
) -> FootLockReport {
    let mut report = FootLockReport::default();
    let n = motion.num_frames();
    if motion.num_joints() != NUM_JOINTS || n == 0 {
        return report;
    }
    let poses = motion.world_poses();
    let toe_speed = |f: usize, leg: &Leg| {
        let p = poses[f].positions[leg.toe];
        let q = poses[(f + 1).min(n - 1)].positions[leg.toe];
        Vec2::new(q.x - p.x, q.z - p.z).length()
    };
    // Two sets per foot: `planted` (pinned by the IK) and `stance` (followed by the root). A stance foot
    // is also the slower one: a low foot passing the other is swinging, and following it with the root
    // would drag the body backwards (it cut a decoded walk's travel by two thirds).
    let mut planted: Vec<Vec<bool>> = Vec::with_capacity(2);
    let mut stance: Vec<Vec<bool>> = Vec::with_capacity(2);
    for (side, leg) in LEGS.iter().enumerate() {
        let other = &LEGS[1 - side];
        let (mut pin, mut follow) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let mut was_on = false;
        for (f, pose) in poses.iter().enumerate() {
            let by_channel = contacts
                .get(f)
                .is_some_and(|c| c[side] > o.contact_threshold);
            let p = pose.positions[leg.toe];
            let ankle = pose.positions[leg.foot].y;
            let speed = toe_speed(f, leg);
            let low = p.y < CONTACT_MAX_HEIGHT_TOE || ankle < CONTACT_MAX_HEIGHT_ANKLE;
            let enter = speed < o.grounded_max_speed
                && ((by_channel && low) || p.y < o.grounded_toe_height);
            // Hysteresis: a planted foot is released only when it clearly moves or lifts.
            let stay = was_on
                && speed < o.stay_max_speed
                && (p.y < CONTACT_MAX_HEIGHT_TOE + o.stay_height_margin
                    || ankle < CONTACT_MAX_HEIGHT_ANKLE + o.stay_height_margin);
            let on = enter || stay;
            was_on = on;
            let slower = speed < CONTACT_MAX_SPEED || speed <= toe_speed(f, other) + 1.0;
            pin.push(on);
            follow.push(on && slower);
        }
        fill_short_gaps(&mut pin, o.fill_gaps);
        fill_short_gaps(&mut follow, o.fill_gaps);
        drop_short_runs(&mut pin, o.min_contact_frames);
        drop_short_runs(&mut follow, o.min_contact_frames);
        planted.push(pin);
        stance.push(follow);
    }
    report.root_offset = if o.correct_root {
        correct_root(motion, &poses, &stance, o.root_smoothing)
    } else {
        vec![Vec3::ZERO; n]
    };
    let poses = motion.world_poses();
    for (side, leg) in LEGS.iter().enumerate() {
        let planted = &planted[side];
        let toe_xz = |f: usize| {
            let p = poses[f].positions[leg.toe];
            Vec2::new(p.x, p.z)
        };
        let shifts = pin_shifts(planted, toe_xz, o, &mut report);
        for (f, shift) in shifts.into_iter().enumerate() {
            if planted[f] {
                report.planted += 1;
            }
            if shift.length_squared() < 1e-8 {
                continue;
            }
            report.adjusted += 1;
            report.mean_shift += shift.length();
            report.max_shift = report.max_shift.max(shift.length());
            reach(motion, &poses[f], f, leg, Vec3::new(shift.x, 0.0, shift.y));
        }
    }
    if report.adjusted > 0 {
        report.mean_shift /= report.adjusted as f32;
    }
    report
}

/// Moves the root so that feet planted on two consecutive frames do not slide between them (their mean
/// horizontal slide is taken off the root's step), and returns the offset applied on every frame. A
/// decoded root that travels faster or slower than its legs step is most of the skating; fixing it
/// here leaves the leg IK only small residual shifts.
fn correct_root(
    motion: &mut Motion,
    poses: &[WorldPose],
    planted: &[Vec<bool>],
    smoothing: f32,
) -> Vec<Vec3> {
    let n = motion.num_frames();
    let mut steps = vec![Vec3::ZERO; n];
    for f in 0..n.saturating_sub(1) {
        let mut slide = Vec3::ZERO;
        let mut count = 0;
        for (side, leg) in LEGS.iter().enumerate() {
            if planted[side][f] && planted[side][f + 1] {
                let d = poses[f + 1].positions[leg.toe] - poses[f].positions[leg.toe];
                slide += Vec3::new(d.x, 0.0, d.z);
                count += 1;
            }
        }
        // Only the slide beyond what a rolling stance foot does in capture is taken off, so clean
        // motion keeps its own path.
        let mean = if count > 0 {
            slide / count as f32
        } else {
            Vec3::ZERO
        };
        let len = mean.length();
        let step = if len > CONTACT_MAX_SPEED {
            -mean * (1.0 - CONTACT_MAX_SPEED / len)
        } else {
            Vec3::ZERO
        };
        steps[f + 1] = step;
    }
    let steps = gaussian_smooth(&steps, smoothing);
    let mut offsets = vec![Vec3::ZERO; n];
    for f in 1..n {
        offsets[f] = offsets[f - 1] + steps[f];
    }
    for (f, off) in offsets.iter().enumerate() {
        motion.translations_mut(f)[rig::HIPS] += *off;
    }
    offsets
}

/// `v` through a Gaussian of standard deviation `sigma` frames (the ends renormalized, so a constant
/// stays constant); `sigma` ≤ 0 returns it unchanged.
fn gaussian_smooth(v: &[Vec3], sigma: f32) -> Vec<Vec3> {
    if sigma <= 0.0 || v.len() < 2 {
        return v.to_vec();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let w: Vec<f32> = (-r..=r)
        .map(|k| (-0.5 * (k as f32 / sigma).powi(2)).exp())
        .collect();
    let n = v.len() as isize;
    (0..n)
        .map(|i| {
            let (mut acc, mut sum) = (Vec3::ZERO, 0f32);
            for k in -r..=r {
                let j = i + k;
                if (0..n).contains(&j) {
                    let wk = w[(k + r) as usize];
                    acc += v[j as usize] * wk;
                    sum += wk;
                }
            }
            acc / sum
        })
        .collect()
}

/// Clears runs of planted frames shorter than `min`.
fn drop_short_runs(planted: &mut [bool], min: usize) {
    let n = planted.len();
    let mut f = 0;
    while f < n {
        if !planted[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && planted[f] {
            f += 1;
        }
        if f - start < min {
            planted[start..f].iter_mut().for_each(|p| *p = false);
        }
    }
}

/// 3t² − 2t³ on [0, 1]: starts and ends with zero slope.
fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Sets `planted` on runs of at most `max` unplanted frames between two planted ones.
fn fill_short_gaps(planted: &mut [bool], max: usize) {
    let n = planted.len();
    let mut f = 0;
    while f < n {
        if planted[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && !planted[f] {
            f += 1;
        }
        if start > 0 && f < n && f - start <= max {
            planted[start..f].iter_mut().for_each(|p| *p = true);
        }
    }
}

/// The horizontal shift of the foot on every frame: toward the pin while planted, fading after. At
/// touch-down the shown foot starts where it is (possibly still shifted), so nothing jumps, and keeps a
/// share of its own motion that falls to zero along a smoothstep over
/// [`FootLockOptions::ramp_in_frames`]: it slows to a stop instead of stopping dead, and the pin is
/// where it stops. After lift-off the shift fades along a smoothstep over
/// [`FootLockOptions::release_frames`].
fn pin_shifts(
    planted: &[bool],
    toe_xz: impl Fn(usize) -> Vec2,
    o: &FootLockOptions,
    report: &mut FootLockReport,
) -> Vec<Vec2> {
    let mut out = vec![Vec2::ZERO; planted.len()];
    // Where the planted foot is shown, and for how many frames it has been planted.
    let mut shown: Option<Vec2> = None;
    let mut since_pin = 0usize;
    let mut prev = Vec2::ZERO;
    let mut prev_here = Vec2::ZERO;
    let mut released_from = Vec2::ZERO;
    let mut since_release: Option<usize> = None;
    for (f, &on) in planted.iter().enumerate() {
        let here = toe_xz(f);
        let shift = if on {
            let at = match shown {
                None => {
                    since_pin = 0;
                    here + prev
                }
                Some(at) => {
                    since_pin += 1;
                    let keep = 1.0 - smoothstep(since_pin as f32 / o.ramp_in_frames.max(1) as f32);
                    at + (here - prev_here) * keep
                }
            };
            let mut s = at - here;
            if s.length() > o.max_shift {
                s = s.normalize() * o.max_shift;
                report.dragged += 1;
            }
            shown = Some(here + s);
            since_release = None;
            s
        } else {
            if shown.take().is_some() {
                released_from = prev;
                since_release = Some(0);
            }
            match since_release.as_mut() {
                Some(k) => {
                    *k += 1;
                    released_from * (1.0 - smoothstep(*k as f32 / o.release_frames.max(1) as f32))
                }
                None => Vec2::ZERO,
            }
        };
        out[f] = shift;
        prev = shift;
        prev_here = here;
    }
    out
}

/// Moves the leg's ankle by `shift` keeping the hip where it is and the foot's world rotation. The knee
/// turns only about its own bend axis (it stays a hinge, as captured knees are) and the thigh swings to
/// aim the leg (two-bone IK after Holden's formulation). Unreachable targets straighten the leg toward them.
fn reach(motion: &mut Motion, pose: &WorldPose, f: usize, leg: &Leg, shift: Vec3) {
    let (a, b, c) = (
        pose.positions[leg.upper],
        pose.positions[leg.lower],
        pose.positions[leg.foot],
    );
    let t = c + shift;
    let lab = (b - a).length();
    let lcb = (c - b).length();
    let lat = (t - a)
        .length()
        .clamp((lab - lcb).abs() + 1e-3, lab + lcb - 1e-3);
    if lab < 1e-4 || lcb < 1e-4 || (c - a).length() < 1e-4 || (t - a).length() < 1e-4 {
        return;
    }
    let angle = |u: Vec3, v: Vec3| u.normalize().dot(v.normalize()).clamp(-1.0, 1.0).acos();
    let ac_ab_0 = angle(c - a, b - a);
    let ba_bc_0 = angle(a - b, c - b);
    let ac_at_0 = angle(c - a, t - a);
    let ac_ab_1 = ((lcb * lcb - lab * lab - lat * lat) / (-2.0 * lab * lat))
        .clamp(-1.0, 1.0)
        .acos();
    let ba_bc_1 = ((lat * lat - lab * lab - lcb * lcb) / (-2.0 * lab * lcb))
        .clamp(-1.0, 1.0)
        .acos();
    // The bend axis; a straight leg has none, so take the knee's own (local) hinge from its rotation.
    let bend = (c - a).cross(b - a);
    let axis0 = if bend.length_squared() > 1e-8 {
        bend.normalize()
    } else {
        (pose.rotations[leg.lower] * Vec3::Z).normalize()
    };
    let aim = (c - a).cross(t - a);
    let (ga, gb) = (pose.rotations[leg.upper], pose.rotations[leg.lower]);
    let r0 = Quat::from_axis_angle(ga.inverse() * axis0, ac_ab_1 - ac_ab_0);
    let r1 = Quat::from_axis_angle(gb.inverse() * axis0, ba_bc_1 - ba_bc_0);
    let r2 = if aim.length_squared() > 1e-10 {
        Quat::from_axis_angle(ga.inverse() * aim.normalize(), ac_at_0)
    } else {
        Quat::IDENTITY
    };
    let foot_world = pose.rotations[leg.foot];
    let rots = motion.rotations_mut(f);
    rots[leg.upper] = (rots[leg.upper] * (r0 * r2)).normalize();
    rots[leg.lower] = (rots[leg.lower] * r1).normalize();
    let parent_world = pose.rotations[rig::HIPS];
    let lower_world = parent_world * rots[leg.upper] * rots[leg.lower];
    rots[leg.foot] = (lower_world.inverse() * foot_world).normalize();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_close_only_between_contacts() {
        let mut p = vec![
            false, true, false, false, true, false, false, false, true, false,
        ];
        fill_short_gaps(&mut p, 2);
        assert_eq!(
            p,
            vec![false, true, true, true, true, false, false, false, true, false]
        );
    }

    #[test]
    fn shift_takes_hold_then_fades_without_kinks() {
        let o = FootLockOptions {
            ramp_in_frames: 3,
            ..Default::default()
        };
        let mut planted = vec![true; 6];
        planted.extend([false; 12]);
        let mut r = FootLockReport::default();
        // The toe glides 2 cm per frame along x.
        let s = pin_shifts(&planted, |f| Vec2::new(2.0 * f as f32, 0.0), &o, &mut r);
        let x: Vec<f32> = (0..planted.len())
            .map(|f| 2.0 * f as f32 + s[f].x)
            .collect();
        assert_eq!(s[0], Vec2::ZERO);
        // It slows down without going back, then holds once the ramp is over.
        for f in 1..=3 {
            assert!(
                x[f] >= x[f - 1] && x[f] - x[f - 1] < 2.0,
                "frame {f}: {x:?}"
            );
        }
        for f in 4..6 {
            assert!((x[f] - x[3]).abs() < 1e-5, "frame {f}: {x:?}");
        }
        // Lets go smoothly: the shift shrinks every frame and is gone after release_frames.
        for f in 6..6 + o.release_frames {
            assert!(s[f].x.abs() < s[f - 1].x.abs(), "frame {f}");
        }
        assert_eq!(s[6 + o.release_frames], Vec2::ZERO);
        // No kink: the shown toe's speed changes by little more than the raw toe's speed per frame.
        for f in 1..x.len() - 1 {
            let acc = x[f + 1] - 2.0 * x[f] + x[f - 1];
            assert!(acc.abs() <= 2.5, "frame {f}: {acc} in {x:?}");
        }
        assert_eq!(r.dragged, 0);
    }

    #[test]
    fn short_contacts_are_dropped() {
        let mut p = vec![true, true, false, true, true, true, false, true];
        drop_short_runs(&mut p, 3);
        assert_eq!(p, vec![false, false, false, true, true, true, false, false]);
    }

    #[test]
    fn a_far_pin_is_dragged() {
        let o = FootLockOptions {
            max_shift: 3.0,
            ..Default::default()
        };
        let planted = [true; 6];
        let mut r = FootLockReport::default();
        let s = pin_shifts(&planted, |f| Vec2::new(2.0 * f as f32, 0.0), &o, &mut r);
        assert!(s.iter().all(|v| v.length() <= 3.0 + 1e-5));
        assert_eq!(s[5], Vec2::new(-3.0, 0.0));
        assert!(r.dragged > 0);
    }
}
