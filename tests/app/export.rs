//! The app's export and `flexmogen generate` on the same project give byte-identical files: the app
//! runs its real worker backend (a tiny random model, the shipped text encoder) through the UI.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use candle_core::Device;
use egui_kittest::Harness;
use flexmogen::app::commands::{AppCommand, UICommand};
use flexmogen::app::worker_backend::{ModelPaths, WorkerBackend};
use flexmogen::app::{AppConfig, Studio};
use flexmogen::inference::Model;
use flexmogen::io::MotionFormat;
use flexmogen::model::ModelConfig;

fn assets() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets")
}

fn wait(h: &mut Harness<'static, Studio>, what: &str, done: impl Fn(&Studio) -> bool) {
    common::wait_until(h, what, Duration::from_secs(120), done);
}

fn write_project(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir.join("styles")).unwrap();
    std::fs::copy(
        assets().join("styles/elderly.bvh"),
        dir.join("styles/elderly.bvh"),
    )
    .unwrap();
    let p = dir.join("scene.json");
    std::fs::write(
        &p,
        r#"{ "version": 1, "frames": 64, "seed": 11,
  "sampler": { "steps": 4, "w_content": 2.0, "w_style": 1.5 },
  "text":  [ { "start": 0, "end": 40, "prompt": "a person walks forward" },
             { "start": 40, "end": 64, "prompt": "a person jumps" } ],
  "style": [ { "start": 0, "end": 64, "clip": "styles/elderly.bvh" } ],
  "parts": { "left_arm": [], "right_arm": [], "spine": [], "legs": [], "root": [] } }"#,
    )
    .unwrap();
    p
}

/// `flexmogen generate PROJECT --out OUT --model DIR [extra…]`, which must succeed.
fn cli_generate(project: &Path, out: &Path, model_dir: &Path, extra: &[&std::ffi::OsStr]) {
    let run = Command::new(env!("CARGO_BIN_EXE_flexmogen"))
        .arg("generate")
        .arg(project)
        .arg("--out")
        .arg(out)
        .arg("--model")
        .arg(model_dir)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}

#[test]
fn app_export_equals_cli_generate_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let model_dir = tmp.path().join("model");
    Model::random(&ModelConfig::tiny(), 3, &Device::Cpu)
        .unwrap()
        .save(&model_dir)
        .unwrap();
    let project = write_project(tmp.path());

    let backend = WorkerBackend::spawn_loading(
        ModelPaths {
            model_dir: model_dir.clone(),
            text_dir: assets().join("text_encoder"),
        },
        None,
    );
    let mut c = AppConfig::new(Box::new(backend));
    c.assets_dir = assets();
    let mut studio = Studio::new(c);
    studio.generation.auto = false;
    let mut h = Harness::builder()
        .with_size([1280.0, 800.0])
        .build_ui_state(|ui, s: &mut Studio| s.ui(ui), studio);
    h.step();
    let send = |h: &Harness<'static, Studio>, c: AppCommand| h.state().sender().send(c).unwrap();
    send(&h, AppCommand::Open(Some(project.clone())));
    wait(&mut h, "the project", |s| s.busy == 0 && s.path.is_some());
    send(&h, AppCommand::Ui(UICommand::Generate));
    // Asked for while the first take is generating, an export waits for it.
    let early = tmp.path().join("early.bvh");
    send(
        &h,
        AppCommand::Export(MotionFormat::Bvh, Some(early.clone())),
    );
    wait(&mut h, "the generation", |s| {
        s.generation.result.is_some() && !s.generation.is_running()
    });
    wait(&mut h, "the waiting export", |s| {
        s.busy == 0 && early.exists()
    });

    for format in MotionFormat::ALL {
        let ext = format.extension();
        let from_app = tmp.path().join(format!("app.{ext}"));
        send(&h, AppCommand::Export(format, Some(from_app.clone())));
        wait(&mut h, "the export", |s| s.busy == 0 && from_app.exists());

        let from_cli = tmp.path().join(format!("cli.{ext}"));
        cli_generate(&project, &from_cli, &model_dir, &[]);
        let (a, b) = (
            std::fs::read(&from_app).unwrap(),
            std::fs::read(&from_cli).unwrap(),
        );
        assert!(a.len() > 1000, "{ext}: {} bytes", a.len());
        assert!(a == b, "{ext}: the app's export differs from the CLI's");
        if format == MotionFormat::Bvh {
            assert!(
                std::fs::read(&early).unwrap() == a,
                "the waiting export differs"
            );
        }
    }

    // On a character: the app's export and `generate --character` agree, on the character's joints.
    let rig = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cmu/131_01.bvh");
    send(&h, AppCommand::SetCharacter(Some(rig.clone())));
    wait(&mut h, "the character", |s| {
        s.busy == 0 && s.character.is_some()
    });
    let from_app = tmp.path().join("app_character.bvh");
    send(
        &h,
        AppCommand::Export(MotionFormat::Bvh, Some(from_app.clone())),
    );
    wait(&mut h, "the export on the character", |s| {
        s.busy == 0 && from_app.exists()
    });
    let from_cli = tmp.path().join("cli_character.bvh");
    cli_generate(
        &project,
        &from_cli,
        &model_dir,
        &["--character".as_ref(), rig.as_os_str()],
    );
    let a = std::fs::read(&from_app).unwrap();
    assert!(
        a == std::fs::read(&from_cli).unwrap(),
        "on a character the app's export differs"
    );
    let clip = flexmogen::io::bvh::read_file(&from_app).unwrap();
    let cmu = flexmogen::io::bvh::read_file(&rig).unwrap();
    assert_eq!(clip.motion.skeleton.len(), cmu.motion.skeleton.len());
    assert_eq!(
        clip.motion.skeleton.joints[1].name,
        cmu.motion.skeleton.joints[1].name
    );
    assert_eq!(clip.motion.num_frames(), 64);
    // Back on the model skeleton.
    send(&h, AppCommand::Ui(UICommand::ClearCharacter));
    wait(&mut h, "the model skeleton again", |s| {
        s.character.is_none()
    });
}
