//! `flexmogen generate` (project and text forms) on a tiny random model written to a temp folder.

use candle_core::Device;
use flexmogen::inference::Model;
use flexmogen::io::bvh;
use flexmogen::model::ModelConfig;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flexmogen"))
}

fn tiny_model(dir: &Path) -> PathBuf {
    let m = dir.join("model");
    Model::random(&ModelConfig::tiny(), 0, &Device::Cpu)
        .unwrap()
        .save(&m)
        .unwrap();
    m
}

fn style_fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bandai/dataset-2_run_active_001.bvh")
}

fn ok(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    err
}

#[test]
fn project_form_writes_the_timeline() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tiny_model(tmp.path());
    std::fs::create_dir_all(tmp.path().join("styles")).unwrap();
    std::fs::copy(style_fixture(), tmp.path().join("styles/active.bvh")).unwrap();
    let project = tmp.path().join("p.json");
    std::fs::write(
        &project,
        r#"{ "version": 1, "frames": 50, "seed": 7,
  "sampler": { "steps": 100, "w_content": 2.0, "w_style": 1.0 },
  "text":  [ { "start": 0, "end": 30, "prompt": "a person walks forward" },
             { "start": 30, "end": 50, "prompt": "a person waves with the right hand" } ],
  "style": [],
  "parts": { "left_arm": [ { "start": 10, "end": 40, "clip": "styles/active.bvh" } ],
             "right_arm": [], "spine": [], "legs": [], "root": [] } }"#,
    )
    .unwrap();
    let out_path = tmp.path().join("out.bvh");
    let out = bin()
        .arg("generate")
        .arg(&project)
        .arg("--out")
        .arg(&out_path)
        .args(["--steps", "3", "--seed", "2"])
        .arg("--model")
        .arg(&model)
        .output()
        .unwrap();
    let err = ok(&out);
    assert!(err.contains("random"), "warns about random weights: {err}");
    let clip = bvh::read_file(&out_path).unwrap();
    assert_eq!(clip.motion.num_joints(), 21);
    assert_eq!(clip.motion.num_frames(), 50);

    // glTF output through the same path.
    let glb = tmp.path().join("out.glb");
    let out = bin()
        .arg("generate")
        .arg(&project)
        .arg("--out")
        .arg(&glb)
        .args(["--steps", "2"])
        .arg("--model")
        .arg(&model)
        .output()
        .unwrap();
    ok(&out);
    assert!(std::fs::metadata(&glb).unwrap().len() > 1000);
}

#[test]
fn text_form_with_style() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tiny_model(tmp.path());
    let out_path = tmp.path().join("t.bvh");
    let out = bin()
        .args(["generate", "--text", "a person runs", "--frames", "37"])
        .arg("--style")
        .arg(style_fixture())
        .arg("--out")
        .arg(&out_path)
        .args(["--steps", "3", "--wc", "2.5", "--ws", "0.5", "--timings"])
        .arg("--model")
        .arg(&model)
        .output()
        .unwrap();
    ok(&out);
    let clip = bvh::read_file(&out_path).unwrap();
    assert_eq!(clip.motion.num_joints(), 21);
    assert_eq!(clip.motion.num_frames(), 37);
    // --timings: one line per phase, then the total.
    let err = String::from_utf8_lossy(&out.stderr);
    for phase in [
        "model loaded",
        "text encoder loaded",
        "generated",
        "written",
        "total",
    ] {
        assert!(err.contains(phase), "no '{phase}' in:\n{err}");
    }
}

#[test]
fn bad_project_and_bad_arguments_fail_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tiny_model(tmp.path());
    let bad = tmp.path().join("broken_project.json");
    std::fs::write(&bad, "{ not json").unwrap();
    let out = bin()
        .arg("generate")
        .arg(&bad)
        .arg("--out")
        .arg(tmp.path().join("x.bvh"))
        .arg("--model")
        .arg(&model)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken_project.json"), "{err}");

    let out = bin()
        .args(["generate", "--text", "walk", "--out"])
        .arg(tmp.path().join("x.bvh"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--frames"));

    let out = bin()
        .args(["generate", "--text", "walk", "--frames", "8", "--out"])
        .arg(tmp.path().join("x.txt"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("x.txt"));

    // Found before any model is loaded, each said once.
    let fails = |args: &[&str], want: &str| {
        let out = bin().args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(err.matches(want).count(), 1, "{args:?}: {err}");
    };
    let o = tmp.path().join("o.bvh");
    let o = o.to_str().unwrap();
    fn gen<'a>(rest: &[&'a str]) -> Vec<&'a str> {
        [&["generate", "--text", "walk"][..], rest].concat()
    }
    fails(
        &gen(&["--frames", "10000000", "--out", o]),
        "outside 1..=108000",
    );
    fails(
        &gen(&["--frames", "8", "--out", "/nonexistent/dir/o.bvh"]),
        "does not exist",
    );
    fails(
        &gen(&["--frames", "8", "--model", "/nonexistent/model", "--out", o]),
        "no model there",
    );
    fails(
        &["inspect", "/nonexistent/clip.bvh"],
        "No such file or directory",
    );
}
