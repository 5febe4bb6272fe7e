//! Step 2, rest alignment: the model's reference T-pose, both rest poses, and the fixed per-joint
//! rotation `C[j]` that carries a source joint's world rotation onto its model joint (see the module
//! doc of [`super`]).

use super::{RestPoses, Rigs};
use crate::io::IoError;
use crate::motion::fk::{world_pose, WorldPose};
use crate::motion::rig;
use crate::motion::Skeleton;
use glam::{Mat3, Quat, Vec3};

/// The model's reference T-pose as world rotations, in a body frame with left = +X, up = +Y,
/// forward = +Z. Axes per bone follow dataset 2 (checked on its clips: in a standing frame the
/// spine's local Y points forward and Z left; a left limb's Y points up (arm) or left (leg), the
/// knee and elbow hinge about local Y; right-side bones point along −X and their frames are the
/// left ones turned half a turn about the left axis).
pub fn reference_frames() -> [Quat; rig::NUM_JOINTS] {
    let (l, u, f) = (Vec3::X, Vec3::Y, Vec3::Z);
    let fr = |x: Vec3, y: Vec3, z: Vec3| Quat::from_mat3(&Mat3::from_cols(x, y, z));
    let hips = fr(u, -l, f);
    let spine = fr(u, f, l);
    let arm_l = fr(l, u, f);
    let arm_r = fr(l, -u, -f);
    let leg_l = fr(-u, l, f);
    let foot_l = fr(f, l, u);
    let leg_r = fr(u, l, -f);
    let foot_r = fr(-f, l, -u);
    [
        hips, spine, spine, spine, spine, arm_l, arm_l, arm_l, arm_l, arm_r, arm_r, arm_r, arm_r,
        leg_l, leg_l, foot_l, foot_l, leg_r, leg_r, foot_r, foot_r,
    ]
}

/// Local rotations that pose the model skeleton in its reference T-pose.
pub fn reference_local_rotations() -> [Quat; rig::NUM_JOINTS] {
    let frames = reference_frames();
    let sk = rig::skeleton();
    let mut out = [Quat::IDENTITY; rig::NUM_JOINTS];
    for (j, joint) in sk.joints.iter().enumerate() {
        out[j] = match joint.parent {
            Some(p) => (frames[p].inverse() * frames[j]).normalize(),
            None => frames[j],
        };
    }
    out
}

/// Body frame (columns left, up, forward) from reference-pose world positions of the hips, chest
/// and the two thighs (falling back to the upper arms when the hip joints coincide).
fn body_frame(p: &[Vec3], hips: usize, chest: usize, lr: [(usize, usize); 2]) -> Option<Quat> {
    let up = (p[chest] - p[hips]).try_normalize()?;
    let left = lr.iter().find_map(|&(l, r)| {
        let v = p[l] - p[r];
        (v - up * v.dot(up)).try_normalize()
    })?;
    let fwd = left.cross(up);
    Some(Quat::from_mat3(&Mat3::from_cols(left, up, fwd)))
}

/// Model-chain child used for each model joint's bone direction (leaves use their end site).
const CHAIN_CHILD: [Option<usize>; rig::NUM_JOINTS] = [
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    None,
    Some(6),
    Some(7),
    Some(8),
    None,
    Some(10),
    Some(11),
    Some(12),
    None,
    Some(14),
    Some(15),
    Some(16),
    None,
    Some(18),
    Some(19),
    Some(20),
    None,
];

/// Direction from a source joint to its tip when no mapped child gives one: the mean of its nearest
/// descendants that are away from it (fingers of a hand), else its end site.
fn source_tip(sk: &Skeleton, pos: &[Vec3], rot: &[Quat], s: usize) -> Option<Vec3> {
    let mut level: Vec<usize> = sk.children(s).collect();
    while !level.is_empty() {
        let far: Vec<Vec3> = level
            .iter()
            .map(|&c| pos[c] - pos[s])
            .filter(|d| d.length() > 1e-5)
            .collect();
        if !far.is_empty() {
            return (far.iter().copied().sum::<Vec3>() / far.len() as f32).try_normalize();
        }
        level = level.iter().flat_map(|&c| sk.children(c)).collect();
    }
    sk.joints[s]
        .end_site
        .and_then(|e| (rot[s] * e).try_normalize())
}

