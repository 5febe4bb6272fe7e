//! Which way is up, and where the floor is: what a reference from another recording must get right
//! before any joint is aligned. Posture is the least reliable witness (a stooped, leaning or
//! sprinting body tilts its spine far from vertical), so the rest pose speaks first, the floor
//! contacts check it, and the average posture is the last resort.

use super::{IoError, Rigs};
use crate::motion::features::{CONTACT_MAX_SPEED, TOE_REST_HEIGHT};
use crate::motion::fk::{world_pose, WorldPose};
use crate::motion::{rig, Motion};
use glam::{Quat, Vec3};

/// The six axis-aligned directions an up axis can be.
const AXES: [Vec3; 6] = [
    Vec3::X,
    Vec3::NEG_X,
    Vec3::Y,
    Vec3::NEG_Y,
    Vec3::Z,
    Vec3::NEG_Z,
];

/// A rest pose is upright along an axis when hips-to-head and feet-to-hips both lie within about
/// 25° of it.
const UPRIGHT_COS: f32 = 0.9;

/// Share of frames with a foot lowest that makes the floor contacts decide on their own.
const CONTACTS_DECIDE: f32 = 0.6;

/// How much more often the feet must be lowest on another axis than on the rest pose's before the
/// contacts overrule it (a crawl puts the knees and hands lowest on the true axis, and the feet
/// rearmost on a horizontal one).
const CONTACTS_OVERRULE: f32 = 0.5;

/// Floor offsets smaller than this (cm) are left alone: the data's own clips stay exactly as read.
pub const FLOOR_TOLERANCE: f32 = 5.0;

/// The up axis and what gave it.
pub(super) struct UpAxis {
    pub axis: Vec3,
    pub from: &'static str,
}

impl Rigs<'_> {
    /// The source axis that points up: the rest pose's, where it stands upright and the floor
    /// contacts do not contradict it; else the axis along which the feet are most often the lowest
    /// joints; else the mean of the hips-to-head and ankles-to-hips directions over the clip.
    pub(super) fn up_axis(
        &self,
        source: &Motion,
        model_convention: bool,
    ) -> Result<UpAxis, IoError> {
        let contacts = self.feet_lowest_share(source);
        let best = (0..AXES.len())
            .max_by(|&a, &b| contacts[a].total_cmp(&contacts[b]))
            .expect("six axes");
        if let Some(r) = self.upright_rest_axis(model_convention) {
            if contacts[best] - contacts[r] <= CONTACTS_OVERRULE {
                return Ok(UpAxis {
                    axis: AXES[r],
                    from: "rest pose, checked against the floor contacts",
                });
            }
        }
        if contacts[best] >= CONTACTS_DECIDE {
            return Ok(UpAxis {
                axis: AXES[best],
                from: "floor contacts (the feet are the lowest joints)",
            });
        }
        let mean = self.mean_posture_up(source);
        let a = mean.abs();
        if a.max_element() < 0.8 {
            return Err(IoError::invalid(
                self.path,
                format!(
                    "cannot tell which axis is up: the rest pose does not stand upright, the feet \
                     are the lowest joints on at most {:.0} % of frames along any axis, and head \
                     above hips above feet points on average along ({:.2}, {:.2}, {:.2})",
                    100.0 * contacts[best],
                    mean.x,
                    mean.y,
                    mean.z
                ),
            ));
        }
        let axis = if a.x >= a.y && a.x >= a.z {
            Vec3::X * mean.x.signum()
        } else if a.y >= a.z {
            Vec3::Y * mean.y.signum()
        } else {
            Vec3::Z * mean.z.signum()
        };
        Ok(UpAxis {
            axis,
            from: "average posture (head above hips above feet)",
        })
    }

    /// The index in [`AXES`] along which the reference pose stands upright, if any.
    fn upright_rest_axis(&self, model_convention: bool) -> Option<usize> {
        let rest = self.rest_poses(
            model_convention,
            &super::reference_local_rotations(),
            Quat::IDENTITY,
        );
        let p = &rest.s.positions;
        let (up, down) = self.torso_and_legs(p);
        let (up, down) = (up.try_normalize()?, down.try_normalize()?);
        AXES.iter()
            .position(|&a| up.dot(a) > UPRIGHT_COS && down.dot(a) > UPRIGHT_COS)
    }

    /// Hips to head, and feet (ankle midpoint) to hips, in a pose.
    fn torso_and_legs(&self, p: &[Vec3]) -> (Vec3, Vec3) {
        let hips = p[self.sidx(rig::HIPS)];
        let head = p[self.src[rig::HEAD].unwrap_or(self.sidx(2))];
        let feet = 0.5 * (p[self.sidx(rig::FOOT_L)] + p[self.sidx(rig::FOOT_R)]);
        (head - hips, hips - feet)
    }

    /// For each of [`AXES`], the share of (up to 200 sampled) frames on which the lowest joint
    /// of the body along it is a foot (an ankle or a joint below one).
    fn feet_lowest_share(&self, source: &Motion) -> [f32; 6] {
        let ankles = [self.sidx(rig::FOOT_L), self.sidx(rig::FOOT_R)];
        let hips = self.sidx(rig::HIPS);
        // Joints above the hips (a static root on the floor, a reference node) are no part of the
        // body.
        let below = |j: usize, of: &[usize]| {
            let mut k = Some(j);
            while let Some(i) = k {
                if of.contains(&i) {
                    return true;
                }
                k = self.parents_s[i];
            }
            false
        };
        let body: Vec<usize> = (0..self.parents_s.len())
            .filter(|&j| below(j, &[hips]))
            .collect();
        let is_foot: Vec<bool> = (0..self.parents_s.len())
            .map(|j| below(j, &ankles))
            .collect();
        let mut hits = [0usize; 6];
        let mut n = 0usize;
        self.for_sampled_poses(source, |pose| {
            for (a, axis) in AXES.iter().enumerate() {
                let lowest = body
                    .iter()
                    .copied()
                    .min_by(|&i, &j| {
                        pose.positions[i]
                            .dot(*axis)
                            .total_cmp(&pose.positions[j].dot(*axis))
                    })
                    .unwrap_or(0);
                hits[a] += usize::from(is_foot[lowest]);
            }
            n += 1;
        });
        hits.map(|h| h as f32 / n.max(1) as f32)
    }

    /// Calls `f` with the source's world pose on about 200 frames spread over the clip.
    fn for_sampled_poses(&self, source: &Motion, mut f: impl FnMut(&WorldPose)) {
        let mut pose = WorldPose::default();
        let step = (source.num_frames() / 200).max(1);
        for frame in (0..source.num_frames()).step_by(step) {
            world_pose(
                &self.parents_s,
                source.rotations(frame),
                source.translations(frame),
                &mut pose,
            );
            f(&pose);
        }
    }

    /// The mean of the hips-to-head and feet-to-hips directions over about 200 sampled frames.
    fn mean_posture_up(&self, source: &Motion) -> Vec3 {
        let mut sum = Vec3::ZERO;
        self.for_sampled_poses(source, |pose| {
            let (up, down) = self.torso_and_legs(&pose.positions);
            sum += up.normalize_or_zero() + down.normalize_or_zero();
        });
        sum.try_normalize().unwrap_or(Vec3::Y)
    }
}

