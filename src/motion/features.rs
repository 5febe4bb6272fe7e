//! The per-frame feature vector of the paper (§Motion representation, after ZeroEGGS), 134 values:
//!
//! | range      | what                                                        |
//! |------------|-------------------------------------------------------------|
//! | 0          | root angular velocity about +Y (radians per frame)          |
//! | 1..3       | root linear velocity in the root's facing frame (x, z; cm/frame) |
//! | 3..6       | hip translation local to the root (x, y, z; cm)             |
//! | 6..132     | 21 joint rotations, 2-column (6D) form; Hips relative to the root |
//! | 132..134   | foot contacts, left and right (0 or 1)                      |
//!
//! The root is the hips projected on the ground, facing where the pelvis faces. Velocities are forward
//! differences (frame i → i+1) expressed in frame i's root, so decoding integrates them exactly; the last
//! frame repeats the one before it.

use super::fk::{world_pose, WorldPose};
use super::rig::{self, NUM_JOINTS};
use super::Motion;
use glam::{Mat3, Quat, Vec3};

pub const FEATURE_DIM: usize = 6 + 6 * NUM_JOINTS + 2;
pub const ROOT_ANG_VEL: usize = 0;
pub const ROOT_LIN_VEL: usize = 1;
pub const HIP_POS: usize = 3;
pub const ROTATIONS: usize = 6;
pub const CONTACTS: usize = 6 + 6 * NUM_JOINTS;

/// Contact thresholds, from the data set: at rest on the floor the ankle is 11.7 cm and the toe 4.2 cm high
/// (medians over clips; 99th percentile of slow frames 12.7 and 6.0). A foot joint counts as planted when
/// it is this low and this slow (cm, cm per frame at 30 fps).
pub const CONTACT_MAX_SPEED: f32 = 1.5;
/// The toe's height (cm) standing on the floor: where a retargeted clip's floor is put.
pub const TOE_REST_HEIGHT: f32 = 4.2;
pub const CONTACT_MAX_HEIGHT_ANKLE: f32 = 13.5;
pub const CONTACT_MAX_HEIGHT_TOE: f32 = 6.5;

/// Where the root starts when decoding: position on the ground and heading.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RootStart {
    pub position: Vec3,
    pub yaw: f32,
}

/// The frame-wise feature matrix of one clip, `frames × FEATURE_DIM`, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    pub data: Vec<f32>,
    pub frames: usize,
}

impl Features {
    pub fn row(&self, f: usize) -> &[f32] {
        &self.data[f * FEATURE_DIM..(f + 1) * FEATURE_DIM]
    }

    pub fn row_mut(&mut self, f: usize) -> &mut [f32] {
        &mut self.data[f * FEATURE_DIM..(f + 1) * FEATURE_DIM]
    }
}

#[derive(Debug, thiserror::Error)]
pub enum FeatureError {
    #[error("the motion is on a {0}-joint skeleton, not the 21-joint model skeleton (retarget it first)")]
    WrongSkeleton(usize),
    #[error("the motion has no frames")]
    Empty,
    #[error("feature row {0} has a value that is not a finite number")]
    NotFinite(usize),
    #[error("feature matrix has {0} values, not a multiple of {FEATURE_DIM}")]
    BadShape(usize),
}

pub fn rot_to_6d(q: Quat) -> [f32; 6] {
    let m = Mat3::from_quat(q);
    [
        m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z,
    ]
}

/// Gram-Schmidt back to a rotation; any 6 numbers give a valid rotation (degenerate input → identity).
pub fn rot_from_6d(v: &[f32]) -> Quat {
    let a = Vec3::new(v[0], v[1], v[2]);
    let b = Vec3::new(v[3], v[4], v[5]);
    let x = a.try_normalize().unwrap_or(Vec3::X);
    let b = b - x * x.dot(b);
    let y = b
        .try_normalize()
        .unwrap_or_else(|| x.any_orthonormal_vector());
    let z = x.cross(y);
    Quat::from_mat3(&Mat3::from_cols(x, y, z)).normalize()
}