impl Rigs<'_> {
    /// World rest poses, the source's turned upright by `r_up`: the model's reference T-pose, and the
    /// source's reference pose (its zero pose, or the model's reference rotations where the source
    /// uses the model's joints).
    pub(super) fn rest_poses(
        &self,
        model_convention: bool,
        ref_local: &[Quat; rig::NUM_JOINTS],
        r_up: Quat,
    ) -> RestPoses {
        let (sk, msk) = (self.sk, &self.msk);
        let mut t_pose = WorldPose::default();
        let t_parents: Vec<Option<usize>> = msk.joints.iter().map(|j| j.parent).collect();
        let t_offsets: Vec<Vec3> = msk.joints.iter().map(|j| j.offset).collect();
        world_pose(&t_parents, ref_local, &t_offsets, &mut t_pose);
        let mut s_local = self.rest_s.clone();
        if model_convention {
            for j in 0..rig::NUM_JOINTS {
                s_local[self.sidx(j)] = ref_local[j];
            }
        }
        let s_offsets: Vec<Vec3> = sk.joints.iter().map(|j| j.offset).collect();
        let mut s_pose = WorldPose::default();
        world_pose(&self.parents_s, &s_local, &s_offsets, &mut s_pose);
        for (r, p) in s_pose.rotations.iter_mut().zip(s_pose.positions.iter_mut()) {
            *r = (r_up * *r).normalize();
            *p = r_up * *p;
        }
        RestPoses {
            t: t_pose,
            s: s_pose,
        }
    }

    /// The rotation from the model's rest body frame to the source's.
    pub(super) fn body_alignment(&self, rest: &RestPoses) -> Result<Quat, IoError> {
        let frame_err = || {
            IoError::invalid(
                self.path,
                "the rest pose has no usable body frame (hips, chest and hip joints coincide)",
            )
        };
        let sidx = |j: usize| self.sidx(j);
        let b_t = body_frame(&rest.t.positions, 0, 2, [(13, 17), (6, 10)]).ok_or_else(frame_err)?;
        let b_s = body_frame(
            &rest.s.positions,
            sidx(rig::HIPS),
            sidx(2),
            [(sidx(13), sidx(17)), (sidx(6), sidx(10))],
        )
        .ok_or_else(frame_err)?;
        Ok((b_s * b_t.inverse()).normalize())
    }

    /// `C[j]` for every mapped model joint: the model's reference frame carried into the source's
    /// body frame by `b`, swung by the minimal rotation that puts its bone onto the source bone.
    /// Fails where a rest bone points too far from the T-pose for twist to be matched.
    pub(super) fn joint_alignments(
        &self,
        rest: &RestPoses,
        b: Quat,
        source_leg: f32,
    ) -> Result<[Quat; rig::NUM_JOINTS], IoError> {
        let frames_t = reference_frames();
        let mut align = [Quat::IDENTITY; rig::NUM_JOINTS];
        for j in 0..rig::NUM_JOINTS {
            let Some(s) = self.src[j] else { continue };
            let (u_t, u_s) = self.bone_directions(rest, j, s, source_leg);
            let target_frame = b * frames_t[j];
            let swing = match (u_t, u_s) {
                (Some(ut), Some(us)) => {
                    let ut = b * ut;
                    if ut.dot(us) < -0.5 {
                        return Err(IoError::invalid(
                            self.path,
                            format!(
                                "the rest pose of {} ({}) points {:.0}° away from the model's T-pose: the zero pose is not a T- or A-pose, so bone twist cannot be matched",
                                self.sk.joints[s].name,
                                self.msk.joints[j].name,
                                ut.dot(us).clamp(-1.0, 1.0).acos().to_degrees()
                            ),
                        ));
                    }
                    Quat::from_rotation_arc(ut, us)
                }
                _ => Quat::IDENTITY,
            };
            align[j] = (rest.s.rotations[s].inverse() * swing * target_frame).normalize();
        }
        Ok(align)
    }

    /// Rest bone directions (model, source) of model joint `j` and its source joint `s`: towards
    /// the nearest mapped chain child that is apart from `s`, else the source's own tip and the
    /// model's chain child or End Site.
    fn bone_directions(
        &self,
        rest: &RestPoses,
        j: usize,
        s: usize,
        source_leg: f32,
    ) -> (Option<Vec3>, Option<Vec3>) {
        let (t_pose, s_pose) = (&rest.t, &rest.s);
        let mut u_t = None;
        let mut u_s = None;
        let mut c = CHAIN_CHILD[j];
        while let Some(cj) = c {
            if let Some(cs) = self.src[cj] {
                let ds = s_pose.positions[cs] - s_pose.positions[s];
                if ds.length() > 1e-5 * source_leg {
                    u_s = ds.try_normalize();
                    u_t = (t_pose.positions[cj] - t_pose.positions[j]).try_normalize();
                    break;
                }
            }
            c = CHAIN_CHILD[cj];
        }
        if u_s.is_none() {
            u_s = source_tip(self.sk, &s_pose.positions, &s_pose.rotations, s);
            u_t = match CHAIN_CHILD[j] {
                Some(cj) => (t_pose.positions[cj] - t_pose.positions[j]).try_normalize(),
                None => self.msk.joints[j]
                    .end_site
                    .and_then(|e| (t_pose.rotations[j] * e).try_normalize()),
            };
        }
        (u_t, u_s)
    }
}
