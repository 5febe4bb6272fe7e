//! The app's own file browser: with no desktop file-chooser portal (as on CI), Save As, Open and
//! Export still reach a file, driven through the real widgets.

use crate::common;

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use eframe::egui::{Event, Key};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;

use flexmogen::app::commands::Dialog;
use flexmogen::app::commands::{AppCommand, UICommand};
use flexmogen::app::{ModalState, Studio};
use flexmogen::io::MotionFormat;

fn start(dir: &Path, builtin: bool) -> Harness<'static, Studio> {
    let mut c = common::app_config();
    c.recovery_path = Some(dir.join("recovery.json"));
    c.builtin_file_browser = builtin;
    common::app_window(c)
}

fn send(h: &mut Harness<'static, Studio>, c: AppCommand) {
    h.state().sender().send(c).unwrap();
    h.step();
    h.step();
}

fn wait(h: &mut Harness<'static, Studio>, what: &str, done: impl Fn(&Studio) -> bool) {
    common::wait_until(h, what, Duration::from_secs(30), done);
}

fn browsing(s: &Studio) -> Option<&flexmogen::app::file_browser::FileBrowser> {
    match &s.modal {
        Some(ModalState::Files(b)) => Some(b),
        _ => None,
    }
}

/// Waits for the browser's listing of its folder.
fn listed(h: &mut Harness<'static, Studio>) {
    wait(h, "the folder listing", |s| {
        browsing(s).is_some_and(|b| !b.is_loading())
    });
}

/// Replaces the file name field's text by `text`, as typed: click, backspace over it, type.
fn type_name(h: &mut Harness<'static, Studio>, text: &str) {
    let old = browsing(h.state()).unwrap().name.chars().count();
    h.get_by_label("File name").click();
    h.step();
    h.key_press(Key::End);
    for _ in 0..old {
        h.key_press(Key::Backspace);
    }
    h.step();
    h.event(Event::Text(text.into()));
    h.step();
}

#[test]
fn the_built_in_browser_saves_opens_and_exports_without_a_portal() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = start(dir.path(), true);
    h.step();

    // Save As: type a name without extension into the browser; it saves `shot.json`.
    send(&mut h, AppCommand::Ui(UICommand::SaveAs));
    listed(&mut h);
    h.get_by_label("Save project as");
    let shot = dir.path().join("shot.json");
    type_name(&mut h, &dir.path().join("shot").display().to_string());
    h.get_by_label("Save").click();
    wait(&mut h, "the save", |s| {
        s.path.as_deref() == Some(shot.as_path()) && s.busy == 0
    });
    assert!(shot.is_file());
    assert!(browsing(h.state()).is_none(), "the browser closed");
    let saved = h.state().timeline().clone();

    // Saving onto it again asks first; the button then reads Replace.
    send(&mut h, AppCommand::Ui(UICommand::SaveAs));
    listed(&mut h);
    assert_eq!(
        browsing(h.state()).unwrap().dir,
        dir.path(),
        "starts in the project's folder"
    );
    type_name(&mut h, "shot.json");
    h.get_by_label("Save").click();
    h.step();
    h.step();
    let b = browsing(h.state()).expect("still open");
    assert!(
        b.message.as_deref().unwrap().contains("replace"),
        "{:?}",
        b.message
    );
    h.get_by_label("Replace").click();
    wait(&mut h, "the replacing save", |s| {
        browsing(s).is_none() && s.busy == 0
    });

    // A new document, then Open: the browser starts in the folder last used and lists the project;
    // a click picks it and Open opens it.
    send(&mut h, AppCommand::Ui(UICommand::New));
    assert_ne!(*h.state().timeline(), saved);
    send(&mut h, AppCommand::Ui(UICommand::Open));
    listed(&mut h);
    h.get_by_label("Open project");
    h.get_by_label_contains("shot.json").click();
    h.step();
    assert_eq!(
        browsing(h.state()).unwrap().name,
        "shot.json",
        "a click picks the file"
    );
    h.get_by_label("Open").click();
    wait(&mut h, "the open", |s| {
        s.path.as_deref() == Some(shot.as_path()) && s.busy == 0
    });
    assert_eq!(h.state().timeline().frames(), saved.frames());
    assert_eq!(h.state().timeline().text_tracks(), saved.text_tracks());

    // Export: generate, then Export BVH with the suggested name.
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    wait(&mut h, "the take", |s| {
        s.generation.result.is_some() && !s.generation.is_running()
    });
    send(&mut h, AppCommand::Ui(UICommand::Export(MotionFormat::Bvh)));
    listed(&mut h);
    assert_eq!(browsing(h.state()).unwrap().name, "motion.bvh");
    h.get_by_label("Export").click();
    let out = dir.path().join("motion.bvh");
    wait(&mut h, "the export", |s| {
        s.busy == 0 && browsing(s).is_none()
    });
    wait(&mut h, "the exported file", |_| out.is_file());
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.starts_with("HIERARCHY"),
        "{}",
        &text[..40.min(text.len())]
    );
}

