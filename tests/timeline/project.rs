//! Project files: the DESIGN.md example loads, save/load round-trips, broken files give clear errors.

use std::path::{Path, PathBuf};

use flexmogen::inference::SamplerSettings;
use flexmogen::timeline::project::{self, ProjectError};
use flexmogen::timeline::*;

/// Verbatim from DESIGN.md "Files and commands".
const DESIGN_EXAMPLE: &str = r#"{ "version": 1, "frames": 400, "seed": 7,
  "sampler": { "steps": 100, "w_content": 2.0, "w_style": 1.0 },
  "text":  [ { "start": 0, "end": 200, "prompt": "a person walks forward" },
             { "start": 200, "end": 400, "prompt": "a person waves with the right hand" } ],
  "style": [ { "start": 0, "end": 400, "clip": "styles/elderly.bvh" } ],
  "parts": { "left_arm": [ { "start": 100, "end": 300, "clip": "styles/active.bvh" } ],
             "right_arm": [], "spine": [], "legs": [], "root": [] } }"#;

#[test]
fn design_example_loads() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("example.json");
    std::fs::write(&path, DESIGN_EXAMPLE).unwrap();
    let tl = project::load(&path).unwrap();
    assert_eq!(tl.frames(), 400);
    assert_eq!(tl.fps(), 30);
    assert_eq!(tl.sampler().seed, 7);
    assert_eq!(tl.sampler().steps, 100);
    // The DESIGN.md example predates the foot-contact cleanup: it loads with the cleanup on.
    assert!(tl.sampler().foot_lock);
    assert_eq!(tl.text_tracks()[0].clips.len(), 2);
    let arm = &tl.part_lane(BodyPart::LeftArm).clips[0];
    assert_eq!((arm.start, arm.end), (100, 300));
    assert_eq!(arm.reference, PathBuf::from("styles/active.bvh"));
    assert_eq!(arm.strength, 1.0);
    // Kept relative, resolved against the project file's directory.
    let dir_abs = std::path::absolute(dir.path()).unwrap();
    assert_eq!(tl.project_dir(), Some(dir_abs.as_path()));
    assert_eq!(
        tl.compile().part(BodyPart::LeftArm)[0].reference,
        dir_abs.join("styles/active.bvh")
    );
    // Minimal: only the required fields.
    let tl = project::from_json(r#"{"version":1,"frames":60}"#, Path::new("/p/min.json")).unwrap();
    assert_eq!(tl.frames(), 60);
}

#[test]
fn saved_file_follows_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.json");
    let mut tl = Timeline::demo();
    tl.set_project_dir(Some(std::path::absolute(dir.path()).unwrap()));
    project::save(&path, &tl).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(v["version"], 1);
    assert_eq!(v["frames"], 400);
    assert_eq!(v["seed"], 7);
    assert_eq!(v["sampler"]["steps"], flexmogen::inference::DEFAULT_STEPS);
    assert_eq!(v["text"][1]["prompt"], "a person waves with the right hand");
    assert_eq!(v["style"][0]["clip"], "assets/styles/elderly.bvh");
    assert_eq!(v["parts"]["left_arm"][0]["start"], 100);
    for p in ["right_arm", "spine", "legs", "root"] {
        assert_eq!(v["parts"][p], serde_json::json!([]), "{p}");
    }
}

#[test]
fn round_trip_with_extras_and_relative_paths() {
    let dir = tempfile::tempdir().unwrap();
    let dir_abs = std::path::absolute(dir.path()).unwrap();
    let mut tl = Timeline::demo();
    tl.set_project_dir(Some(dir_abs.clone()));
    let arm = tl.part_lane(BodyPart::LeftArm).clips[0].id;
    let edits = [
        Edit::SetStrength {
            ids: vec![arm],
            strength: 0.25,
        },
        // An absolute path inside the project is stored relative; one outside gets "..".
        Edit::SetReference {
            ids: vec![arm],
            reference: dir_abs.join("refs/arm.bvh"),
        },
        Edit::AddStyleClip {
            lane: LaneId::Part(BodyPart::Root),
            start: 0,
            end: 40,
            reference: dir_abs.parent().unwrap().join("shared/x.bvh"),
            strength: 1.5,
        },
        Edit::AddTextTrack {
            name: "accents".into(),
        },
        Edit::AddTextClip {
            track: 1,
            start: 10,
            end: 30,
            prompt: "jump".into(),
        },
        Edit::SetMute {
            lane: LaneId::Text(1),
            muted: true,
        },
        Edit::SetSolo {
            lane: LaneId::Part(BodyPart::Spine),
            solo: true,
        },
        Edit::RenameTextTrack {
            index: 0,
            name: "main".into(),
        },
        Edit::SetLoop {
            region: Some((50, 150)),
        },
        Edit::SetSampler(SamplerSettings {
            steps: 20,
            w_content: 2.5,
            w_style: 0.5,
            seed: 123,
            foot_lock: false,
            manner_weight: 0.75,
        }),
    ];
    for e in edits {
        tl.apply(e).unwrap();
    }
    assert_eq!(
        tl.part_lane(BodyPart::LeftArm).clips[0].reference,
        PathBuf::from("refs/arm.bvh")
    );
    assert_eq!(
        tl.part_lane(BodyPart::Root).clips[0].reference,
        PathBuf::from("../shared/x.bvh")
    );
    let path = dir.path().join("p.json");
    project::save(&path, &tl).unwrap();
    let back = project::load(&path).unwrap();
    assert_eq!(back, tl);
    assert_eq!(back.clip_ids(), tl.clip_ids(), "ids survive");
    assert_eq!(back.compile(), tl.compile());

    // Save As into a subdirectory: the file's references point at the same files.
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    let path2 = sub.join("q.json");
    project::save(&path2, &tl).unwrap();
    let moved = project::load(&path2).unwrap();
    assert_eq!(
        moved.part_lane(BodyPart::LeftArm).clips[0].reference,
        PathBuf::from("../refs/arm.bvh")
    );
    // Both resolve to the same file (spine is soloed, so compare the documents, not compile).
    let norm = |t: &Timeline| {
        let r = t.resolve_reference(&t.part_lane(BodyPart::LeftArm).clips[0].reference);
        r.components().fold(PathBuf::new(), |mut p, c| {
            if c == std::path::Component::ParentDir {
                p.pop();
            } else {
                p.push(c);
            }
            p
        })
    };
    assert_eq!(norm(&moved), norm(&tl));
    assert_eq!(norm(&tl), dir_abs.join("refs/arm.bvh"));
}