/// The Hips-local vector from the right hip to the left hip: its world image gives the pelvis's facing.
fn hips_across_local() -> Vec3 {
    let sk = rig::skeleton();
    (sk.joints[rig::UPPER_LEG_L].offset - sk.joints[rig::UPPER_LEG_R].offset).normalize()
}

/// Heading (radians about +Y, 0 = facing +Z) of a pelvis world rotation; `fallback` when it is degenerate.
pub fn facing_yaw(hips_world: Quat, fallback: f32) -> f32 {
    let across = hips_world * hips_across_local();
    let fwd = across.cross(Vec3::Y);
    let flat = Vec3::new(fwd.x, 0.0, fwd.z);
    if flat.length_squared() < 1e-8 {
        return fallback;
    }
    flat.x.atan2(flat.z)
}

fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f32::consts::PI {
        a -= two_pi;
    } else if a < -std::f32::consts::PI {
        a += two_pi;
    }
    a
}

/// Per-frame foot contacts (left, right) from ankle and toe heights and speeds.
pub fn foot_contacts(positions: &[Vec3], frames: usize) -> Vec<[bool; 2]> {
    let at = |f: usize, j: usize| positions[f * NUM_JOINTS + j];
    let planted = |f: usize, j: usize, max_h: f32| {
        let p = at(f, j);
        let g = if f + 1 < frames {
            at(f + 1, j)
        } else if f > 0 {
            at(f - 1, j)
        } else {
            p
        };
        p.y < max_h && (g - p).length() < CONTACT_MAX_SPEED
    };
    (0..frames)
        .map(|f| {
            let side = |ankle, toe| {
                planted(f, ankle, CONTACT_MAX_HEIGHT_ANKLE)
                    || planted(f, toe, CONTACT_MAX_HEIGHT_TOE)
            };
            [
                side(rig::FOOT_L, rig::TOES_L),
                side(rig::FOOT_R, rig::TOES_R),
            ]
        })
        .collect()
}

/// Encode a model-skeleton motion (30 fps expected) into features.
pub fn encode(motion: &Motion) -> Result<Features, FeatureError> {
    if motion.num_joints() != NUM_JOINTS {
        return Err(FeatureError::WrongSkeleton(motion.num_joints()));
    }
    let n = motion.num_frames();
    if n == 0 {
        return Err(FeatureError::Empty);
    }
    let parents = motion.parents();
    let mut pose = WorldPose::default();
    let mut hips_pos = Vec::with_capacity(n);
    let mut yaw = Vec::with_capacity(n);
    let mut positions = Vec::with_capacity(n * NUM_JOINTS);
    let mut last_yaw = 0.0;
    for f in 0..n {
        world_pose(
            &parents,
            motion.rotations(f),
            motion.translations(f),
            &mut pose,
        );
        hips_pos.push(pose.positions[rig::HIPS]);
        last_yaw = facing_yaw(pose.rotations[rig::HIPS], last_yaw);
        yaw.push(last_yaw);
        positions.extend_from_slice(&pose.positions);
    }
    let contacts = foot_contacts(&positions, n);
    let root_pos = |f: usize| Vec3::new(hips_pos[f].x, 0.0, hips_pos[f].z);
    let mut out = Features {
        data: vec![0.0; n * FEATURE_DIM],
        frames: n,
    };
    for f in 0..n {
        // Forward differences; the last frame repeats the previous one (or is still for 1-frame clips).
        let (from, to) = if f + 1 < n {
            (f, f + 1)
        } else if n > 1 {
            (f - 1, f)
        } else {
            (f, f)
        };
        let inv_root = Quat::from_rotation_y(yaw[f]).inverse();
        let inv_from = Quat::from_rotation_y(yaw[from]).inverse();
        let ang = wrap_angle(yaw[to] - yaw[from]);
        let vel = inv_from * (root_pos(to) - root_pos(from));
        let hip = inv_root * (hips_pos[f] - root_pos(f));
        let row = out.row_mut(f);
        row[ROOT_ANG_VEL] = ang;
        row[ROOT_LIN_VEL] = vel.x;
        row[ROOT_LIN_VEL + 1] = vel.z;
        row[HIP_POS..HIP_POS + 3].copy_from_slice(&hip.to_array());
        let rots = motion.rotations(f);
        for j in 0..NUM_JOINTS {
            let q = if j == rig::HIPS {
                inv_root * rots[j]
            } else {
                rots[j]
            };
            row[ROTATIONS + 6 * j..ROTATIONS + 6 * j + 6].copy_from_slice(&rot_to_6d(q));
        }
        row[CONTACTS] = contacts[f][0] as u8 as f32;
        row[CONTACTS + 1] = contacts[f][1] as u8 as f32;
    }
    Ok(out)
}