#[test]
fn a_missing_portal_opens_the_built_in_browser_and_cancel_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = start(dir.path(), false);
    h.step();
    if std::env::var_os("DBUS_SESSION_BUS_ADDRESS").is_none() {
        // As on CI: the desktop's dialog returns nothing at once.
        send(&mut h, AppCommand::Ui(UICommand::ImportStyle));
    } else {
        // A desktop with a bus may show a real dialog; say what the dialog thread would.
        send(&mut h, AppCommand::NoPortal(Dialog::ImportStyle));
    }
    listed(&mut h);
    assert!(
        h.state().builtin_files,
        "later dialogs use the browser at once"
    );
    let b = browsing(h.state()).unwrap();
    assert_eq!(b.purpose, Dialog::ImportStyle);
    assert!(b.dir.ends_with("assets/styles"), "{}", b.dir.display());
    let entries = b.visible().len();
    assert!(entries >= 7, "the shipped styles are listed ({entries})");
    let before = h.state().timeline().clone();
    h.get_by_label("Cancel").click();
    h.step();
    h.step();
    assert!(browsing(h.state()).is_none());
    assert_eq!(*h.state().timeline(), before);
}

#[test]
fn a_saved_project_reopens_with_its_take_and_no_generation() {
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("shot.json");
    let mut h = start(dir.path(), true);
    h.step();
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    wait(&mut h, "the take", |s| {
        s.generation.result.is_some() && !s.generation.is_running()
    });
    let take = h.state().generation.result.clone().unwrap();
    send(&mut h, AppCommand::SaveAs(Some(shot.clone())));
    wait(&mut h, "the save", |s| s.path.is_some() && s.busy == 0);
    let sidecar = dir.path().join("shot.take.safetensors");
    assert!(sidecar.is_file());

    // Reopened with automatic generation on: the take is shown at once and nothing regenerates.
    let reopen = |dir: &Path| {
        let mut c = common::app_config();
        c.recovery_path = Some(dir.join("recovery.json"));
        c.open = Some(dir.join("shot.json"));
        // Automatic generation stays on: nothing must regenerate the saved take.
        common::window(Studio::new(c))
    };
    let mut h2 = reopen(dir.path());
    wait(&mut h2, "the open", |s| s.path.is_some() && s.busy == 0);
    let started = h2.state().generation.jobs_started;
    for _ in 0..60 {
        h2.step();
    }
    let s = h2.state();
    assert!(
        s.status
            .messages
            .iter()
            .any(|(_, m)| m.contains("with its saved take")),
        "{:?}",
        s.status.messages
    );
    assert_eq!(s.generation.jobs_started, started, "nothing regenerated");
    assert!(!s.generation.is_running());
    let shown = s.generation.result.as_ref().expect("the saved take");
    assert_eq!(shown.rotations, take.rotations);
    assert_eq!(shown.translations, take.translations);
    assert!(s.preview().is_some());
    drop(h2);

    // Edited and saved without a new take: the old take is not passed off as this document's.
    send(
        &mut h,
        AppCommand::Edit(flexmogen::timeline::Edit::SetLength { frames: 200 }),
    );
    send(&mut h, AppCommand::Ui(UICommand::Save));
    wait(&mut h, "the second save", |s| !s.is_dirty() && s.busy == 0);
    let mut h3 = reopen(dir.path());
    wait(&mut h3, "the second open", |s| {
        s.path.is_some() && s.busy == 0
    });
    assert!(h3
        .state()
        .status
        .messages
        .iter()
        .any(|(_, m)| m.contains("earlier version")));
    assert_eq!(h3.state().timeline().frames(), 200);
}

#[test]
fn undo_brings_the_earlier_take_back_at_once_and_b_compares_takes() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = start(dir.path(), true);
    h.step();
    let done = |s: &Studio| s.generation.result.is_some() && !s.generation.is_running();
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    wait(&mut h, "take A", done);
    let a = h.state().generation.result.clone().unwrap();
    send(
        &mut h,
        AppCommand::Edit(flexmogen::timeline::Edit::SetLength { frames: 120 }),
    );
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    wait(&mut h, "take B", |s| {
        done(s) && s.generation.result.as_ref().unwrap().num_frames() == 120
    });
    let b = h.state().generation.result.clone().unwrap();

    // B shows the previous take, and B again the current one; the document does not change.
    h.key_press(Key::B);
    h.step();
    assert!(h.state().generation.comparing);
    assert!(Arc::ptr_eq(h.state().preview().unwrap(), &a));
    h.key_press(Key::B);
    h.step();
    assert!(!h.state().generation.comparing);
    assert!(Arc::ptr_eq(h.state().preview().unwrap(), &b));

    // Undo the length: take A is the result again, with no generation.
    let jobs = h.state().generation.jobs_started;
    send(&mut h, AppCommand::Ui(UICommand::Undo));
    assert_eq!(h.state().timeline().frames(), a.num_frames() as u32);
    assert!(Arc::ptr_eq(
        h.state().generation.result.as_ref().unwrap(),
        &a
    ));
    assert!(!h.state().generation.is_running());
    assert_eq!(h.state().generation.jobs_started, jobs);
}

