//! The `flexmogen` binary: `inspect` (text and JSON) and `convert`.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flexmogen"))
}

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

#[test]
fn inspect_json_on_cmu() {
    let out = bin()
        .args(["inspect", "--json"])
        .arg(fixture("cmu/131_01.bvh"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 994);
    assert_eq!(v["fps"], 120.0);
    assert!((v["duration_s"].as_f64().unwrap() - 994.0 / 120.0).abs() < 1e-3);
    let joints = v["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 31);
    assert_eq!(joints[0]["name"], "Hips");
    assert_eq!(joints[0]["channels"], 6);
    assert_eq!(joints[0]["order"], "ZYX");
    assert_eq!(joints[0]["parent"], serde_json::Value::Null);
    assert_eq!(joints[1]["name"], "LHipJoint");
    assert_eq!(joints[1]["channels"], 3);
    assert_eq!(v["retarget_error"], serde_json::Value::Null);
    let r = &v["retarget"];
    assert_eq!(r["fps"], 30.0);
    assert_eq!(r["frames"], 249);
    assert_eq!(r["source_frames"], 994);
    assert_eq!(r["up_axis"], "+Y");
    assert!((r["scale"].as_f64().unwrap() - 5.64).abs() < 0.01);
    let mapping = r["mapping"].as_array().unwrap();
    assert_eq!(mapping.len(), 21);
    let src = |m: &str| {
        mapping
            .iter()
            .find(|e| e["model"] == m)
            .map(|e| e["source"].clone())
            .unwrap()
    };
    assert_eq!(src("UpperLeg_L"), "LeftHip");
    assert_eq!(src("UpperArm_R"), "RightShoulder");
    assert_eq!(src("Shoulder_L"), "LeftCollar");
    assert_eq!(src("Hand_L"), "lhand");
    assert_eq!(src("Chest"), "Chest2");
    let names = |k: &str| -> Vec<String> {
        r[k].as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap().to_string())
            .collect()
    };
    assert!(names("unmapped").contains(&"LFingers".to_string()));
    assert!(names("skipped").contains(&"lowerneck".to_string()));
    assert!(names("filled").is_empty());
}

#[test]
fn inspect_text_and_unmappable_file() {
    let out = bin()
        .arg("inspect")
        .arg(fixture("cmu/131_02.bvh"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("1247 frames at 120 fps"), "{text}");
    assert!(
        text.contains("UpperLeg_L") && text.contains("LeftHip"),
        "{text}"
    );

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stick.bvh");
    std::fs::write(
        &p,
        "HIERARCHY\nROOT Base\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\tJOINT Tip\n\t{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}\n\t}\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 0 0 0\n",
    )
    .unwrap();
    let out = bin().args(["inspect", "--json"]).arg(&p).output().unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["retarget"], serde_json::Value::Null);
    let e = v["retarget_error"].as_str().unwrap();
    assert!(e.contains("Hips") && e.contains("Hand_L"), "{e}");
}

#[test]
fn convert_writes_model_bvh() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.bvh");
    let out = bin()
        .arg("convert")
        .arg(fixture("cmu/131_03.bvh"))
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let clip = flexmogen::io::bvh::read_file(&out_path).unwrap();
    assert_eq!(clip.motion.num_joints(), 21);
    assert_eq!(clip.motion.fps, 30.0);
    assert_eq!(clip.motion.num_frames(), 276);
    assert_eq!(clip.motion.skeleton.joints[0].name, "Hips");
    assert!(clip.channels[0].has_position && !clip.channels[1].has_position);
    // What was written is what the library computed (6-decimal text round trip).
    let src = flexmogen::io::bvh::read_file(&fixture("cmu/131_03.bvh")).unwrap();
    let r = flexmogen::io::retarget::retarget(&fixture("cmu/131_03.bvh"), &src.motion).unwrap();
    let (a, b) = (clip.motion.world_positions(), r.motion.world_positions());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (*p - *q).length())
        .fold(0f32, f32::max);
    assert!(worst < 1e-2, "{worst}");
}

#[test]
fn convert_writes_gltf_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["glb", "gltf"] {
        let path = dir.path().join(format!("out.{ext}"));
        let out = bin()
            .arg("convert")
            .arg(fixture("cmu/131_01.bvh"))
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (doc, _, _) = gltf::import(&path).unwrap();
        let names: Vec<String> = doc
            .nodes()
            .filter_map(|n| n.name().map(str::to_string))
            .collect();
        assert!(
            names.iter().any(|n| n == "Hand_L"),
            "model joint names kept: {names:?}"
        );
        assert_eq!(doc.animations().count(), 1);
    }

    let missing = dir.path().join("nope.bvh");
    let out = bin()
        .arg("convert")
        .arg(&missing)
        .arg(dir.path().join("o.bvh"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with(&format!("error: {}: ", missing.display())),
        "{err}"
    );
    assert!(!err.contains("panicked"));

    let out = bin()
        .arg("convert")
        .arg(fixture("cmu/131_01.bvh"))
        .arg(dir.path().join("o.fbx"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unsupported output format"));

    let out = bin().arg("inspect").arg(&missing).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).starts_with("error: "));
}

/// `inspect` reads the app's own glTF exports as it reads BVH.
#[test]
fn inspect_reads_gltf_exports() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["glb", "gltf"] {
        let path = dir.path().join(format!("out.{ext}"));
        let out = bin()
            .arg("convert")
            .arg(fixture("cmu/131_01.bvh"))
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = bin()
            .args(["inspect", "--json"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["fps"], 30.0, "{ext}");
        assert!(
            v["frames"].as_u64().unwrap() > 200,
            "{ext}: {}",
            v["frames"]
        );
        let joints = v["joints"].as_array().unwrap();
        assert_eq!(joints.len(), 21, "{ext}: the model skeleton");
        assert_eq!(joints[0]["position"], true, "{ext}: the root moves");
        assert_eq!(v["retarget_error"], serde_json::Value::Null, "{ext}");
    }
}