#[test]
fn recovery_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("state/flexmogen/recovery.json");
    assert!(project::load_recovery_from(&rec).unwrap().is_none());
    let mut tl = Timeline::demo();
    tl.set_project_dir(Some(PathBuf::from("/somewhere/project")));
    let orig = PathBuf::from("/somewhere/project/p.json");
    project::save_recovery_to(&rec, &tl, Some(&orig)).unwrap();
    let r = project::load_recovery_from(&rec).unwrap().unwrap();
    assert_eq!(r.timeline, tl);
    assert_eq!(r.timeline.project_dir(), tl.project_dir());
    assert_eq!(r.project.as_deref(), Some(orig.as_path()));
    project::discard_recovery_at(&rec).unwrap();
    project::discard_recovery_at(&rec).unwrap();
    assert!(project::load_recovery_from(&rec).unwrap().is_none());
    assert!(project::recovery_path().ends_with("flexmogen/recovery.json"));

    // One that cannot be read (a newer version's, say) is moved aside with its bytes, not left to
    // be deleted by the next clean exit.
    let future = r#"{"version":9,"frames":400}"#;
    std::fs::write(&rec, future).unwrap();
    let e = project::load_recovery_from(&rec).unwrap_err().to_string();
    assert!(
        e.contains("unsupported version 9") && e.contains("kept as"),
        "{e}"
    );
    assert!(!rec.exists());
    let kept: Vec<_> = std::fs::read_dir(rec.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(kept.len(), 1, "{kept:?}");
    let name = kept[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        name.starts_with("recovery.unreadable-") && name.ends_with(".json"),
        "{name}"
    );
    assert_eq!(std::fs::read_to_string(&kept[0]).unwrap(), future);
}

#[test]
fn a_byte_order_mark_is_not_an_error() {
    let json = "\u{feff}{\"version\":1,\"frames\":400}";
    let tl = project::from_json(json, Path::new("bom.json")).unwrap();
    assert_eq!(tl.frames(), 400);
}

fn broken(json: &str) -> String {
    let e = project::from_json(json, Path::new("/proj/broken.json")).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("/proj/broken.json"), "{msg}");
    msg
}

fn with(field: &str, value: &str) -> String {
    let mut v: serde_json::Value = serde_json::from_str(
        r#"{"version":1,"frames":400,"seed":7,"sampler":{"steps":100,"w_content":2.0,"w_style":1.0},
            "text":[],"style":[],"parts":{}}"#,
    )
    .unwrap();
    v[field] = serde_json::from_str(value).unwrap();
    v.to_string()
}