#[test]
fn a_missing_reference_is_reported_kept_and_left_out_of_generation() {
    let dir = tempfile::tempdir().unwrap();
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/styles/elderly.bvh");
    let project = dir.path().join("p.json");
    std::fs::write(
        &project,
        format!(
            r#"{{"version": 1, "fps": 30, "frames": 200,
            "text": [{{"start": 0, "end": 200, "prompt": "a person walks forward"}}],
            "style": [{{"start": 0, "end": 100, "clip": "gone/angry.bvh"}},
                      {{"start": 100, "end": 200, "clip": "{}"}}],
            "parts": {{}}}}"#,
            real.display()
        ),
    )
    .unwrap();
    let mut h = start(dir.path(), true);
    h.step();
    send(&mut h, AppCommand::Open(Some(project.clone())));
    wait(&mut h, "the open", |s| s.path.is_some() && s.busy == 0);
    let s = h.state();
    let gone = dir.path().join("gone/angry.bvh");
    assert!(
        s.status
            .messages
            .iter()
            .any(|(sev, m)| *sev == flexmogen::app::Severity::Error
                && m.contains(&gone.display().to_string())),
        "{:?}",
        s.status.messages
    );
    assert_eq!(s.timeline().style_clips().count(), 2, "the clip is kept");
    assert_eq!(s.compiled.style.len(), 1, "and left out of generation");
    assert_eq!(s.compiled.style[0].reference, real);
    h.get_by_label_contains("(file missing)");

    // The error is also a toast, which stays after later messages take the status line.
    h.step();
    assert!(h
        .state()
        .toasts
        .iter()
        .any(|t| t.text.contains("angry.bvh")));
    h.state_mut().status.info("a later message");
    h.step();
    assert_eq!(h.state().toasts.len(), 1);
    h.get_by_label("Dismiss").click();
    h.step();
    assert!(h.state().toasts.is_empty());

    // Saving keeps the clip and its reference as written.
    send(&mut h, AppCommand::Ui(UICommand::Save));
    wait(&mut h, "the save", |s| !s.is_dirty() && s.busy == 0);
    let text = std::fs::read_to_string(&project).unwrap();
    assert!(text.contains("gone/angry.bvh"), "{text}");

    // The file comes back: the next Generate uses it.
    std::fs::create_dir_all(dir.path().join("gone")).unwrap();
    std::fs::copy(&real, &gone).unwrap();
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    assert_eq!(h.state().compiled.style.len(), 2);
}

#[test]
fn a_lock_regenerates_nothing_and_later_takes_inpaint_around_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = start(dir.path(), true);
    h.step();
    let done = |s: &Studio| s.generation.result.is_some() && !s.generation.is_running();
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    wait(&mut h, "the first take", done);
    let jobs = h.state().generation.jobs_started;
    let lock = flexmogen::timeline::Edit::SetLock {
        start: 100,
        end: 200,
        locked: true,
    };
    send(&mut h, AppCommand::Edit(lock));
    assert_eq!(h.state().timeline().locks(), &[(100, 200)]);
    assert!(!h.state().generation.is_running());
    assert_eq!(
        h.state().generation.jobs_started,
        jobs,
        "a lock is no condition"
    );
    // A new seed regenerates everything else, around the locked frames.
    send(&mut h, AppCommand::NewSeed);
    send(&mut h, AppCommand::Ui(UICommand::Generate));
    wait(&mut h, "the second take", done);
    let frames = h.state().timeline().frames();
    assert_eq!(h.state().generation.last_range, Some(0..frames));
    assert_eq!(
        h.state().generation.locks,
        std::iter::once(100..200).collect::<Vec<_>>()
    );
}

#[test]
fn a_blend_is_set_in_the_inspector_and_reaches_the_conditions() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = start(dir.path(), true);
    h.step();
    h.get_by_label("text clip: a person waves with the right hand")
        .click();
    h.step();
    h.step();
    h.get_by_label("Blend in");
    let id = h.state().timeline().text_tracks()[0].clips[1].id;
    send(
        &mut h,
        AppCommand::Edit(flexmogen::timeline::Edit::SetBlend { id, frames: 30 }),
    );
    assert_eq!(h.state().compiled.text[1].blend_in, 30);
    send(&mut h, AppCommand::Ui(UICommand::Undo));
    assert_eq!(h.state().compiled.text[1].blend_in, 0, "one undo step");
}
