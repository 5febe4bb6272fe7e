//! Retargeting: bring any humanoid BVH onto the model skeleton (21 joints, 30 fps, centimetres, Y up).
//!
//! Three steps, each kept separate so `inspect` can show what happened:
//!
//! 1. **Mapping** ([`map_skeleton`]): every source joint name is normalized (namespace prefix such as
//!    `mixamorig:` or `Bip01 ` dropped, lowercased, separators removed, a left/right marker split off)
//!    and looked up in an alias table. Chains with several candidates are then resolved by structure:
//!    `Chest` is the joint where the two arms branch off, `Spine` the first joint above the hips on the
//!    way there, `Neck` the last joint before the head. Joints on the way between two mapped joints are
//!    *skipped*: their rotations reach the mapped child through its world rotation.
//! 2. **Rest alignment**: the model's own zero pose is a degenerate straight line (every bone along
//!    ±X, the left leg pointing up through the torso), so it cannot be matched to anything. We align
//!    to the model's *reference T-pose* instead ([`reference_frames`]), whose per-bone axes follow the
//!    data's conventions (measured on dataset 2: e.g. the knee hinges about the thigh's local Y, which
//!    points to the body's left). The source's reference pose is its zero pose (CMU, Mixamo: a T- or
//!    A-pose), except for sources that use the model skeleton's own joints (Bandai files), whose zero
//!    pose is the same straight line: those take the model's reference pose, so the mapping is exactly
//!    the identity. Per joint, the target reference frame is carried into the source's body frame
//!    (left from the hip joints, up from hips to chest) and then swung by the *minimal* rotation that
//!    puts its bone onto the source bone. That fixes twist: the twist reference is the body's
//!    left/up/forward frame of both reference poses, which is well defined as long as each source bone
//!    is within 120° of the T-pose direction (arms down or sideways, legs down).
//! 3. **Per frame**: target world rotation `G_t[j] = G_s[src(j)] · C[j]` with the fixed
//!    `C[j] = R_s[src(j)]⁻¹ · P[j]` (source reference frame to aligned target frame), so every mapped
//!    bone keeps its world-space direction; filled joints keep their reference relation to the parent.
//!    The pelvis is placed so that the midpoint of the two hip joints follows the source's hip-joint
//!    midpoint times the leg-length scale (the root joint itself sits at rig-specific heights above
//!    the hips: CMU's is 9 cm above its hip joints once scaled, the model's 2 cm). The clip is first
//!    resampled to 30 fps.

mod align;
mod ground;
mod mapping;
mod names;
mod onto;

pub use align::{reference_frames, reference_local_rotations};
pub use ground::{floor_height, put_on_floor, FLOOR_TOLERANCE};
pub use mapping::{map_skeleton, SkeletonMapping};
pub use names::{classify_name, name_tokens, normalize_name, Kind, NameClass, Side};
pub use onto::{onto, onto_at_model_scale, Character, CharacterFile};

use super::IoError;
use crate::motion::fk::{world_pose, WorldPose};
use crate::motion::rig;
use crate::motion::{Motion, Skeleton, MAX_FRAMES};
use glam::{Quat, Vec3};
use serde::Serialize;
use std::path::Path;

/// Longest source leg accepted (hip to ankle, in the file's units): a kilometre in centimetres.
const MAX_LEG: f32 = 1e5;

/// Frame rate of everything retargeted onto the model skeleton.
const TARGET_FPS: f32 = crate::motion::FPS as f32;

/// Retarget a clip read from `path` (named in errors) onto the model skeleton at 30 fps.
pub fn retarget(path: &Path, source: &Motion) -> Result<Retargeted, IoError> {
    if source.num_frames() == 0 {
        return Err(IoError::invalid(path, "the clip has zero frames"));
    }
    let out_frames = resampled_frames(source.num_frames(), source.fps, TARGET_FPS);
    if !(source.fps.is_finite() && source.fps > 0.0) || out_frames > MAX_FRAMES as f64 {
        return Err(IoError::invalid(
            path,
            format!(
                "{} frames at {} fps make {out_frames:.0} frames at {TARGET_FPS} fps, over the \
                 {MAX_FRAMES}-frame limit (one hour)",
                source.num_frames(),
                source.fps
            ),
        ));
    }
    let map = map_skeleton(path, &source.skeleton)?;
    let rigs = Rigs::new(path, &source.skeleton, &map);
    let fit = rigs.fit(source, &map)?;
    let clip = resample(source, TARGET_FPS);
    let frames = clip.num_frames();
    let mut motion = rigs.pose_frames(&clip, &fit);
    let mut report = rigs.report(&map, &fit, source, frames);
    report.floor_shift = put_on_floor(&mut motion);
    Ok(Retargeted { motion, report })
}

