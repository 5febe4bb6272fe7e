//! The VAE's kinematic terms: differentiable forward kinematics from the feature vector, so the decoder
//! is trained on what skating and jitter are made of (the foot's velocity in the world, every joint's
//! velocity and acceleration), not only on the per-channel feature error, which lets small rotation and
//! root-velocity errors add up along each chain into a slide or a frame-to-frame shake.
//!
//! A foot joint at frame f sits at `p(f)` in the root's frame (hip translation, pelvis rotation, leg
//! chain). The root moves by `v(f)` (its frame) and turns by `ω(f)`, so the joint's displacement from f
//! to f+1 in frame f's root is `v(f) + R_y(ω(f)) p(f+1) − p(f)`: local in time, no integration.

use crate::motion::features::{CONTACTS, HIP_POS, ROOT_ANG_VEL, ROOT_LIN_VEL, ROTATIONS};
use crate::motion::rig;
use candle_core::{Result, Tensor, D};

/// The 6D rotation at feature column `col` as its three matrix columns, each `(B, T, 3)`.
fn rotation(raw: &Tensor, col: usize) -> Result<[Tensor; 3]> {
    let norm = |v: &Tensor| -> Result<Tensor> {
        v.broadcast_div(&(v.sqr()?.sum_keepdim(D::Minus1)? + 1e-8)?.sqrt()?)
    };
    let x = norm(&raw.narrow(2, col, 3)?)?;
    let b = raw.narrow(2, col + 3, 3)?;
    let y = norm(&(&b - x.broadcast_mul(&(&x * &b)?.sum_keepdim(D::Minus1)?)?)?)?;
    let c = |t: &Tensor, i: usize| t.narrow(2, i, 1);
    let z = Tensor::cat(
        &[
            ((c(&x, 1)? * c(&y, 2)?)? - (c(&x, 2)? * c(&y, 1)?)?)?,
            ((c(&x, 2)? * c(&y, 0)?)? - (c(&x, 0)? * c(&y, 2)?)?)?,
            ((c(&x, 0)? * c(&y, 1)?)? - (c(&x, 1)? * c(&y, 0)?)?)?,
        ],
        2,
    )?;
    Ok([x, y, z])
}

/// `R v + offset` for a per-frame vector `v` `(B, T, 3)`.
fn apply(r: &[Tensor; 3], v: &Tensor, offset: glam::Vec3) -> Result<Tensor> {
    let mut out = r[0].broadcast_mul(&v.narrow(2, 0, 1)?)?;
    out = (out + r[1].broadcast_mul(&v.narrow(2, 1, 1)?)?)?;
    out = (out + r[2].broadcast_mul(&v.narrow(2, 2, 1)?)?)?;
    out.broadcast_add(&Tensor::new(&offset.to_array(), v.device())?)
}

/// `R o + offset` for a constant vector `o`.
fn apply_const(r: &[Tensor; 3], o: glam::Vec3, offset: glam::Vec3) -> Result<Tensor> {
    let out = (((&r[0] * o.x as f64)? + (&r[1] * o.y as f64)?)? + (&r[2] * o.z as f64)?)?;
    out.broadcast_add(&Tensor::new(&offset.to_array(), r[0].device())?)
}

/// Ankle and toe positions of both legs in the root's frame, `(B, T, 4, 3)` in the order ankle L, toe L,
/// ankle R, toe R, from unnormalized features `(B, T, 134)`.
pub fn foot_positions(raw: &Tensor) -> Result<Tensor> {
    let sk = rig::skeleton();
    let off = |j: usize| sk.joints[j].offset;
    let rot = |j: usize| rotation(raw, ROTATIONS + 6 * j);
    let hips = rot(rig::HIPS)?;
    let hip = raw.narrow(2, HIP_POS, 3)?;
    let mut out = Vec::with_capacity(4);
    for (up, low, foot, toes) in [
        (rig::UPPER_LEG_L, rig::LOWER_LEG_L, rig::FOOT_L, rig::TOES_L),
        (rig::UPPER_LEG_R, rig::LOWER_LEG_R, rig::FOOT_R, rig::TOES_R),
    ] {
        let (r_up, r_low, r_foot) = (rot(up)?, rot(low)?, rot(foot)?);
        let ankle = apply_const(&r_low, off(foot), off(low))?;
        let ankle = apply(&r_up, &ankle, off(up))?;
        out.push((apply(&hips, &ankle, glam::Vec3::ZERO)? + &hip)?);
        let toe = apply_const(&r_foot, off(toes), off(foot))?;
        let toe = apply(&r_low, &toe, off(low))?;
        let toe = apply(&r_up, &toe, off(up))?;
        out.push((apply(&hips, &toe, glam::Vec3::ZERO)? + &hip)?);
    }
    Tensor::stack(&out, 2)
}

