//! Retargeting skeletons built in code: a Mixamo rig (namespace prefix, T-pose rest, three spine
//! joints), missing joints, a Z-up copy, name aliases and resampling.

use flexmogen::io::retarget::{self, classify_name, Kind, Side};
use flexmogen::motion::{rig, Joint, Motion, Skeleton};
use glam::{Quat, Vec3};
use std::path::Path;

/// (name, parent, offset) of a Mixamo-style rig in centimetres, T-pose, facing +Z, left = +X.
pub(crate) fn mixamo_joints() -> Vec<(&'static str, Option<&'static str>, [f32; 3])> {
    let mut v = vec![
        ("Hips", None, [0.0, 100.0, 0.0]),
        ("Spine", Some("Hips"), [0.0, 10.0, 0.0]),
        ("Spine1", Some("Spine"), [0.0, 11.0, 0.0]),
        ("Spine2", Some("Spine1"), [0.0, 12.0, 0.0]),
        ("Neck", Some("Spine2"), [0.0, 15.0, 0.0]),
        ("Head", Some("Neck"), [0.0, 10.0, 1.0]),
    ];
    for (side, sx) in [("Left", 1.0f32), ("Right", -1.0)] {
        let leak = |s: &str| -> &'static str { Box::leak(format!("{side}{s}").into_boxed_str()) };
        v.extend([
            (leak("Shoulder"), Some("Spine2"), [6.0 * sx, 11.0, 0.0]),
            (leak("Arm"), Some(leak("Shoulder")), [12.0 * sx, 0.0, 0.0]),
            (leak("ForeArm"), Some(leak("Arm")), [27.0 * sx, 0.0, 0.0]),
            (leak("Hand"), Some(leak("ForeArm")), [25.0 * sx, 0.0, 0.0]),
            (
                leak("HandMiddle1"),
                Some(leak("Hand")),
                [9.0 * sx, 0.0, 0.0],
            ),
            (leak("UpLeg"), Some("Hips"), [9.0 * sx, -6.0, 0.0]),
            (leak("Leg"), Some(leak("UpLeg")), [0.0, -44.0, 0.0]),
            (leak("Foot"), Some(leak("Leg")), [0.0, -42.0, -1.0]),
            (leak("ToeBase"), Some(leak("Foot")), [0.0, -6.0, 13.0]),
        ]);
    }
    v
}

pub(crate) fn skeleton_from(joints: &[(&str, Option<&str>, [f32; 3])], prefix: &str) -> Skeleton {
    let names: Vec<&str> = joints.iter().map(|j| j.0).collect();
    Skeleton {
        joints: joints
            .iter()
            .map(|&(name, parent, o)| Joint {
                name: format!("{prefix}{name}"),
                parent: parent.map(|p| names.iter().position(|&n| n == p).unwrap()),
                offset: Vec3::from_array(o),
                end_site: None,
            })
            .collect(),
    }
}

/// Two frames: the T-pose, then a pose with every joint rotated.
fn animated(sk: Skeleton) -> Motion {
    let mut m = Motion::rest(sk, 60.0, 2);
    let n = m.num_joints();
    for j in 0..n {
        let axis = Vec3::new(1.0 + j as f32, 2.0 - j as f32 * 0.3, 0.5).normalize();
        m.rotations_mut(1)[j] = Quat::from_axis_angle(axis, 0.3 + 0.05 * j as f32);
    }
    m.translations_mut(1)[0] += Vec3::new(5.0, -3.0, 20.0);
    m
}

fn model_dir(w: &[Vec3], a: usize, b: usize) -> Vec3 {
    (w[b] - w[a]).normalize()
}

#[test]
fn mixamo_rig_converts() {
    let sk = skeleton_from(&mixamo_joints(), "mixamorig:");
    let src = animated(sk);
    let out = retarget::retarget(Path::new("mixamo.bvh"), &src).unwrap();
    let r = &out.report;
    let got = |m: &str| {
        r.mapping
            .iter()
            .find(|e| e.model == m)
            .and_then(|e| e.source.clone())
            .unwrap()
    };
    assert_eq!(got("Spine"), "mixamorig:Spine");
    assert_eq!(got("Chest"), "mixamorig:Spine2");
    assert_eq!(got("Shoulder_L"), "mixamorig:LeftShoulder");
    assert_eq!(got("UpperArm_R"), "mixamorig:RightArm");
    assert_eq!(got("UpperLeg_L"), "mixamorig:LeftUpLeg");
    assert_eq!(got("LowerLeg_L"), "mixamorig:LeftLeg");
    assert_eq!(got("Toes_R"), "mixamorig:RightToeBase");
    assert_eq!(r.skipped, vec!["mixamorig:Spine1".to_string()]);
    assert!(r.filled.is_empty());
    assert_eq!(r.up_axis, "+Y");
    assert!((r.scale - 80.06651 / 86.0).abs() < 1e-3);
    // 60 fps, 2 frames (1/60 s) → one frame at 30 fps.
    assert_eq!(out.motion.num_frames(), 1);

    // Frame 0 (the rest pose) comes out as the model's reference T-pose: arms along ±X, legs down,
    // feet forward.
    let w = out.motion.world_pose(0).positions;
    let close = |a: Vec3, b: Vec3| a.dot(b) > (2f32).to_radians().cos();
    assert!(close(model_dir(&w, 6, 7), Vec3::X));
    assert!(close(model_dir(&w, 10, 11), -Vec3::X));
    assert!(close(model_dir(&w, 13, 14), -Vec3::Y));
    assert!(close(model_dir(&w, 14, 15), -Vec3::Y));
    assert!(close(model_dir(&w, 2, 3), Vec3::Y));
    assert!(model_dir(&w, 15, 16).z > 0.8);
}

