//! A Bandai (dataset 2) clip is already on the model skeleton: retargeting must be the identity up
//! to the dropped static `joint_Root`.

use flexmogen::io::{bvh, retarget};
use flexmogen::motion::rig;
use std::path::PathBuf;

fn fixtures() -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bandai");
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        .collect();
    v.sort();
    assert!(v.len() >= 6);
    v
}

#[test]
fn bandai_retarget_is_identity_on_world_positions() {
    for path in fixtures() {
        let src = bvh::read_file(&path).unwrap().motion;
        let out = retarget::retarget(&path, &src).unwrap();
        let m = &out.motion;
        assert_eq!(m.skeleton, rig::skeleton());
        assert_eq!(m.fps, 30.0);
        assert_eq!(m.num_frames(), src.num_frames());
        assert!((out.report.scale - 1.0).abs() < 1e-5);
        assert!(out.report.filled.is_empty() && out.report.skipped.is_empty());
        assert_eq!(out.report.above_root, vec!["joint_Root".to_string()]);
        let ns = src.num_joints();
        let idx: Vec<usize> = rig::joint_names()
            .map(|n| src.skeleton.index_of(n).unwrap())
            .collect();
        let (ws, wt) = (src.world_positions(), m.world_positions());
        let mut worst = 0f32;
        for f in 0..m.num_frames() {
            for (j, &s) in idx.iter().enumerate() {
                let d = (ws[f * ns + s] - wt[f * rig::NUM_JOINTS + j]).length();
                worst = worst.max(d);
            }
        }
        println!(
            "{}: max joint position error {worst:.2e} cm",
            path.display()
        );
        assert!(worst < 1e-3, "{}: {worst} cm", path.display());
    }
}

#[test]
fn bandai_reference_pose_hinges_match_the_data() {
    // The reference T-pose claims the knee hinges about the thigh's local Y; dataset 2 agrees.
    let path = fixtures()[0].clone();
    let src = bvh::read_file(&path).unwrap().motion;
    let knee = src.skeleton.index_of("LowerLeg_L").unwrap();
    let mut along_y = 0.0;
    let mut total = 0.0;
    for f in 0..src.num_frames() {
        let (axis, angle) = src.rotations(f)[knee].to_axis_angle();
        along_y += (axis.y * angle).abs();
        total += angle.abs();
    }
    assert!(along_y > 0.9 * total, "{along_y} of {total}");
}