/// `R_y(w) v` for per-frame angles `w` `(B, T, 1, 1)` and vectors `v` `(B, T, J, 3)`.
fn turn_y(w: &Tensor, v: &Tensor) -> Result<Tensor> {
    let (c, s) = (w.cos()?, w.sin()?);
    let (x, y, z) = (v.narrow(3, 0, 1)?, v.narrow(3, 1, 1)?, v.narrow(3, 2, 1)?);
    let rx = (c.broadcast_mul(&x)? + s.broadcast_mul(&z)?)?;
    let rz = (c.broadcast_mul(&z)? - s.broadcast_mul(&x)?)?;
    Tensor::cat(&[rx, y, rz], 3)
}

/// Per-frame displacement, frame f → f+1 in frame f's root (cm per frame), `(B, T−1, J, 3)`, of joints
/// whose positions in the root's frame are `p` `(B, T, J, 3)`, from unnormalized features `raw`.
pub fn displacements(raw: &Tensor, p: &Tensor) -> Result<Tensor> {
    let t = raw.dim(1)?;
    let (now, next) = (p.narrow(1, 0, t - 1)?, p.narrow(1, 1, t - 1)?);
    let head = raw.narrow(1, 0, t - 1)?;
    let w = head.narrow(2, ROOT_ANG_VEL, 1)?.unsqueeze(3)?;
    let moved = turn_y(&w, &next)?;
    let v = Tensor::cat(
        &[
            head.narrow(2, ROOT_LIN_VEL, 1)?,
            Tensor::zeros_like(&head.narrow(2, ROOT_LIN_VEL, 1)?)?,
            head.narrow(2, ROOT_LIN_VEL + 1, 1)?,
        ],
        2,
    )?
    .unsqueeze(2)?;
    moved.broadcast_add(&v)? - now
}

/// Per-frame change of displacement (cm per frame²), `(B, T−2, J, 3)`: displacement f+1 turned into
/// frame f's root minus displacement f.
pub fn accelerations(raw: &Tensor, d: &Tensor) -> Result<Tensor> {
    let n = d.dim(1)?;
    let w = raw
        .narrow(1, 0, n - 1)?
        .narrow(2, ROOT_ANG_VEL, 1)?
        .unsqueeze(3)?;
    turn_y(&w, &d.narrow(1, 1, n - 1)?)? - d.narrow(1, 0, n - 1)?
}

/// Per-frame displacement of the four foot joints, frame f → f+1 in frame f's root (cm per frame),
/// `(B, T−1, 4, 3)`.
pub fn foot_velocities(raw: &Tensor) -> Result<Tensor> {
    displacements(raw, &foot_positions(raw)?)
}

/// Every joint's position in the root's frame, `(B, T, 21, 3)`, from unnormalized features
/// `(B, T, 134)`: forward kinematics down the rig's tree.
pub fn joint_positions(raw: &Tensor) -> Result<Tensor> {
    let sk = rig::skeleton();
    let n = sk.joints.len();
    let mut world_rot: Vec<Option<[Tensor; 3]>> = vec![None; n];
    let mut pos: Vec<Tensor> = Vec::with_capacity(n);
    let has_children: Vec<bool> = (0..n)
        .map(|j| sk.joints.iter().any(|c| c.parent == Some(j)))
        .collect();
    for (j, joint) in sk.joints.iter().enumerate() {
        let local = rotation(raw, ROTATIONS + 6 * j)?;
        let (p, r) = match joint.parent {
            None => (raw.narrow(2, HIP_POS, 3)?, local),
            Some(par) => {
                let pr = world_rot[par].as_ref().expect("parents come first");
                let p = (apply_const(pr, joint.offset, glam::Vec3::ZERO)? + &pos[par])?;
                let r = if has_children[j] {
                    let col = |k: usize| apply(pr, &local[k], glam::Vec3::ZERO);
                    [col(0)?, col(1)?, col(2)?]
                } else {
                    local
                };
                (p, r)
            }
        };
        pos.push(p);
        if has_children[j] {
            world_rot[j] = Some(r);
        }
    }
    Tensor::stack(&pos, 2)
}