/// Decode features into a model-skeleton motion at `fps`, integrating the root from `start`.
pub fn decode(features: &Features, fps: f32, start: RootStart) -> Result<Motion, FeatureError> {
    if features.data.len() != features.frames * FEATURE_DIM {
        return Err(FeatureError::BadShape(features.data.len()));
    }
    if features.frames == 0 {
        return Err(FeatureError::Empty);
    }
    if let Some(bad) = features.data.iter().position(|v| !v.is_finite()) {
        return Err(FeatureError::NotFinite(bad / FEATURE_DIM));
    }
    let mut motion = Motion::rest(rig::skeleton(), fps, features.frames);
    let mut root = Vec3::new(start.position.x, 0.0, start.position.z);
    let mut yaw = start.yaw;
    for f in 0..features.frames {
        let row = features.row(f);
        let q_root = Quat::from_rotation_y(yaw);
        let hip = Vec3::from_slice(&row[HIP_POS..HIP_POS + 3]);
        let rots = motion.rotations_mut(f);
        for (j, r) in rots.iter_mut().enumerate() {
            let q = rot_from_6d(&row[ROTATIONS + 6 * j..ROTATIONS + 6 * j + 6]);
            *r = if j == rig::HIPS {
                (q_root * q).normalize()
            } else {
                q
            };
        }
        motion.translations_mut(f)[rig::HIPS] = root + q_root * hip;
        let vel = Vec3::new(row[ROOT_LIN_VEL], 0.0, row[ROOT_LIN_VEL + 1]);
        root += q_root * vel;
        yaw = wrap_angle(yaw + row[ROOT_ANG_VEL]);
    }
    Ok(motion)
}

/// The root (ground projection and heading) at frame `f`, to decode a clip back in place.
pub fn root_start(motion: &Motion, frame: usize) -> RootStart {
    let pose = motion.world_pose(frame);
    let h = pose.positions[rig::HIPS];
    RootStart {
        position: Vec3::new(h.x, 0.0, h.z),
        yaw: facing_yaw(pose.rotations[rig::HIPS], 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_d_round_trip() {
        for i in 0..50 {
            let axis = Vec3::new((i as f32 * 0.7).sin(), 1.0, (i as f32 * 1.3).cos()).normalize();
            let q = Quat::from_axis_angle(axis, i as f32 * 0.37 - 8.0);
            let back = rot_from_6d(&rot_to_6d(q));
            assert!(q.dot(back).abs() > 1.0 - 1e-6);
        }
    }

    #[test]
    fn degenerate_6d_is_a_rotation() {
        let q = rot_from_6d(&[0.0; 6]);
        assert!((q.length() - 1.0).abs() < 1e-6);
        let q = rot_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        assert!((q.length() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn dimension_is_134() {
        assert_eq!(FEATURE_DIM, 134);
    }
}