#[test]
fn mixamo_bone_directions_follow_the_source() {
    let joints = mixamo_joints();
    let sk = skeleton_from(&joints, "mixamorig:");
    let mut src = animated(sk);
    src.fps = 30.0;
    let out = retarget::retarget(Path::new("mixamo.bvh"), &src).unwrap();
    let ws = src.world_pose(1).positions;
    let wt = out.motion.world_pose(1).positions;
    let s = |n: &str| src.skeleton.index_of(&format!("mixamorig:{n}")).unwrap();
    let pairs = [
        ((6, 7), ("LeftArm", "LeftForeArm")),
        ((7, 8), ("LeftForeArm", "LeftHand")),
        ((10, 11), ("RightArm", "RightForeArm")),
        ((13, 14), ("LeftUpLeg", "LeftLeg")),
        ((18, 19), ("RightLeg", "RightFoot")),
        ((3, 4), ("Neck", "Head")),
    ];
    for ((ta, tb), (sa, sb)) in pairs {
        let dt = model_dir(&wt, ta, tb);
        let ds = (ws[s(sb)] - ws[s(sa)]).normalize();
        let err = dt.dot(ds).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(err < 0.05, "{sa}->{sb}: {err}°");
    }
    // The hip-joint midpoint follows the scaled source.
    let scale = out.report.scale;
    let mid_s = 0.5 * (ws[s("LeftUpLeg")] + ws[s("RightUpLeg")]) * scale;
    let mid_t = 0.5 * (wt[13] + wt[17]);
    assert!((mid_s - mid_t).length() < 1e-3);
}

#[test]
fn missing_essential_joints_are_listed() {
    let mut joints = mixamo_joints();
    joints.retain(|j| j.0 != "LeftHand" && j.0 != "LeftHandMiddle1" && j.0 != "RightUpLeg");
    for j in joints.iter_mut() {
        if j.0 == "RightLeg" {
            j.1 = Some("Hips");
        }
    }
    let src = animated(skeleton_from(&joints, "mixamorig:"));
    let err = retarget::retarget(Path::new("broken.bvh"), &src)
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("broken.bvh: "), "{err}");
    assert!(err.contains("Hand_L"), "{err}");
    assert!(err.contains("UpperLeg_R"), "{err}");
    assert!(
        !err.contains("Hand_R") && !err.contains("UpperLeg_L"),
        "{err}"
    );
}

#[test]
fn optional_joints_are_filled() {
    let mut joints = mixamo_joints();
    joints.retain(|j| !matches!(j.0, "Neck" | "LeftToeBase" | "RightShoulder"));
    for j in joints.iter_mut() {
        match j.0 {
            "Head" => j.1 = Some("Spine2"),
            "RightArm" => j.1 = Some("Spine2"),
            _ => {}
        }
    }
    let src = animated(skeleton_from(&joints, ""));
    let out = retarget::retarget(Path::new("partial.bvh"), &src).unwrap();
    assert_eq!(out.report.filled, vec!["Neck", "Shoulder_R", "Toes_L"]);
    // Filled joints keep their reference relation to the parent.
    let refl = retarget::reference_local_rotations();
    for j in [3, 9, 16] {
        assert!(out.motion.rotations(0)[j].dot(refl[j]).abs() > 1.0 - 1e-6);
    }
}

