//! A motion on the model skeleton put onto a user's character (`io::retarget::onto`): the export has
//! the character's joints, retargeting it back gives the model motion again, and the feet slide no
//! more than on the model.

use super::retarget_synthetic::{mixamo_joints, skeleton_from};
use flexmogen::io::retarget::{self, Character, CharacterFile};
use flexmogen::io::{bvh, gltf};
use flexmogen::motion::{rig, Motion};
use glam::{Quat, Vec3};
use std::path::{Path, PathBuf};

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

/// Four seconds of a real run on the model skeleton.
fn model_run() -> Motion {
    let path = fixture("bandai/dataset-2_run_active_001.bvh");
    let src = bvh::read_file(&path).unwrap().motion;
    let m = retarget::retarget(&path, &src).unwrap().motion;
    m.slice(0, 120.min(m.num_frames()))
}

/// Largest distance between the model joints of two motions on the model skeleton, cm.
fn worst_gap(a: &Motion, b: &Motion) -> f32 {
    assert_eq!(a.num_frames(), b.num_frames());
    let (wa, wb) = (a.world_positions(), b.world_positions());
    wa.iter()
        .zip(&wb)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, f32::max)
}

fn bvh_character(name: &str, sk: flexmogen::motion::Skeleton) -> Character {
    Character {
        path: PathBuf::from(name),
        file: CharacterFile::Bvh,
        rest: vec![Quat::IDENTITY; sk.len()],
        skeleton: sk,
    }
}

/// Planted-foot slide: mean horizontal speed (cm/frame) of a joint on the frames where the model's
/// toe of that side is on the floor and nearly still, in the model's units.
fn slide(m: &Motion, joint: usize, planted: &[bool], scale: f32) -> f32 {
    let w = m.world_positions();
    let n = m.num_joints();
    let (mut sum, mut count) = (0.0, 0);
    for f in 1..m.num_frames() {
        if planted[f] {
            let d = w[f * n + joint] - w[(f - 1) * n + joint];
            sum += Vec3::new(d.x, 0.0, d.z).length() * scale;
            count += 1;
        }
    }
    sum / count.max(1) as f32
}

fn planted(m: &Motion, toe: usize) -> Vec<bool> {
    let w = m.world_positions();
    let n = rig::NUM_JOINTS;
    (0..m.num_frames())
        .map(|f| {
            f > 0
                && w[f * n + toe].y < 6.0
                && (w[f * n + toe] - w[(f - 1) * n + toe]).length() < 1.0
        })
        .collect()
}

#[test]
fn a_cmu_rig_takes_the_motion_and_gives_it_back() {
    let path = fixture("cmu/131_01.bvh");
    let character = Character::load(&path).unwrap();
    assert_eq!(character.file, CharacterFile::Bvh);
    let m = model_run();
    let out = retarget::onto(&character, &m).unwrap();
    assert_eq!(out.skeleton, character.skeleton);
    assert_eq!(out.num_frames(), m.num_frames());
    assert_eq!(out.fps, m.fps);
    // It writes as a BVH of the character's joints and reads back.
    let text = bvh::to_string(&out, &bvh::default_layout(&out.skeleton));
    let read = bvh::parse(&path, text.as_bytes()).unwrap();
    assert_eq!(
        read.motion.skeleton.names().count(),
        character.skeleton.len()
    );
    // Back onto the model skeleton: the same motion.
    let back = retarget::retarget(&path, &out).unwrap();
    let gap = worst_gap(&m, &back.motion);
    assert!(
        gap < 0.5,
        "round trip through the CMU rig moved a joint {gap} cm"
    );
    // Longer or shorter legs take proportionally longer or shorter strides: the hips travel by the
    // leg-length ratio.
    let s = back.report.scale;
    let travel_c = (out.root_position(out.num_frames() - 1) - out.root_position(0)).length();
    let travel_m = (m.root_position(m.num_frames() - 1) - m.root_position(0)).length();
    assert!((travel_c * s - travel_m).abs() < 0.02 * travel_m + 1.0);
}

