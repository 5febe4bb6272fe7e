//! glTF export checked by the Khronos validator (npm `gltf-validator`, run through node): any skeleton
//! must give a file with zero errors and zero warnings.

use flexmogen::io::{bvh, gltf};
use std::path::{Path, PathBuf};
use std::process::Command;

const BANDAI: &str = "tests/fixtures/bandai/dataset-2_walk-turn-left_normal_001.bvh";
const CMU: &str = "tests/fixtures/cmu/131_01.bvh";

fn validator_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gltf-validator")
}

/// Runs validate.mjs on the files; returns one parsed report line per file.
fn validate(files: &[PathBuf]) -> Vec<serde_json::Value> {
    let dir = validator_dir();
    assert!(
        dir.join("node_modules/gltf-validator").is_dir(),
        "the glTF validator is not installed: run `npm ci --prefix tests/gltf-validator` first"
    );
    let out = Command::new("node")
        .arg(dir.join("validate.mjs"))
        .args(files)
        .output()
        .expect("could not run `node` (Node.js 18+ is needed for the glTF validator test)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let reports: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).expect("validator printed a non-JSON line"))
        .collect();
    assert_eq!(
        reports.len(),
        files.len(),
        "validator output: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for r in &reports {
        println!("{r}");
    }
    assert!(out.status.success(), "validator reported errors:\n{stdout}");
    reports
}

fn export_and_validate(fixture: &str) {
    let clip = bvh::read_file(Path::new(fixture)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("clip.glb");
    let gltf_path = dir.path().join("clip.gltf");
    gltf::write_glb(&glb, &clip.motion).unwrap();
    gltf::write_gltf(&gltf_path, &clip.motion).unwrap();
    for r in validate(&[glb, gltf_path]) {
        assert_eq!(r["numErrors"], 0, "{r}");
        assert_eq!(r["numWarnings"], 0, "{r}");
    }
}

#[test]
fn bandai_exports_validate() {
    export_and_validate(BANDAI);
}

#[test]
fn cmu_exports_validate() {
    export_and_validate(CMU);
}

#[test]
fn rejects_unexportable_motion() {
    let mut clip = bvh::read_file(Path::new(BANDAI)).unwrap();
    clip.motion.fps = 0.0;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.glb");
    let err = gltf::write_glb(&path, &clip.motion)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad.glb") && err.contains("frame rate"),
        "{err}"
    );
    assert!(!path.exists());
}

/// The copy of a glTF character that an export on it writes (`io::gltf_copy`), from a text glTF and
/// from a GLB, each as GLB and as glTF: valid, with no warnings.
#[test]
fn copies_of_a_character_with_the_motion_validate() {
    use flexmogen::io::retarget::{self, Character};
    use flexmogen::io::{export_on_character, MotionFormat};
    let clip = bvh::read_file(Path::new(BANDAI)).unwrap();
    let model = retarget::retarget(Path::new(BANDAI), &clip.motion)
        .unwrap()
        .motion
        .slice(0, 40);
    let dir = tempfile::tempdir().unwrap();
    let mut outs = Vec::new();
    for rig in ["character.gltf", "character.glb"] {
        let rig = dir.path().join(rig);
        flexmogen::io::export_motion(
            &rig,
            MotionFormat::from_path(&rig).unwrap(),
            &model.slice(0, 2),
        )
        .unwrap();
        let character = Character::load(&rig).unwrap();
        for format in [MotionFormat::Glb, MotionFormat::Gltf] {
            let stem = rig.file_stem().unwrap().to_string_lossy();
            let ext = rig.extension().unwrap().to_string_lossy();
            let out = dir
                .path()
                .join(format!("{stem}_{ext}_copy.{}", format.extension()));
            export_on_character(&out, format, &model, &character).unwrap();
            outs.push(out);
        }
    }
    for r in validate(&outs) {
        assert_eq!(r["numErrors"], 0, "{r}");
        assert_eq!(r["numWarnings"], 0, "{r}");
    }
}