#[test]
fn z_up_source_gives_the_same_result() {
    let joints = mixamo_joints();
    let src = animated(skeleton_from(&joints, ""));
    let r = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2); // +Y → +Z
    let mut zsk = src.skeleton.clone();
    for j in zsk.joints.iter_mut() {
        j.offset = r * j.offset;
    }
    let mut z = Motion::rest(zsk, src.fps, src.num_frames());
    for f in 0..src.num_frames() {
        for j in 0..src.num_joints() {
            z.rotations_mut(f)[j] = r * src.rotations(f)[j] * r.inverse();
            z.translations_mut(f)[j] = r * src.translations(f)[j];
        }
    }
    let a = retarget::retarget(Path::new("y.bvh"), &src).unwrap();
    let b = retarget::retarget(Path::new("z.bvh"), &z).unwrap();
    assert_eq!(b.report.up_axis, "+Z");
    let (wa, wb) = (a.motion.world_positions(), b.motion.world_positions());
    for (p, q) in wa.iter().zip(&wb) {
        assert!((*p - *q).length() < 1e-3, "{p} vs {q}");
    }
}

#[test]
fn bandai_named_rig_with_t_pose_rest_is_not_taken_for_the_model_line() {
    // Model joint names, but T-pose offsets: the zero pose is a natural pose, so no model convention.
    let names = [
        ("Hips", "Hips"),
        ("Spine", "Spine"),
        ("Spine2", "Chest"),
        ("Neck", "Neck"),
        ("Head", "Head"),
        ("LeftShoulder", "Shoulder_L"),
        ("LeftArm", "UpperArm_L"),
        ("LeftForeArm", "LowerArm_L"),
        ("LeftHand", "Hand_L"),
        ("RightShoulder", "Shoulder_R"),
        ("RightArm", "UpperArm_R"),
        ("RightForeArm", "LowerArm_R"),
        ("RightHand", "Hand_R"),
        ("LeftUpLeg", "UpperLeg_L"),
        ("LeftLeg", "LowerLeg_L"),
        ("LeftFoot", "Foot_L"),
        ("LeftToeBase", "Toes_L"),
        ("RightUpLeg", "UpperLeg_R"),
        ("RightLeg", "LowerLeg_R"),
        ("RightFoot", "Foot_R"),
        ("RightToeBase", "Toes_R"),
    ];
    let rename = |n: &str| {
        names
            .iter()
            .find(|p| p.0 == n)
            .map_or(n, |p| p.1)
            .to_string()
    };
    let mut joints = mixamo_joints();
    joints.retain(|j| j.0 != "Spine1" && !j.0.contains("Middle"));
    for j in joints.iter_mut() {
        if j.0 == "Spine2" {
            j.1 = Some("Spine");
        }
    }
    let mut sk = skeleton_from(&joints, "");
    for j in sk.joints.iter_mut() {
        j.name = rename(&j.name);
    }
    let out = retarget::retarget(Path::new("tpose.bvh"), &Motion::rest(sk, 30.0, 3)).unwrap();
    assert_eq!(out.report.reference, "source zero pose");
    let w = out.motion.world_pose(0).positions;
    assert!(model_dir(&w, 6, 7).dot(Vec3::X) > 0.99);
}

#[test]
fn degenerate_rest_pose_is_an_error() {
    // Left leg pointing up in the zero pose, under non-model names: twist cannot be matched.
    let mut joints = mixamo_joints();
    for j in joints.iter_mut() {
        if j.0 == "LeftLeg" || j.0 == "LeftFoot" {
            j.2[1] = -j.2[1];
        }
    }
    let err = retarget::retarget(Path::new("odd.bvh"), &animated(skeleton_from(&joints, "")))
        .unwrap_err()
        .to_string();
    assert!(err.contains("LeftUpLeg") && err.contains("T-pose"), "{err}");
}