#[test]
fn feet_slide_on_the_character_no_more_than_on_the_model() {
    let character = Character::load(&fixture("cmu/131_01.bvh")).unwrap();
    let path = fixture("bandai/dataset-2_walk-turn-left_normal_001.bvh");
    let src = bvh::read_file(&path).unwrap().motion;
    let m = retarget::retarget(&path, &src).unwrap().motion;
    let out = retarget::onto(&character, &m).unwrap();
    let scale = retarget::retarget(&character.path, &out)
        .unwrap()
        .report
        .scale;
    let mapped = character.mapped_joints().unwrap();
    for toe in [rig::TOES_L, rig::TOES_R] {
        let model_name = &m.skeleton.joints[toe].name;
        let name = &mapped.iter().find(|(a, _)| a == model_name).unwrap().1;
        let p = planted(&m, toe);
        assert!(
            p.iter().filter(|&&x| x).count() > 10,
            "the run has planted frames"
        );
        let on_model = slide(&m, toe, &p, 1.0);
        let j = character.skeleton.index_of(name).unwrap();
        let on_character = slide(&out, j, &p, scale);
        eprintln!(
            "{name}: slide {on_character:.3} cm/frame on the character, {on_model:.3} on the model"
        );
        assert!(
            on_character <= 1.5 * on_model + 0.3,
            "{name}: {on_character} cm/frame on the character against {on_model} on the model"
        );
    }
}

/// Unity Humanoid's bone names on the same proportions (no prefix; UpperLeg, LowerLeg, Chest).
fn unity_names(sk: &flexmogen::motion::Skeleton) -> flexmogen::motion::Skeleton {
    let mut sk = sk.clone();
    for j in &mut sk.joints {
        let n = j.name.trim_start_matches("mixamorig:");
        let side = if n.starts_with("Left") {
            "Left"
        } else if n.starts_with("Right") {
            "Right"
        } else {
            ""
        };
        let base = n.trim_start_matches(side);
        let unity = match base {
            "UpLeg" => "UpperLeg",
            "Leg" => "LowerLeg",
            "ToeBase" => "Toes",
            "Arm" => "UpperArm",
            "ForeArm" => "LowerArm",
            "Spine1" => "Chest",
            "Spine2" => "UpperChest",
            "HandMiddle1" => "MiddleProximal",
            other => other,
        };
        j.name = format!("{side}{unity}");
    }
    sk
}

#[test]
fn a_unity_humanoid_rig_round_trips() {
    let m = model_run();
    let sk = unity_names(&skeleton_from(&mixamo_joints(), "mixamorig:"));
    assert!(sk.index_of("LeftUpperLeg").is_some() && sk.index_of("UpperChest").is_some());
    let character = bvh_character("unity.bvh", sk);
    let out = retarget::onto(&character, &m).unwrap();
    let back = retarget::retarget(Path::new("unity.bvh"), &out).unwrap();
    let gap = worst_gap(&m, &back.motion);
    assert!(
        gap < 0.5,
        "Unity Humanoid: round trip moved a joint {gap} cm"
    );
}

#[test]
fn a_mixamo_rig_and_a_z_up_copy_round_trip() {
    let m = model_run();
    let sk = skeleton_from(&mixamo_joints(), "mixamorig:");
    let mut z_up = sk.clone();
    let turn = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    for j in &mut z_up.joints {
        j.offset = turn * j.offset;
    }
    for (name, sk) in [("mixamo.bvh", sk), ("mixamo_z_up.bvh", z_up)] {
        let character = bvh_character(name, sk);
        let out = retarget::onto(&character, &m).unwrap();
        assert!(out.skeleton.names().all(|n| n.starts_with("mixamorig:")));
        // The skipped Spine1 keeps its rest rotation; its child takes the chest's.
        let s1 = out.skeleton.index_of("mixamorig:Spine1").unwrap();
        assert!(out.rotations(10)[s1].angle_between(Quat::IDENTITY) < 1e-4);
        let back = retarget::retarget(Path::new(name), &out).unwrap();
        assert_eq!(
            back.report.up_axis,
            if name.contains("z_up") { "+Z" } else { "+Y" }
        );
        let gap = worst_gap(&m, &back.motion);
        assert!(gap < 0.5, "{name}: round trip moved a joint {gap} cm");
    }
}

