//! Blender imports what we write: our BVH (Blender's own BVH importer) and our .glb (its glTF
//! importer) give an armature with one bone per joint, one key per frame, and bone world positions
//! equal to our FK. Needs `blender` (Debian's 3.4 works headless) with python3-numpy; set
//! FLEXMOGEN_SKIP_BLENDER=1 to skip where it is not installed.

use flexmogen::io::{bvh, gltf};
use flexmogen::motion::Motion;
use glam::Vec3;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

const FIXTURE: &str = "tests/fixtures/bandai/dataset-2_walk-turn-left_normal_001.bvh";
/// Centimetres. Blender evaluates in f32 (and the BVH text keeps 6 decimals); measured errors are
/// below 1e-4 cm, so this leaves a margin without hiding a wrong axis, unit or frame.
const TOL_CM: f32 = 1e-3;

fn blender_available() -> bool {
    if std::env::var("FLEXMOGEN_SKIP_BLENDER").as_deref() == Ok("1") {
        println!("FLEXMOGEN_SKIP_BLENDER=1: skipping the Blender import test");
        return false;
    }
    let ok = Command::new("blender")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "`blender` is not on PATH: install it (Debian/Ubuntu: `apt-get install blender python3-numpy`) \
         or set FLEXMOGEN_SKIP_BLENDER=1 to skip this test"
    );
    true
}

/// Runs tests/blender/import_check.py and returns its JSON report.
fn import_check(args: &[String]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/blender/import_check.py");
    let out = Command::new("blender")
        .args([
            "-b",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
        ])
        .arg(&script)
        .arg("--")
        .args(args)
        .output()
        .expect("could not run blender");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("IMPORT_CHECK "))
        .unwrap_or_else(|| {
            panic!(
                "import_check.py printed no report (status {}):\n{stdout}\n{}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            )
        });
    serde_json::from_str(line).unwrap()
}

/// Every joint at a few frames: `--bone NAME --frame F` pairs, Blender frame = our frame + offset.
fn queries(motion: &Motion, frames: &[usize], frame_offset: usize) -> Vec<String> {
    let mut args = Vec::new();
    for &f in frames {
        for name in motion.skeleton.names() {
            args.extend([
                "--bone".into(),
                name.to_string(),
                "--frame".into(),
                (f + frame_offset).to_string(),
            ]);
        }
    }
    args
}