#[test]
fn name_aliases() {
    let l = Some(Side::Left);
    let r = Some(Side::Right);
    type Want = Option<(Kind, Option<Side>)>;
    let cases: &[(&str, Want)] = &[
        ("Hips", Some((Kind::Hips, None))),
        ("pelvis", Some((Kind::Hips, None))),
        ("Bip01 Pelvis", Some((Kind::Hips, None))),
        ("mixamorig:Spine1", Some((Kind::SpineLike, None))),
        ("spine_03", Some((Kind::SpineLike, None))),
        ("lowerback", Some((Kind::SpineLike, None))),
        ("Chest2", Some((Kind::SpineLike, None))),
        ("lowerneck", Some((Kind::Neck, None))),
        ("neck_01", Some((Kind::Neck, None))),
        ("mixamorig:Head", Some((Kind::Head, None))),
        ("mixamorig:LeftUpLeg", Some((Kind::UpperLeg, l))),
        ("left_up_leg", Some((Kind::UpperLeg, l))),
        ("L_UpLeg", Some((Kind::UpperLeg, l))),
        ("UpLeg_L", Some((Kind::UpperLeg, l))),
        ("thigh_r", Some((Kind::UpperLeg, r))),
        ("thigh.L", Some((Kind::UpperLeg, l))),
        ("Bip01 R Thigh", Some((Kind::UpperLeg, r))),
        ("Character1_LeftUpLeg", Some((Kind::UpperLeg, l))),
        ("LeftHip", Some((Kind::UpperLeg, l))),
        ("UpperLeg_R", Some((Kind::UpperLeg, r))),
        ("LeftLeg", Some((Kind::LowerLeg, l))),
        ("calf_l", Some((Kind::LowerLeg, l))),
        ("RightKnee", Some((Kind::LowerLeg, r))),
        ("shin.R", Some((Kind::LowerLeg, r))),
        ("LeftAnkle", Some((Kind::Foot, l))),
        ("Foot_R", Some((Kind::Foot, r))),
        ("mixamorig:RightToeBase", Some((Kind::Toes, r))),
        ("Bip01 L Toe0", Some((Kind::Toes, l))),
        ("ball_r", Some((Kind::Toes, r))),
        ("LeftToe", Some((Kind::Toes, l))),
        ("LeftCollar", Some((Kind::Clavicle, l))),
        ("clavicle_r", Some((Kind::Clavicle, r))),
        ("mixamorig:LeftShoulder", Some((Kind::ShoulderWord, l))),
        ("Shoulder_R", Some((Kind::ShoulderWord, r))),
        ("mixamorig:LeftArm", Some((Kind::UpperArm, l))),
        ("upperarm_r", Some((Kind::UpperArm, r))),
        ("upper_arm.L", Some((Kind::UpperArm, l))),
        ("L_UpperArm", Some((Kind::UpperArm, l))),
        ("LeftForeArm", Some((Kind::LowerArm, l))),
        ("LeftElbow", Some((Kind::LowerArm, l))),
        ("lowerarm_r", Some((Kind::LowerArm, r))),
        ("LeftWrist", Some((Kind::Hand, l))),
        ("lhand", Some((Kind::Hand, l))),
        ("rhand", Some((Kind::Hand, r))),
        ("Hand_L", Some((Kind::Hand, l))),
        ("LHipJoint", None),
        ("RHipJoint", None),
        ("LFingers", None),
        ("RThumb", None),
        ("mixamorig:LeftHandIndex1", None),
        ("LeftToe_End", None),
        ("HeadTop_End", None),
        ("joint_Root", None),
        ("thigh_twist_01_l", None),
    ];
    for (name, want) in cases {
        let got = classify_name(name).map(|c| (c.kind, c.side));
        assert_eq!(got, *want, "{name}");
    }
    assert_eq!(
        retarget::normalize_name("mixamorig:Left_Up-Leg"),
        "leftupleg"
    );
}

#[test]
fn resample_is_time_based_and_keeps_the_last_frame() {
    let sk = rig::skeleton();
    let mut m = Motion::rest(sk, 120.0, 121);
    for f in 0..121 {
        m.translations_mut(f)[0] = Vec3::new(f as f32, 0.0, 0.0);
        m.rotations_mut(f)[1] = Quat::from_rotation_y(f as f32 * 0.01);
    }
    let r = retarget::resample(&m, 30.0);
    assert_eq!(r.num_frames(), 31);
    assert_eq!(r.fps, 30.0);
    for k in 0..31 {
        assert!((r.root_position(k).x - 4.0 * k as f32).abs() < 1e-4);
        let want = Quat::from_rotation_y(k as f32 * 0.04);
        assert!(r.rotations(k)[1].dot(want).abs() > 1.0 - 1e-6);
    }
    // 25 fps → 30 fps interpolates between frames.
    let mut m = Motion::rest(rig::skeleton(), 25.0, 26);
    for f in 0..26 {
        m.translations_mut(f)[0] = Vec3::new(f as f32, 0.0, 0.0);
    }
    let r = retarget::resample(&m, 30.0);
    assert_eq!(r.num_frames(), 31);
    assert!((r.root_position(1).x - 25.0 / 30.0).abs() < 1e-4);
    assert!((r.root_position(30).x - 25.0).abs() < 1e-4);
}

#[test]
fn a_clip_longer_than_an_hour_after_resampling_is_refused_before_any_allocation() {
    // Two frames at 0.0001 fps are 10,000 s apart: 300,001 frames at 30 fps.
    let mut m = animated(skeleton_from(&mixamo_joints(), "mixamorig:"));
    m.fps = 1e-4;
    let err = retarget::retarget(Path::new("slow.bvh"), &m)
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("slow.bvh: "), "{err}");
    assert!(err.contains("over the 108000-frame limit"), "{err}");
    assert_eq!(
        retarget::resampled_frames(m.num_frames(), m.fps, 30.0),
        300_001.0
    );
}