#[test]
fn a_gltf_character_is_read_in_its_bind_pose() {
    let m = model_run();
    let dir = std::env::temp_dir().join(format!("flexmogen-onto-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("character.glb");
    // Our own export is a skinned glTF whose animation starts away from the bind pose.
    gltf::write_glb(&path, &m).unwrap();
    let character = Character::load(&path).unwrap();
    assert!(matches!(character.file, CharacterFile::Gltf(_)));
    assert_eq!(character.skeleton.len(), rig::NUM_JOINTS);
    let out = retarget::onto(&character, &m).unwrap();
    let gap = worst_gap(&m, &out);
    assert!(
        gap < 0.5,
        "the model's own rig as a character moved a joint {gap} cm"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_file_that_is_not_a_humanoid_is_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("flexmogen-onto-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("snake.bvh");
    std::fs::write(
        &path,
        "HIERARCHY\nROOT Head\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Tail\n {\n  OFFSET 0 0 -10\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 0 -10\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 0 0 0 0 0 0 0\n",
    )
    .unwrap();
    let err = Character::load(&path).unwrap_err().to_string();
    assert!(err.contains("snake.bvh"), "{err}");
    let txt = dir.join("notes.txt");
    std::fs::write(&txt, "hello").unwrap();
    let err = Character::load(&txt).unwrap_err().to_string();
    assert!(err.contains("notes.txt") && err.contains(".bvh"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Our own export as a character file, optionally under an armature node that scales by 0.01 and
/// turns a quarter about X (as Mixamo rigs converted from FBX are).
fn character_file(path: &Path, m: &Motion, armature: bool) {
    gltf::write_gltf(path, &m.slice(0, 3)).unwrap();
    if !armature {
        return;
    }
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let nodes = doc["nodes"].as_array_mut().unwrap();
    for n in nodes.iter_mut().take(rig::NUM_JOINTS) {
        if let Some(t) = n.get_mut("translation") {
            for v in t.as_array_mut().unwrap() {
                *v = serde_json::json!(v.as_f64().unwrap() * 100.0);
            }
        }
    }
    let h = std::f64::consts::FRAC_1_SQRT_2;
    nodes.push(serde_json::json!({
        "name": "Armature", "children": [0], "scale": [0.01, 0.01, 0.01],
        "rotation": [h, 0.0, 0.0, h]
    }));
    let armature = nodes.len() - 1;
    doc["scenes"][0]["nodes"][0] = serde_json::json!(armature);
    std::fs::write(path, serde_json::to_string(&doc).unwrap()).unwrap();
}

#[test]
fn a_gltf_character_gets_the_motion_in_a_copy_of_its_file() {
    use flexmogen::io::{export_on_character, gltf_read, MotionFormat};
    let m = model_run();
    let dir = tempfile::tempdir().unwrap();
    for armature in [false, true] {
        let src = dir.path().join(format!("character_{armature}.gltf"));
        character_file(&src, &m, armature);
        let character = Character::load(&src).unwrap();
        for format in [MotionFormat::Glb, MotionFormat::Gltf] {
            let out = dir
                .path()
                .join(format!("out_{armature}.{}", format.extension()));
            let on = export_on_character(&out, format, &m, &character).unwrap();
            // The file's mesh and skin came along, with one animation: ours.
            let doc = ::gltf::Gltf::open(&out).unwrap();
            assert_eq!(doc.meshes().count(), 1);
            assert_eq!(doc.skins().count(), 1);
            assert_eq!(doc.animations().count(), 1);
            assert_eq!(
                doc.nodes().count(),
                rig::NUM_JOINTS + 1 + usize::from(armature)
            );
            // Read back: the motion on the character, and through it the model's motion.
            let read = gltf_read::read_file(&out).unwrap();
            assert_eq!(read.num_frames(), m.num_frames());
            let (wa, wb) = (on.world_positions(), read.world_positions());
            let gap = wa
                .iter()
                .zip(&wb)
                .map(|(a, b)| (*a - *b).length())
                .fold(0.0, f32::max);
            assert!(
                gap < 0.05,
                "armature {armature}, {format:?}: read back {gap} cm away"
            );
            let back = retarget::retarget(&out, &read).unwrap();
            let gap = worst_gap(&m, &back.motion);
            assert!(
                gap < 0.5,
                "armature {armature}, {format:?}: model motion moved {gap} cm"
            );
        }
    }
}