/// Weights of the whole-body kinematic terms of the VAE loss ([`kinematic_loss`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct KinematicWeights {
    /// Squared error of joint positions in the root's frame (cm²).
    pub position: f64,
    /// Squared error of joint displacements per frame (cm² per frame²).
    pub velocity: f64,
    /// Squared error of the change of displacement per frame (cm² per frame⁴): what frame-to-frame
    /// jitter is made of, and what the per-channel feature error barely sees.
    pub acceleration: f64,
}

impl KinematicWeights {
    pub fn any(&self) -> bool {
        self.position > 0.0 || self.velocity > 0.0 || self.acceleration > 0.0
    }
}

/// The whole-body kinematic terms from normalized reconstruction `rec` and target `x` `(B, T, 134)`:
/// joint positions, velocities and accelerations through forward kinematics, each against the
/// target's, weighted by `w`.
pub fn kinematic_loss(
    rec: &Tensor,
    x: &Tensor,
    mean: &Tensor,
    std: &Tensor,
    w: KinematicWeights,
) -> Result<Tensor> {
    let unnorm = |t: &Tensor| t.broadcast_mul(std)?.broadcast_add(mean);
    let (raw_rec, raw_x) = (unnorm(rec)?, unnorm(x)?);
    let (p_rec, p_x) = (
        joint_positions(&raw_rec)?,
        joint_positions(&raw_x)?.detach(),
    );
    let (d_rec, d_x) = (
        displacements(&raw_rec, &p_rec)?,
        displacements(&raw_x, &p_x)?.detach(),
    );
    let (a_rec, a_x) = (
        accelerations(&raw_rec, &d_rec)?,
        accelerations(&raw_x, &d_x)?.detach(),
    );
    let mse = |a: &Tensor, b: &Tensor| (a - b)?.sqr()?.mean_all();
    let mut loss = (mse(&p_rec, &p_x)? * w.position)?;
    loss = (loss + (mse(&d_rec, &d_x)? * w.velocity)?)?;
    loss + (mse(&a_rec, &a_x)? * w.acceleration)?
}

/// Scale of the foot terms: a velocity error of this many cm per frame costs as much as one unit of
/// normalized feature error. Skating is judged at 2.5 cm per frame.
pub const FOOT_SPEED_SCALE: f64 = 1.0;