/// The source skeleton, the model skeleton and the mapping between them: what every step after
/// the mapping works from.
struct Rigs<'a> {
    /// The source file, named in errors.
    path: &'a Path,
    sk: &'a Skeleton,
    parents_s: Vec<Option<usize>>,
    msk: Skeleton,
    /// Per model joint, its source joint (see [`SkeletonMapping::source`]).
    src: [Option<usize>; rig::NUM_JOINTS],
    /// The source's reference pose as local rotations: its zero pose (identity) for a clip, a
    /// character's bind pose for [`onto`].
    rest_s: Vec<Quat>,
}

/// World rest poses: `t` the model's reference T-pose, `s` the source's reference pose, upright.
struct RestPoses {
    t: WorldPose,
    s: WorldPose,
}

/// What is fixed for the whole clip, found once from the rest poses.
struct Fit {
    up_axis: Vec3,
    up_axis_from: &'static str,
    /// Turns the source's up axis onto +Y.
    r_up: Quat,
    /// The model's reference T-pose as local rotations (filled joints keep these).
    ref_local: [Quat; rig::NUM_JOINTS],
    source_leg: f32,
    model_leg: f32,
    /// `model_leg / source_leg`: source units to centimetres.
    scale: f32,
    /// Per model joint, `C[j]` (see the module doc).
    align: [Quat; rig::NUM_JOINTS],
}

impl<'a> Rigs<'a> {
    fn new(path: &'a Path, sk: &'a Skeleton, map: &SkeletonMapping) -> Self {
        Rigs {
            path,
            sk,
            parents_s: sk.joints.iter().map(|j| j.parent).collect(),
            msk: rig::skeleton(),
            src: map.source,
            rest_s: vec![Quat::IDENTITY; sk.len()],
        }
    }

    /// The source joint of a model joint the mapping always fills (hips, chest, limbs).
    fn sidx(&self, j: usize) -> usize {
        self.src[j].expect("mapped")
    }

    /// Up axis, rest poses, scale and the per-joint alignment, in that order (each step's error
    /// comes before the next step runs).
    fn fit(&self, source: &Motion, map: &SkeletonMapping) -> Result<Fit, IoError> {
        let up = self.up_axis(source, map.model_convention)?;
        let (up_axis, up_axis_from) = (up.axis, up.from);
        let r_up = Quat::from_rotation_arc(up_axis, Vec3::Y);
        let ref_local = reference_local_rotations();
        let rest = self.rest_poses(map.model_convention, &ref_local, r_up);
        let (model_leg, source_leg) = self.leg_lengths(&rest)?;
        let b = self.body_alignment(&rest)?;
        let align = self.joint_alignments(&rest, b, source_leg)?;
        Ok(Fit {
            up_axis,
            up_axis_from,
            r_up,
            ref_local,
            source_leg,
            model_leg,
            scale: model_leg / source_leg,
            align,
        })
    }

    /// Rest leg lengths (model, source), hip to knee to ankle averaged over both legs; the scale
    /// comes from these, so a zero-length source leg is an error.
    fn leg_lengths(&self, rest: &RestPoses) -> Result<(f32, f32), IoError> {
        let leg = |p: &[Vec3], a: usize, b: usize, c: usize| {
            (p[b] - p[a]).length() + (p[c] - p[b]).length()
        };
        let t = &rest.t.positions;
        let model_leg = 0.5 * (leg(t, 13, 14, 15) + leg(t, 17, 18, 19));
        let sidx = |j: usize| self.sidx(j);
        let s = &rest.s.positions;
        let source_leg =
            0.5 * (leg(s, sidx(13), sidx(14), sidx(15)) + leg(s, sidx(17), sidx(18), sidx(19)));
        if !source_leg.is_finite() || source_leg > MAX_LEG {
            return Err(IoError::invalid(
                self.path,
                format!(
                    "the legs are {source_leg:e} units long in the rest pose; offsets that large \
                     (over {MAX_LEG:e}) are not a skeleton in any unit"
                ),
            ));
        }
        if source_leg <= 1e-6 {
            return Err(IoError::invalid(
                self.path,
                "the legs have zero length in the rest pose",
            ));
        }
        Ok((model_leg, source_leg))
    }