#[test]
fn broken_files_name_the_file_and_the_problem() {
    let cases: &[(String, &str)] = &[
        ("{ \"version\": 1, \"frames\": 400,, }".into(), ":1:"),
        ("".into(), "EOF"),
        (
            r#"{"version":2,"frames":400}"#.into(),
            "unsupported version 2",
        ),
        (r#"{"frames":400}"#.into(), "missing field `version`"),
        (
            with("text", r#"[{"start":-10,"end":20,"prompt":"a"}]"#),
            "text[0]: start -10 is negative",
        ),
        (
            with("text", r#"[{"start":50,"end":20,"prompt":"a"}]"#),
            "text[0]: end 20 is not after start 50",
        ),
        (
            with("style", r#"[{"start":0,"end":500,"clip":"a.bvh"}]"#),
            "style[0]: end 500 is beyond frames 400",
        ),
        (
            with("style", r#"[{"start":0,"end":2,"clip":"a.bvh"}]"#),
            "shorter than the minimum of 4 frames",
        ),
        (with("parts", r#"{"tail":[]}"#), "unknown field `tail`"),
        (
            with(
                "parts",
                r#"{"legs":[{"start":0,"end":100,"clip":"a.bvh"},{"start":50,"end":150,"clip":"b.bvh"}]}"#,
            ),
            "parts.legs: clips [0, 100) and [50, 150) overlap",
        ),
        (
            with(
                "text",
                r#"[{"start":200,"end":300,"prompt":"b"},{"start":0,"end":250,"prompt":"a"}]"#,
            ),
            "text: clips [0, 250) and [200, 300) overlap",
        ),
        (
            with(
                "style",
                r#"[{"start":0,"end":10,"clip":"a.bvh","strength":9}]"#,
            ),
            "strength 9 outside",
        ),
        (
            with("style", r#"[{"start":0,"end":10,"clip":""}]"#),
            "clip path is empty",
        ),
        (with("loop", "[300, 100]"), "loop [300, 100)"),
        (with("fps", "60"), "fps 60 not supported"),
        (r#"{"version":1,"frames":-5}"#.into(), "frames -5 outside"),
        (
            r#"{"version":1,"frames":400,"sampler":{"steps":0,"w_content":2,"w_style":1}}"#.into(),
            "sampler.steps 0",
        ),
        (
            with(
                "text",
                r#"[{"start":0,"end":10,"prompt":"a","id":3},{"start":10,"end":20,"prompt":"b","id":3}]"#,
            ),
            "clip id 3 is zero or used twice",
        ),
        (r#"{"version":"one","frames":400}"#.into(), "invalid type"),
        (with("colour", r#""red""#), "unknown field `colour`"),
        (
            r#"{"version":1,"frames":400,"sampler":{"steps":10,"w_content":2,"w_style":1,"w_manner":1}}"#.into(),
            "unknown field `w_manner`",
        ),
        (
            r#"{"version":1,"frames":400,"sampler":{"steps":10,"w_content":2,"w_style":1,"manner_weight":9}}"#.into(),
            "sampler.manner weight 9 outside 0..=4",
        ),
    ];
    for (json, want) in cases {
        let msg = broken(json);
        assert!(msg.contains(want), "expected {want:?} in {msg:?}");
    }
    // JSON errors carry line and column.
    let e = project::from_json("{\n  \"version\": 1,\n  \"frames\": }", Path::new("x.json"))
        .unwrap_err();
    match e {
        ProjectError::Json { line, column, .. } => assert_eq!((line, column), (3, 13)),
        e => panic!("{e}"),
    }
    // A missing file is an I/O error naming it.
    let e = project::load(Path::new("/nonexistent/dir/p.json")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/dir/p.json"), "{e}");
}

#[test]
fn relocate_keeps_references_pointing_at_the_same_files() {
    let mut tl = Timeline::demo();
    tl.set_project_dir(Some(PathBuf::from("/studio/install")));
    let before: Vec<PathBuf> = tl
        .style_clips()
        .map(|c| tl.resolve_reference(&c.reference))
        .collect();
    let mut ed = Editor::new(tl);
    let id = ed.timeline().style_track().clips[0].id;
    ed.apply(Edit::SetStrength {
        ids: vec![id],
        strength: 0.5,
    })
    .unwrap();
    ed.relocate(Some(PathBuf::from("/studio/projects/a")));
    let t = ed.timeline();
    assert_eq!(
        t.style_track().clips[0].reference,
        PathBuf::from("../../install/assets/styles/elderly.bvh")
    );
    let norm = |p: PathBuf| {
        p.components().fold(PathBuf::new(), |mut acc, c| {
            if c == std::path::Component::ParentDir {
                acc.pop();
            } else {
                acc.push(c);
            }
            acc
        })
    };
    let after: Vec<PathBuf> = t
        .style_clips()
        .map(|c| norm(t.resolve_reference(&c.reference)))
        .collect();
    assert_eq!(after, before);
    // History states were relocated too.
    ed.undo();
    let t = ed.timeline();
    assert_eq!(
        norm(t.resolve_reference(&t.style_track().clips[0].reference)),
        before[0]
    );
}

#[test]
fn a_reference_to_the_project_folder_saves_as_a_readable_path() {
    // Found by fuzzing (fuzz/fuzz_targets/project_load.rs): these references are blank relative to
    // the project's folder, and were written as "", which reads back as "clip path is empty".
    let path = std::path::Path::new("/fuzz/project.json");
    for clip in ["=/..", " //.", "."] {
        let text = format!(
            r#"{{"version": 1, "frames": 400, "style": [{{"start": 0, "end": 200, "clip": {clip:?}}}]}}"#
        );
        let tl = project::from_json(&text, path).unwrap();
        let saved = project::to_json(&tl, path);
        let again = project::from_json(&saved, path)
            .unwrap_or_else(|e| panic!("{clip:?} saved as {saved}: {e}"));
        assert_eq!(project::to_json(&again, path), saved, "{clip:?}");
    }
}