/// Largest difference (cm) between Blender's bone heads and our FK, after mapping our Y-up
/// (x, y, z) to Blender's Z-up (x, -z, y) and Blender units to cm.
fn max_position_error(
    motion: &Motion,
    report: &serde_json::Value,
    frame_offset: usize,
    cm_per_unit: f32,
) -> f32 {
    let world = motion.world_positions();
    let n = motion.num_joints();
    let mut max_err = 0.0f32;
    for p in report["positions"].as_array().unwrap() {
        let bone = p["bone"].as_str().unwrap();
        let frame = p["frame"].as_u64().unwrap() as usize - frame_offset;
        let h: Vec<f32> = p["head"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        let got = Vec3::new(h[0], h[1], h[2]) * cm_per_unit;
        let w = world[frame * n + motion.skeleton.index_of(bone).unwrap()];
        let want = Vec3::new(w.x, -w.z, w.y);
        let err = (got - want).abs().max_element();
        assert!(
            err < TOL_CM,
            "{bone} at frame {frame}: Blender {got} cm, ours {want} cm"
        );
        max_err = max_err.max(err);
    }
    max_err
}

fn bone_names(report: &serde_json::Value) -> BTreeSet<String> {
    report["bone_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

#[test]
fn blender_imports_bvh_and_glb() {
    if !blender_available() {
        return;
    }
    let clip = bvh::read_file(Path::new(FIXTURE)).unwrap();
    let m = &clip.motion;
    let frames = m.num_frames();
    let check_frames = [0, frames / 2, frames - 1];
    let joints: BTreeSet<String> = m.skeleton.names().map(String::from).collect();
    let dir = tempfile::tempdir().unwrap();

    // BVH: Blender makes one bone per joint, the static joint_Root included; End Sites are not bones
    // (they only set the tail of the leaf bones), so bones = joints = 22. The importer puts our frame 0
    // on scene frame 1 (frame_start=1) and keys every frame.
    let bvh_path = dir.path().join("clip.bvh");
    bvh::write_file(&bvh_path, m, &clip.channels).unwrap();
    let mut args = vec!["--bvh".to_string(), bvh_path.display().to_string()];
    args.extend(queries(m, &check_frames, 1));
    let r = import_check(&args);
    assert_eq!(r["bone_count"], m.num_joints(), "{r}");
    assert_eq!(bone_names(&r), joints);
    assert_eq!(r["action_key_count"], frames);
    assert_eq!(
        r["action_frame_range"],
        serde_json::json!([1.0, frames as f64])
    );
    assert!((r["scene_fps"].as_f64().unwrap() - m.fps as f64).abs() < 1e-3);
    // Blender units = the file's centimetres (global_scale 1).
    let e_bvh = max_position_error(m, &r, 1, 1.0);

    // glTF: one bone per skin joint, and the skin lists every joint (the mesh node is no bone).
    // Blender's glTF importer keys time t at scene frame t·fps, so our frame k is scene frame k.
    let glb_path = dir.path().join("clip.glb");
    gltf::write_glb(&glb_path, m).unwrap();
    let mut args = vec![
        "--gltf".to_string(),
        glb_path.display().to_string(),
        "--fps".into(),
        m.fps.to_string(),
    ];
    args.extend(queries(m, &check_frames, 0));
    let r = import_check(&args);
    assert_eq!(r["bone_count"], m.num_joints(), "{r}");
    assert_eq!(bone_names(&r), joints);
    assert_eq!(r["action_key_count"], frames);
    assert_eq!(
        r["action_frame_range"],
        serde_json::json!([0.0, (frames - 1) as f64])
    );
    // glTF is in metres.
    let e_glb = max_position_error(m, &r, 0, 100.0);
    println!(
        "Blender: max bone head error, BVH import {e_bvh:.2e} cm, glb import {e_glb:.2e} cm \
         ({} joints × {} frames each)",
        m.num_joints(),
        check_frames.len()
    );
}

/// The motion put on a user's character imports onto that character's bones: a CMU rig's BVH, and a
/// GLB character's copy (its mesh and skin kept), with bone positions equal to our FK of the result.
#[test]
fn blender_imports_the_motion_on_a_character() {
    if !blender_available() {
        return;
    }
    use flexmogen::io::retarget::{self, Character};
    use flexmogen::io::MotionFormat;
    let src = bvh::read_file(Path::new(FIXTURE)).unwrap().motion;
    let model = retarget::retarget(Path::new(FIXTURE), &src)
        .unwrap()
        .motion
        .slice(0, 60);
    let dir = tempfile::tempdir().unwrap();
    let check_frames = [0, 30, 59];

    let rig = Path::new("tests/fixtures/cmu/131_01.bvh");
    let character = Character::load(rig).unwrap();
    let out = dir.path().join("on_cmu.bvh");
    let on =
        flexmogen::io::export_on_character(&out, MotionFormat::Bvh, &model, &character).unwrap();
    let mut args = vec!["--bvh".to_string(), out.display().to_string()];
    args.extend(queries(&on, &check_frames, 1));
    let r = import_check(&args);
    let names: BTreeSet<String> = character.skeleton.names().map(String::from).collect();
    assert_eq!(bone_names(&r), names, "the CMU rig's own bones");
    let e_bvh = max_position_error(&on, &r, 1, 1.0);

    let glb_rig = dir.path().join("character.glb");
    gltf::write_glb(&glb_rig, &model.slice(0, 2)).unwrap();
    let character = Character::load(&glb_rig).unwrap();
    let out = dir.path().join("on_character.glb");
    let on =
        flexmogen::io::export_on_character(&out, MotionFormat::Glb, &model, &character).unwrap();
    let mut args = vec![
        "--gltf".to_string(),
        out.display().to_string(),
        "--fps".into(),
        on.fps.to_string(),
    ];
    args.extend(queries(&on, &check_frames, 0));
    let r = import_check(&args);
    assert_eq!(r["bone_count"], on.num_joints(), "{r}");
    assert_eq!(r["action_key_count"], on.num_frames());
    let e_glb = max_position_error(&on, &r, 0, 100.0);
    println!("Blender, motion on a character: max bone head error BVH {e_bvh:.2e} cm, GLB copy {e_glb:.2e} cm");
}