    /// Step 3: every frame of `clip` (already at the target rate) on the model skeleton. Mapped
    /// joints take `G_s · C`, filled ones their reference relation to the parent; the pelvis puts
    /// the hip-joint midpoint where the scaled source's is.
    fn pose_frames(&self, clip: &Motion, fit: &Fit) -> Motion {
        let msk = &self.msk;
        // Hip-joint midpoints, for placing the pelvis.
        let hip_mid_t_local = 0.5 * (msk.joints[13].offset + msk.joints[17].offset);
        let frames = clip.num_frames();
        let mut out = Motion::rest(msk.clone(), TARGET_FPS, frames);
        let mut pose = WorldPose::default();
        let mut g_t = [Quat::IDENTITY; rig::NUM_JOINTS];
        for f in 0..frames {
            world_pose(
                &self.parents_s,
                clip.rotations(f),
                clip.translations(f),
                &mut pose,
            );
            for j in 0..rig::NUM_JOINTS {
                g_t[j] = match (self.src[j], msk.joints[j].parent) {
                    (Some(s), _) => (fit.r_up * pose.rotations[s] * fit.align[j]).normalize(),
                    (None, Some(p)) => (g_t[p] * fit.ref_local[j]).normalize(),
                    (None, None) => unreachable!("hips are always mapped"),
                };
            }
            let hip_mid_s = 0.5 * (pose.positions[self.sidx(13)] + pose.positions[self.sidx(17)]);
            let root = fit.scale * (fit.r_up * hip_mid_s) - g_t[0] * hip_mid_t_local;
            let rots = out.rotations_mut(f);
            for j in 0..rig::NUM_JOINTS {
                rots[j] = match msk.joints[j].parent {
                    Some(p) => (g_t[p].inverse() * g_t[j]).normalize(),
                    None => g_t[j],
                };
            }
            out.translations_mut(f)[0] = root;
        }
        out
    }

    /// What `inspect` shows: the mapping by name, what was left out or filled, and the fit.
    fn report(
        &self,
        map: &SkeletonMapping,
        fit: &Fit,
        source: &Motion,
        frames: usize,
    ) -> RetargetReport {
        let (sk, msk, src) = (self.sk, &self.msk, &self.src);
        let name = |s: usize| sk.joints[s].name.clone();
        let mapped: Vec<usize> = src.iter().flatten().copied().collect();
        RetargetReport {
            mapping: (0..rig::NUM_JOINTS)
                .map(|j| MappedJoint {
                    model: msk.joints[j].name.clone(),
                    source: src[j].map(name),
                })
                .collect(),
            unmapped: (0..sk.len())
                .filter(|s| !mapped.contains(s))
                .map(name)
                .collect(),
            skipped: map.skipped.iter().map(|&s| name(s)).collect(),
            above_root: map.above_root.iter().map(|&s| name(s)).collect(),
            filled: (0..rig::NUM_JOINTS)
                .filter(|&j| src[j].is_none())
                .map(|j| msk.joints[j].name.clone())
                .collect(),
            scale: fit.scale,
            source_leg_length: fit.source_leg,
            model_leg_length: fit.model_leg,
            up_axis: axis_name(fit.up_axis),
            up_axis_from: fit.up_axis_from.to_string(),
            floor_shift: 0.0,
            reference: if map.model_convention {
                "model reference T-pose (the source uses the model skeleton's joints)".to_string()
            } else {
                "source zero pose".to_string()
            },
            source_fps: source.fps,
            source_frames: source.num_frames(),
            fps: TARGET_FPS,
            frames,
        }
    }
}