/// How far (cm) the floor the feet stand on lies above `y = 0` in a clip on the model skeleton: the
/// median toe height over the frames a toe is planted (slow), less the toe's height standing on the
/// floor. A clip whose toes are never slow is judged by its lowest toe. `None` for an empty clip.
pub fn floor_height(m: &Motion) -> Option<f32> {
    let frames = m.num_frames();
    if frames == 0 {
        return None;
    }
    let nj = m.num_joints();
    let p = m.world_positions();
    let toes = [rig::TOES_L, rig::TOES_R];
    // Speeds are per frame at 30 fps, as the contact thresholds are.
    let per_frame = crate::motion::FPS as f32 / m.fps.max(1e-3);
    let mut planted: Vec<f32> = Vec::new();
    let mut lowest = f32::INFINITY;
    for f in 0..frames {
        for &t in &toes {
            let here = p[f * nj + t];
            lowest = lowest.min(here.y);
            let near = if f + 1 < frames {
                f + 1
            } else {
                f.saturating_sub(1)
            };
            let speed = (p[near * nj + t] - here).length() / per_frame;
            if frames > 1 && speed < CONTACT_MAX_SPEED {
                planted.push(here.y);
            }
        }
    }
    let toe = if planted.is_empty() {
        lowest
    } else {
        planted.sort_by(f32::total_cmp);
        planted[planted.len() / 2]
    };
    toe.is_finite().then_some(toe - TOE_REST_HEIGHT)
}

/// Moves the clip so its floor is at `y = 0` where it is off by more than [`FLOOR_TOLERANCE`];
/// returns the shift applied (cm, 0 when none).
pub fn put_on_floor(m: &mut Motion) -> f32 {
    match floor_height(m) {
        Some(h) if h.abs() > FLOOR_TOLERANCE => {
            for f in 0..m.num_frames() {
                m.translations_mut(f)[rig::HIPS].y -= h;
            }
            -h
        }
        _ => 0.0,
    }
}