/// The foot terms of the VAE loss from normalized reconstruction `rec` and target `x` `(B, T, 134)`:
/// the mean squared error of the four foot joints' velocities, plus the squared horizontal speed of each
/// foot's joints while the target marks that foot as planted (contact consistency).
pub fn foot_loss(rec: &Tensor, x: &Tensor, mean: &Tensor, std: &Tensor) -> Result<Tensor> {
    let unnorm = |t: &Tensor| t.broadcast_mul(std)?.broadcast_add(mean);
    let (raw_rec, raw_x) = (unnorm(rec)?, unnorm(x)?);
    let v_rec = foot_velocities(&raw_rec)?;
    let v_x = foot_velocities(&raw_x)?.detach();
    let scale = FOOT_SPEED_SCALE * FOOT_SPEED_SCALE;
    let vel = ((&v_rec - &v_x)?.sqr()?.mean_all()? / scale)?;
    let t = x.dim(1)?;
    // Contacts (left, right) of the target, one per joint pair: (B, T−1, 4, 1).
    let contact = raw_x.narrow(1, 0, t - 1)?.narrow(2, CONTACTS, 2)?.detach();
    let contact = contact
        .unsqueeze(3)?
        .repeat((1, 1, 1, 2))?
        .reshape((x.dim(0)?, t - 1, 4, 1))?;
    let horizontal = (v_rec.narrow(3, 0, 1)?.sqr()? + v_rec.narrow(3, 2, 1)?.sqr()?)?;
    let planted = ((horizontal * contact)?.mean_all()? / scale)?;
    vel + planted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{features, Motion};
    use candle_core::Device;

    /// A walking-like motion: the hips travel and turn while the legs swing.
    fn moving() -> Motion {
        let sk = rig::skeleton();
        let mut m = Motion::rest(sk, 30.0, 12);
        for f in 0..12 {
            let a = f as f32 * 0.2;
            m.translations_mut(f)[rig::HIPS] = glam::Vec3::new(3.0 * f as f32, 90.0, 1.5 * a);
            let r = m.rotations_mut(f);
            r[rig::HIPS] = glam::Quat::from_rotation_y(0.05 * f as f32)
                * glam::Quat::from_rotation_z(0.1 * a.sin());
            r[rig::UPPER_LEG_L] = glam::Quat::from_rotation_z(0.4 * a.sin());
            r[rig::LOWER_LEG_L] = glam::Quat::from_rotation_z(0.3 * a.cos());
            r[rig::FOOT_R] = glam::Quat::from_rotation_x(0.2 * a);
            r[rig::UPPER_LEG_R] = glam::Quat::from_rotation_y(-0.3 * a.cos());
        }
        m
    }

    #[test]
    fn velocities_match_world_positions() {
        let m = moving();
        let f = features::encode(&m).unwrap();
        let dev = Device::Cpu;
        let raw =
            Tensor::from_vec(f.data.clone(), (1, f.frames, features::FEATURE_DIM), &dev).unwrap();
        let v = foot_velocities(&raw).unwrap();
        let v: Vec<f32> = v.flatten_all().unwrap().to_vec1().unwrap();
        // Decoding integrates the root exactly, so world displacement in frame f's root must agree.
        let dec = features::decode(&f, 30.0, features::root_start(&m, 0)).unwrap();
        let p = dec.world_positions();
        let nj = dec.num_joints();
        let joints = [rig::FOOT_L, rig::TOES_L, rig::FOOT_R, rig::TOES_R];
        let mut worst = 0f32;
        for fr in 0..f.frames - 1 {
            let yaw = features::facing_yaw(dec.world_pose(fr).rotations[rig::HIPS], 0.0);
            let inv = glam::Quat::from_rotation_y(yaw).inverse();
            for (k, &j) in joints.iter().enumerate() {
                let d = inv * (p[(fr + 1) * nj + j] - p[fr * nj + j]);
                let got = glam::Vec3::from_slice(&v[(fr * 4 + k) * 3..(fr * 4 + k) * 3 + 3]);
                worst = worst.max((d - got).length());
            }
        }
        assert!(worst < 1e-3, "foot velocity off by {worst} cm");
    }

    #[test]
    fn loss_is_zero_on_the_target_and_grows_with_a_slide() {
        let m = moving();
        let f = features::encode(&m).unwrap();
        let dev = Device::Cpu;
        let x =
            Tensor::from_vec(f.data.clone(), (1, f.frames, features::FEATURE_DIM), &dev).unwrap();
        let (mean, std) = (
            Tensor::zeros(features::FEATURE_DIM, candle_core::DType::F32, &dev).unwrap(),
            Tensor::ones(features::FEATURE_DIM, candle_core::DType::F32, &dev).unwrap(),
        );
        let zero: f32 = foot_loss(&x, &x, &mean, &std).unwrap().to_scalar().unwrap();
        assert!(zero.abs() < 1e-6, "{zero}");
        let mut slid = f.data.clone();
        for r in 0..f.frames {
            slid[r * features::FEATURE_DIM + ROOT_LIN_VEL] += 2.0;
        }
        let y = Tensor::from_vec(slid, (1, f.frames, features::FEATURE_DIM), &dev).unwrap();
        let l: f32 = foot_loss(&y, &x, &mean, &std).unwrap().to_scalar().unwrap();
        // Every joint moves 2 cm/frame more along x: squared error 4 on one of three axes, plus the
        // planted frames' speed.
        assert!(l > 4.0 / 3.0 - 1e-3, "{l}");
    }
}