/// What `inspect` shows about a retarget.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RetargetReport {
    /// One entry per model joint, in model order.
    pub mapping: Vec<MappedJoint>,
    /// Source joints that were not mapped (fingers, twist bones, skipped and above-root joints).
    pub unmapped: Vec<String>,
    /// Unmapped joints between two mapped ones: their rotation is folded into the mapped child.
    pub skipped: Vec<String>,
    /// Joints above the source hips; their (usually static) transform is applied to the hips.
    pub above_root: Vec<String>,
    /// Model joints with no source joint: they keep their reference-pose relation to the parent.
    pub filled: Vec<String>,
    /// Model leg length / source leg length (hip-to-ankle chain); source units → centimetres.
    pub scale: f32,
    pub source_leg_length: f32,
    pub model_leg_length: f32,
    /// The source axis that points up (`+Y`, `+Z`, …); rotated onto +Y.
    pub up_axis: String,
    /// What gave the up axis: the rest pose, the floor contacts or the average posture.
    pub up_axis_from: String,
    /// Centimetres the clip was raised (or lowered, negative) to put its floor at `y = 0`; 0 where
    /// its feet already stood within [`FLOOR_TOLERANCE`] of it.
    pub floor_shift: f32,
    /// Which pose of the source was aligned with the model's reference T-pose.
    pub reference: String,
    pub source_fps: f32,
    pub source_frames: usize,
    pub fps: f32,
    pub frames: usize,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct MappedJoint {
    pub model: String,
    /// `None` when filled.
    pub source: Option<String>,
}

/// A clip on the model skeleton plus the report of how it got there.
#[derive(Clone, Debug)]
pub struct Retargeted {
    pub motion: Motion,
    pub report: RetargetReport,
}

/// How many frames [`resample`] makes of `n_in` frames at `from` fps, computed before any allocation
/// (a float, so an absurd rate cannot overflow it).
pub fn resampled_frames(n_in: usize, from: f32, to: f32) -> f64 {
    if n_in == 0 || (from - to).abs() < 1e-6 {
        return n_in as f64;
    }
    let span = (n_in - 1) as f64 * to as f64 / from as f64;
    (span + 1e-4).floor() + 1.0
}

/// Resample to `fps` by time: slerp rotations, lerp translations. Output frame `k` is at `k / fps`
/// seconds; the last one is the last such instant inside the clip (a tolerance keeps an exactly
/// aligned last frame, e.g. 121 frames at 120 fps give 31 at 30 fps).
pub fn resample(m: &Motion, fps: f32) -> Motion {
    let n_in = m.num_frames();
    if n_in == 0 || (m.fps - fps).abs() < 1e-6 {
        let mut out = m.clone();
        out.fps = fps;
        return out;
    }
    let ratio = m.fps as f64 / fps as f64;
    let n_out = resampled_frames(n_in, m.fps, fps) as usize;
    let nj = m.num_joints();
    let mut rotations = Vec::with_capacity(n_out * nj);
    let mut translations = Vec::with_capacity(n_out * nj);
    for k in 0..n_out {
        let s = (k as f64 * ratio).min((n_in - 1) as f64);
        let mut i = s.floor() as usize;
        let mut a = (s - i as f64) as f32;
        if i >= n_in - 1 {
            i = n_in - 1;
            a = 0.0;
        }
        if a < 1e-6 {
            rotations.extend_from_slice(m.rotations(i));
            translations.extend_from_slice(m.translations(i));
            continue;
        }
        let (r0, r1) = (m.rotations(i), m.rotations(i + 1));
        let (t0, t1) = (m.translations(i), m.translations(i + 1));
        for j in 0..nj {
            rotations.push(r0[j].slerp(r1[j], a).normalize());
            translations.push(t0[j].lerp(t1[j], a));
        }
    }
    Motion {
        skeleton: m.skeleton.clone(),
        fps,
        rotations,
        translations,
    }
}

fn axis_name(v: Vec3) -> String {
    let a = v.abs();
    let (i, c) = if a.x >= a.y && a.x >= a.z {
        (0, v.x)
    } else if a.y >= a.z {
        (1, v.y)
    } else {
        (2, v.z)
    };
    format!("{}{}", if c >= 0.0 { "+" } else { "-" }, ["X", "Y", "Z"][i])
}
