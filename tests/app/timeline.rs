//! UI tests that drive the real widgets through egui_kittest: clips are found by their accesskit
//! labels and moved with raw pointer events, as a user would.

use crate::common;

use std::path::PathBuf;
use std::time::Duration;

use eframe::egui::{self, Event, Key, Modifiers, PointerButton, Pos2};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;

use flexmogen::app::commands::{AppCommand, UICommand};
use flexmogen::app::generation::SimulatedBackend;
use flexmogen::app::{AppConfig, Studio};
use flexmogen::timeline::{BodyPart, ClipRef, LaneId, Timeline};

use common::{app_config as config, app_window as start};

fn harness(dir: &std::path::Path) -> Harness<'static, Studio> {
    let mut c = config();
    c.recovery_path = Some(dir.join("recovery.json"));
    start(c)
}

/// Whether the status log has a message containing `text`.
fn logged(s: &Studio, text: &str) -> bool {
    s.status.messages.iter().any(|(_, m)| m.contains(text))
}

/// Step until `done` holds (background threads: library checks, saves, loads).
fn wait(h: &mut Harness<'static, Studio>, what: &str, done: impl Fn(&Studio) -> bool) {
    common::wait_until(h, what, Duration::from_secs(30), done);
}

fn library_ready(s: &Studio) -> bool {
    s.library.entries.len() >= 7 && !s.library.is_checking()
}

fn x_of(h: &Harness<'static, Studio>, lane_left: f32, frame: f32) -> f32 {
    let v = &h.state().view;
    lane_left + (frame - v.scroll_frame) * v.pixels_per_frame
}

fn press(h: &Harness<'static, Studio>, pos: Pos2, pressed: bool, modifiers: Modifiers) {
    h.event(Event::PointerButton {
        pos,
        button: PointerButton::Primary,
        pressed,
        modifiers,
    });
}

fn double_click(h: &mut Harness<'static, Studio>, pos: Pos2) {
    h.hover_at(pos);
    for _ in 0..2 {
        press(h, pos, true, Modifiers::NONE);
        press(h, pos, false, Modifiers::NONE);
    }
    h.step();
}

/// Press, move in a few steps, release: a real drag.
fn drag(h: &mut Harness<'static, Studio>, from: Pos2, to: Pos2) {
    h.hover_at(from);
    h.drag_at(from);
    for k in 1..=4 {
        h.hover_at(from + (to - from) * (k as f32 / 4.0));
    }
    h.drop_at(to);
    h.step();
    h.step();
}

fn text_clips(t: &Timeline) -> Vec<(u32, u32, String)> {
    t.text_tracks()[0]
        .clips
        .iter()
        .map(|c| (c.start, c.end, c.prompt.clone()))
        .collect()
}

fn lane_rect(h: &Harness<'static, Studio>, label: &str) -> egui::Rect {
    h.get_by_label(label).rect()
}

#[test]
fn author_a_timeline_with_the_real_widgets() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);

    // A new, empty document (the demo is not dirty, so no modal).
    h.state()
        .sender()
        .send(AppCommand::Ui(UICommand::New))
        .unwrap();
    h.step();
    h.step();
    let empty = h.state().timeline().clone();
    assert!(text_clips(&empty).is_empty());
    assert!(
        h.state().generation.pending_in(0.0).is_none() && !h.state().generation.is_running(),
        "an empty new project starts no generation"
    );

    // Double-click the text lane at frame 30: a clip appears with its prompt open for typing.
    let lane = lane_rect(&h, "text track 0");
    let at = Pos2::new(x_of(&h, lane.left(), 30.4), lane.center().y);
    double_click(&mut h, at);
    h.step();
    h.step();
    assert_eq!(h.state().timeline().text_tracks()[0].clips.len(), 1);
    assert!(
        h.state().timeline_ui.editing.is_some(),
        "inline editor open"
    );
    h.event(Event::Text("a person walks".into()));
    h.step();
    // Bare-key shortcuts do nothing while typing.
    h.key_press(Key::Space);
    h.step();
    assert!(!h.state().view.playing, "space typed, not play");
    h.key_press(Key::Enter);
    h.step();
    h.step();
    let clips = text_clips(h.state().timeline());
    assert_eq!(clips, vec![(30, 90, "a person walks".into())]);
    h.get_by_label("text clip: a person walks");

    // Drag it 40 frames right: one undo step.
    let before_drag = h.state().timeline().clone();
    let c = h.get_by_label("text clip: a person walks").rect();
    let ppf = h.state().view.pixels_per_frame;
    drag(&mut h, c.center(), c.center() + egui::vec2(40.0 * ppf, 0.0));
    assert_eq!(
        text_clips(h.state().timeline()),
        vec![(70, 130, "a person walks".into())]
    );
    assert!(!h.state().editor.in_gesture(), "gesture closed on release");

    // Resize its right edge 20 frames longer.
    let c = h.get_by_label("text clip: a person walks").rect();
    let edge = Pos2::new(c.right() - 2.0, c.center().y);
    drag(&mut h, edge, edge + egui::vec2(20.0 * ppf, 0.0));
    assert_eq!(
        text_clips(h.state().timeline()),
        vec![(70, 150, "a person walks".into())]
    );

    // Click in the ruler to put the playhead at frame 100, select the clip, press S.
    let ruler = h.get_by_label("timeline ruler").rect();
    let at = Pos2::new(x_of(&h, ruler.left(), 100.0), ruler.center().y);
    h.hover_at(at);
    press(&h, at, true, Modifiers::NONE);
    press(&h, at, false, Modifiers::NONE);
    h.step();
    assert_eq!(h.state().view.playhead, 100);
    // Let the double-click window pass, so the next click is a single click.
    h.run_steps(30);
    h.get_by_label("text clip: a person walks").click();
    h.step();
    h.key_press(Key::S);
    h.step();
    h.step();
    assert_eq!(
        text_clips(h.state().timeline()),
        vec![
            (70, 100, "a person walks".into()),
            (100, 150, "a person walks".into())
        ]
    );
    let after_split = h.state().timeline().clone();

    // Undo split, resize and drag: the drag was exactly one step.
    for _ in 0..3 {
        h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
        h.step();
    }
    h.step();
    assert_eq!(
        *h.state().timeline(),
        before_drag,
        "three undos: before the drag"
    );
    // Then the prompt and the added clip.
    for _ in 0..2 {
        h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
        h.step();
    }
    h.step();
    assert_eq!(
        *h.state().timeline(),
        empty,
        "undo back to the empty document"
    );
    for _ in 0..5 {
        h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
        h.step();
    }
    h.step();
    assert_eq!(
        *h.state().timeline(),
        after_split,
        "redo back to the same document"
    );

    // Drag "elderly" from the library onto the legs lane.
    let lib = h.get_by_label_contains("elderly").rect();
    let legs = lane_rect(&h, "legs lane");
    let target = Pos2::new(x_of(&h, legs.left(), 200.0), legs.center().y);
    drag(&mut h, lib.center(), target);
    let legs_clips = &h.state().timeline().part_lane(BodyPart::Legs).clips;
    assert_eq!(legs_clips.len(), 1, "dropped on the legs lane");
    assert!(legs_clips[0].reference.ends_with("elderly.bvh"));
    assert!((198..=202).contains(&legs_clips[0].start));
    h.get_by_label_contains("style clip on legs lane: elderly");

    // The context menu of the spine lane adds a style clip from the library too.
    let spine = lane_rect(&h, "spine lane");
    let at = Pos2::new(x_of(&h, spine.left(), 20.0), spine.center().y);
    h.hover_at(at);
    h.event(Event::PointerButton {
        pos: at,
        button: PointerButton::Secondary,
        pressed: true,
        modifiers: Modifiers::NONE,
    });
    h.event(Event::PointerButton {
        pos: at,
        button: PointerButton::Secondary,
        pressed: false,
        modifiers: Modifiers::NONE,
    });
    h.step();
    h.step();
    h.get_by_label("Add style clip here").hover();
    h.step();
    h.step();
    h.get_by_label("active").click();
    h.step();
    h.step();
    let spine_clips = &h.state().timeline().part_lane(BodyPart::Spine).clips;
    assert_eq!(spine_clips.len(), 1, "added from the context menu");
    assert!(spine_clips[0].reference.ends_with("active.bvh"));

    // Save to a temp path, open it again: the same document.
    let path = dir.path().join("proj").join("scene.json");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    h.state()
        .sender()
        .send(AppCommand::SaveAs(Some(path.clone())))
        .unwrap();
    wait(&mut h, "the save", |s| s.busy == 0 && !s.is_dirty());
    assert!(path.exists());
    let saved = h.state().timeline().clone();
    h.state()
        .sender()
        .send(AppCommand::Ui(UICommand::New))
        .unwrap();
    h.step();
    h.step();
    assert!(h.state().timeline().text_tracks()[0].clips.is_empty());
    h.state()
        .sender()
        .send(AppCommand::Open(Some(path.clone())))
        .unwrap();
    wait(&mut h, "the load", |s| s.busy == 0 && s.path.is_some());
    assert_eq!(*h.state().timeline(), saved, "reopened equal");
    let (lane, clip) = h
        .state()
        .timeline()
        .clip(h.state().timeline().part_lane(BodyPart::Legs).clips[0].id)
        .unwrap();
    assert_eq!(lane, LaneId::Part(BodyPart::Legs));
    if let ClipRef::Style(s) = clip {
        assert!(h
            .state()
            .timeline()
            .resolve_reference(&s.reference)
            .exists());
    }
}

#[test]
fn unsaved_changes_ask_before_new_and_errors_reach_the_status_bar() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    // Make the demo dirty: delete a clip with the Delete key.
    h.get_by_label("text clip: a person walks forward").click();
    h.step();
    h.key_press(Key::Delete);
    h.step();
    h.step();
    assert!(h.state().is_dirty());
    assert!(h.state().window_title().starts_with('*'));
    h.key_press_modifiers(Modifiers::COMMAND, Key::N);
    h.step();
    h.step();
    h.get_by_label("Unsaved changes");
    h.get_by_label("Cancel").click();
    h.step();
    h.step();
    assert!(h.state().modal.is_none());
    assert_eq!(
        h.state().timeline().text_tracks()[0].clips.len(),
        1,
        "work kept"
    );

    // Opening a broken file shows its name and the reason, and keeps the document.
    let bad = dir.path().join("broken.json");
    std::fs::write(&bad, "{ not json").unwrap();
    h.key_press_modifiers(Modifiers::COMMAND, Key::N);
    h.step();
    h.step();
    h.get_by_label("Discard").click();
    h.step();
    h.step();
    assert!(h.state().timeline().text_tracks()[0].clips.is_empty());
    h.state()
        .sender()
        .send(AppCommand::Open(Some(bad.clone())))
        .unwrap();
    wait(&mut h, "the failed load", |s| {
        s.busy == 0 && s.status.last().is_some_and(|m| m.1.contains("broken.json"))
    });
    assert_eq!(
        h.state().status.last().unwrap().0,
        flexmogen::app::Severity::Error
    );

    // Importing a file that is not BVH is refused with the file and reason.
    let not_bvh = dir.path().join("nope.bvh");
    std::fs::write(&not_bvh, "hello").unwrap();
    h.state()
        .sender()
        .send(AppCommand::ImportStyle(Some(not_bvh)))
        .unwrap();
    wait(&mut h, "the import check", |s| {
        s.status
            .last()
            .is_some_and(|m| m.1.starts_with("Cannot use"))
    });
    assert!(h.state().status.last().unwrap().1.contains("nope.bvh"));
}

#[test]
fn ui_frames_are_fast() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    for _ in 0..60 {
        h.step();
    }
    let median = h.state().frame_times.median().unwrap();
    // Generous for debug builds on a busy CI machine; release frames are far below.
    assert!(median < 16.0, "median UI frame {median:.2} ms");
}

#[test]
fn every_edit_is_journaled_and_the_next_start_offers_it_back() {
    let dir = tempfile::tempdir().unwrap();
    let recovery = dir.path().join("recovery.json");
    let mut c = config();
    c.recovery_path = Some(recovery.clone());
    let mut h = start(c);
    wait(&mut h, "the style library", library_ready);
    h.get_by_label("text clip: a person walks forward").click();
    h.step();
    h.key_press(Key::Delete);
    h.step();
    let tx = h.state().sender();
    tx.send(AppCommand::Edit(flexmogen::timeline::Edit::SetLength {
        frames: 321,
    }))
    .unwrap();
    tx.send(AppCommand::NewSeed).unwrap();
    h.step();
    let edited = h.state().timeline().clone();
    assert_eq!(edited.frames(), 321);
    // No clean exit: the window is dropped right after the last edit, as a crash would end it.
    drop(h);

    // Next start: the modal offers the autosave; Restore brings it back, unsaved.
    let rec = flexmogen::timeline::project::load_recovery_from(&recovery)
        .unwrap()
        .expect("a recovery file");
    let mut c = AppConfig::new(Box::new(SimulatedBackend {
        step_time: Duration::from_millis(1),
    }));
    c.recovery_path = Some(recovery.clone());
    c.recovered = Some(rec);
    let mut h = Harness::builder()
        .with_size([1280.0, 800.0])
        .with_step_dt(1.0 / 60.0)
        .build_ui_state(|ui, s: &mut Studio| s.ui(ui), Studio::new(c));
    h.step();
    h.get_by_label("Restore unsaved work?");
    h.get_by_label("Restore").click();
    h.step();
    h.step();
    assert!(h.state().modal.is_none());
    assert_eq!(*h.state().timeline(), edited);
    assert!(h.state().is_dirty(), "restored work is unsaved until saved");
}

#[test]
fn quit_and_discard_leaves_nothing_to_recover() {
    use flexmogen::app::commands::Confirmation;
    use flexmogen::app::{Guarded, ModalState};
    let dir = tempfile::tempdir().unwrap();
    let recovery = dir.path().join("recovery.json");
    let mut c = config();
    c.recovery_path = Some(recovery.clone());
    let mut h = start(c);
    wait(&mut h, "the style library", library_ready);
    let tx = h.state().sender();
    tx.send(AppCommand::NewSeed).unwrap();
    wait(&mut h, "the journal", |_| recovery.exists());
    // File > Quit with unsaved work asks; Discard quits.
    h.state_mut().modal = Some(ModalState::Unsaved(Guarded::Quit));
    tx.send(AppCommand::Confirm(Confirmation::Discard)).unwrap();
    for _ in 0..10 {
        h.step();
    }
    drop(h);
    assert!(
        flexmogen::timeline::project::load_recovery_from(&recovery)
            .unwrap()
            .is_none(),
        "discarded work is gone: the next start offers nothing"
    );
}

#[test]
fn a_restored_document_keeps_its_locked_frames_from_the_saved_take() {
    use flexmogen::timeline::project::{self, Recovered};
    use flexmogen::timeline::Edit;
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("shot.json");
    let mut tl = Timeline::demo();
    tl.apply(Edit::SetLock {
        start: 0,
        end: 120,
        locked: true,
    })
    .unwrap();
    project::save(&shot, &tl).unwrap();
    // The take saved beside it: not a rest pose, so it cannot be mistaken for a fresh one.
    let mut take = flexmogen::motion::Motion::rest(
        flexmogen::motion::rig::skeleton(),
        tl.fps() as f32,
        tl.frames() as usize,
    );
    take.rotations_mut(50)[3] = glam::Quat::from_rotation_x(0.7);
    let fp = project::fingerprint(&tl.compile(), Some(dir.path()));
    project::save_take(&project::take_path(&shot), &take, &fp, None).unwrap();
    // The work then changed (another seed) and was lost without a clean exit.
    let mut sampler = *tl.sampler();
    sampler.seed += 1;
    let mut changed = tl.clone();
    changed.apply(Edit::SetSampler(sampler)).unwrap();

    let mut c = AppConfig::new(Box::new(SimulatedBackend {
        step_time: Duration::from_millis(1),
    }));
    c.recovery_path = Some(dir.path().join("recovery.json"));
    c.recovered = Some(Recovered {
        timeline: changed,
        project: Some(shot.clone()),
    });
    let mut h = Harness::builder()
        .with_size([1280.0, 800.0])
        .with_step_dt(1.0 / 60.0)
        .build_ui_state(|ui, s: &mut Studio| s.ui(ui), Studio::new(c));
    h.state()
        .sender()
        .send(AppCommand::SetAutoGenerate(false))
        .unwrap();
    h.step();
    h.get_by_label("Restore").click();
    wait(&mut h, "the saved take", |s| {
        logged(s, "locked frames are kept from the saved take")
    });
    let result = h.state().generation.result.clone().expect("a take");
    assert_eq!(
        result.rotations(50),
        take.rotations(50),
        "the saved take is the one the locks keep"
    );
    assert_eq!(h.state().generation.locks, vec![0..120]);
}

/// A file dropped from the file manager, as the native integration hands it over.
#[derive(Debug)]
struct Dropped(PathBuf);

impl egui::DroppedFile for Dropped {
    fn path(&self) -> &std::path::Path {
        &self.0
    }
    fn bytes(&self) -> Result<Vec<u8>, String> {
        std::fs::read(&self.0).map_err(|e| e.to_string())
    }
}

fn drop_files(h: &mut Harness<'static, Studio>, at: Pos2, files: &[PathBuf]) {
    h.hover_at(at);
    h.step();
    for f in files {
        h.input_mut()
            .dropped_files
            .push(std::sync::Arc::new(Dropped(f.clone())));
    }
    h.step();
}

fn fixtures(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
            .collect();
    v.sort();
    v
}

#[test]
fn files_dropped_from_the_file_manager_join_the_library_or_say_why_not() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let before_doc = h.state().timeline().clone();
    let before_lib = h.state().library.entries.len();

    // Every malformed file, dropped onto the legs lane: one error naming each file, no new entry,
    // no clip, the document untouched.
    let bad = fixtures("tests/fixtures/malformed");
    assert!(bad.len() >= 60);
    let legs = lane_rect(&h, "legs lane");
    let at = Pos2::new(x_of(&h, legs.left(), 100.0), legs.center().y);
    drop_files(&mut h, at, &bad);
    wait(&mut h, "the checks", |s| !s.library.is_checking());
    let s = h.state();
    assert_eq!(
        s.library.entries.len(),
        before_lib,
        "no entry for a bad file"
    );
    assert_eq!(*s.timeline(), before_doc, "a bad file changes nothing");
    let errors: Vec<&String> = s
        .status
        .messages
        .iter()
        .filter(|(sev, _)| *sev == flexmogen::app::Severity::Error)
        .map(|(_, m)| m)
        .collect();
    // The log keeps the last 50 messages: each of those errors names its file.
    assert!(errors.len() >= 25, "{} errors", errors.len());
    for m in &errors {
        assert!(
            bad.iter()
                .any(|p| m.contains(&*p.file_name().unwrap().to_string_lossy())),
            "error names its file: {m}"
        );
    }

    // The CMU clips (another skeleton), dropped onto the spine lane at frame 30: each becomes a
    // library entry and a clip on that lane, one after another.
    let cmu = fixtures("tests/fixtures/cmu");
    let spine = lane_rect(&h, "spine lane");
    let at = Pos2::new(x_of(&h, spine.left(), 30.0), spine.center().y);
    drop_files(&mut h, at, &cmu);
    wait(&mut h, "the CMU checks", |s| {
        !s.library.is_checking() && s.timeline().part_lane(BodyPart::Spine).clips.len() == cmu.len()
    });
    let s = h.state();
    assert_eq!(s.library.entries.len(), before_lib + cmu.len());
    let clips = &s.timeline().part_lane(BodyPart::Spine).clips;
    let mut starts: Vec<u32> = clips.iter().map(|c| c.start).collect();
    starts.sort();
    assert!(
        (29..=31).contains(&starts[0]),
        "first clip at the drop frame: {starts:?}"
    );
    for p in &cmu {
        assert!(clips
            .iter()
            .any(|c| c.reference.ends_with(p.file_name().unwrap())));
    }

    // Dropped anywhere else (the viewport), a clip only joins the library.
    let n = h.state().library.entries.len();
    let elsewhere = fixtures("tests/fixtures/bandai");
    drop_files(&mut h, Pos2::new(640.0, 200.0), &elsewhere[..1]);
    wait(&mut h, "the library check", |s| !s.library.is_checking());
    assert_eq!(h.state().library.entries.len(), n + 1);
    assert_eq!(
        h.state().timeline().part_lane(BodyPart::Spine).clips.len(),
        cmu.len()
    );
}

#[test]
fn a_project_given_at_start_is_opened_and_an_unreadable_recovery_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let mut tl = Timeline::demo();
    tl.apply(flexmogen::timeline::Edit::SetLength { frames: 450 })
        .unwrap();
    let p = dir.path().join("shot.json");
    flexmogen::timeline::project::save(&p, &tl).unwrap();
    let mut c = config();
    c.open = Some(p.clone());
    c.startup_notice = Some("The recovery file x: cannot be restored; kept as y".into());
    let mut h = start(c);
    wait(&mut h, "the project", |s| s.timeline().frames() == 450);
    assert_eq!(h.state().path.as_deref(), Some(p.as_path()));
    assert!(!h.state().is_dirty());
    assert!(
        logged(h.state(), "kept as y"),
        "the notice is not in the status log"
    );
}

#[test]
fn the_project_length_is_typed_in_the_generation_panel_and_undone() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let before = h.state().timeline().clone();
    assert_eq!(before.frames(), 400);
    // A drag value turns into a text field on click; select its text, type, confirm.
    h.get_by_label("Project length").click();
    h.step();
    h.event(Event::Key {
        key: Key::A,
        physical_key: None,
        pressed: true,
        repeat: false,
        modifiers: Modifiers::COMMAND,
    });
    h.event(Event::Text("2000".into()));
    h.step();
    h.key_press(Key::Enter);
    h.step();
    h.step();
    assert_eq!(h.state().timeline().frames(), 2000);
    h.state()
        .sender()
        .send(AppCommand::Ui(UICommand::Undo))
        .unwrap();
    h.step();
    h.step();
    assert_eq!(*h.state().timeline(), before);
}

#[test]
fn a_failed_import_by_path_keeps_the_typed_path_to_fix() {
    use egui_kittest::kittest::NodeT;
    let field = |h: &Harness<'static, Studio>| {
        h.get_by_role(egui::accesskit::Role::TextInput)
            .accesskit_node()
            .value()
            .unwrap_or_default()
            .to_string()
    };
    let import = |h: &mut Harness<'static, Studio>, path: &std::path::Path| {
        h.get_by_role(egui::accesskit::Role::TextInput).click();
        h.step();
        h.event(Event::Text(path.display().to_string()));
        h.step();
        h.get_by_label("Import path").click();
        h.step();
    };
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let typo = dir.path().join("elderlyy.bvh");
    import(&mut h, &typo);
    wait(&mut h, "the failed import", |s| {
        s.status
            .messages
            .iter()
            .any(|(sev, m)| *sev == flexmogen::app::Severity::Error && m.contains("elderlyy.bvh"))
    });
    h.step();
    assert_eq!(
        field(&h),
        typo.display().to_string(),
        "the typo was cleared"
    );

    // Imported, a clip joins the library and the field empties.
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let real = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bandai/dataset-2_walk_elderly_002.bvh");
    import(&mut h, &real);
    wait(&mut h, "the import", |s| {
        s.library.entries.iter().any(|e| {
            e.path == real && matches!(e.state, flexmogen::app::library::EntryState::Ready { .. })
        })
    });
    h.step();
    h.step();
    assert_eq!(field(&h), "");
}

#[test]
fn a_long_library_name_stays_on_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let long = dir
        .path()
        .join("a_very_long_reference_clip_name_from_the_capture_session_of_2026_take_07.bvh");
    std::fs::copy(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/bandai/dataset-2_walk_elderly_002.bvh"),
        &long,
    )
    .unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    h.state()
        .sender()
        .send(AppCommand::ImportStyle(Some(long.clone())))
        .unwrap();
    wait(&mut h, "the import", |s| {
        s.library.entries.iter().any(|e| e.path == long) && !s.library.is_checking()
    });
    h.step();
    // The library row (and the status line naming the clip): one line each, as short names are.
    let one_line = h
        .query_all_by_label_contains("exhausted")
        .map(|n| n.rect().height())
        .fold(f32::INFINITY, f32::min);
    let heights: Vec<f32> = h
        .query_all_by_label_contains("a_very_long_reference")
        .map(|n| n.rect().height())
        .collect();
    assert!(!heights.is_empty());
    assert!(
        heights.iter().all(|&r| r <= one_line + 1.0),
        "{heights:?} vs one line {one_line}"
    );
}

#[test]
fn an_old_error_is_acknowledged_by_the_next_successful_edit() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let send = |h: &Harness<'static, Studio>, e: flexmogen::timeline::Edit| {
        h.state().sender().send(AppCommand::Edit(e)).unwrap()
    };
    send(&h, flexmogen::timeline::Edit::SetLength { frames: 1 });
    h.step();
    assert!(h.state().status.last().unwrap().1.contains("Cannot"));
    assert!(
        !h.state().status.last_is_acknowledged(),
        "a fresh error shows"
    );
    send(&h, flexmogen::timeline::Edit::SetLength { frames: 500 });
    h.step();
    assert!(
        h.state().status.last_is_acknowledged(),
        "the old error still reads as current"
    );
    send(&h, flexmogen::timeline::Edit::SetLength { frames: 0 });
    h.step();
    assert!(!h.state().status.last_is_acknowledged());
}

#[test]
fn clips_copy_and_paste_at_the_playhead_with_their_lanes() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    // Room after the demo's clips.
    h.state()
        .sender()
        .send(AppCommand::Edit(flexmogen::timeline::Edit::SetLength {
            frames: 800,
        }))
        .unwrap();
    h.step();
    h.get_by_label("text clip: a person walks forward").click();
    h.step();
    let before = h.state().timeline().clone();
    let n = before.clip_ids().len();
    h.key_press_modifiers(Modifiers::COMMAND, Key::C);
    h.step();
    assert_eq!(h.state().clipboard.len(), 1);
    let free = before.text_tracks()[0]
        .clips
        .iter()
        .map(|c| c.end)
        .max()
        .unwrap();
    h.state_mut().view.playhead = free;
    h.key_press_modifiers(Modifiers::COMMAND, Key::V);
    h.step();
    let after = h.state().timeline().clone();
    assert_eq!(after.clip_ids().len(), n + 1, "one clip pasted");
    let pasted = after.text_tracks()[0]
        .clips
        .iter()
        .find(|c| c.start == free)
        .expect("a copy at the playhead");
    assert_eq!(pasted.prompt, "a person walks forward");
    // The windowing layer's copy and paste events do the same; a paste that does not fit is said.
    h.event(Event::Copy);
    h.event(Event::Paste(String::new()));
    h.step();
    assert!(
        logged(h.state(), "Cannot paste"),
        "no room at the same place"
    );
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(*h.state().timeline(), before, "one undo step");
}

#[test]
fn the_viewport_says_when_its_take_is_out_of_date() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    let tx = h.state().sender();
    // The test window generates only when asked.
    tx.send(AppCommand::Ui(UICommand::Generate)).unwrap();
    wait(&mut h, "the first take", |s| {
        library_ready(s) && s.generation.result.is_some() && !s.generation.is_running()
    });
    assert!(h.query_by_label_contains("OUT OF DATE").is_none());
    tx.send(AppCommand::SetAutoGenerate(false)).unwrap();
    tx.send(AppCommand::NewSeed).unwrap();
    h.step();
    h.step();
    assert!(
        h.query_by_label_contains("OUT OF DATE").is_some(),
        "an edit with auto off leaves the old take on screen, marked"
    );
    tx.send(AppCommand::Ui(UICommand::Generate)).unwrap();
    wait(&mut h, "the new take", |s| {
        !s.generation.is_running() && s.generation.current_take(&s.compiled).is_some()
    });
    assert!(h.query_by_label_contains("OUT OF DATE").is_none());
}

#[test]
fn status_messages_expire_but_an_unanswered_error_stays() {
    use flexmogen::app::STATUS_SECONDS;
    use std::time::{Duration, Instant};
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let later = Instant::now() + Duration::from_secs_f64(STATUS_SECONDS + 1.0);
    h.state_mut().status.info("Saved.");
    assert!(h.state().status.shown_at(Instant::now()).0.is_some());
    assert!(
        h.state().status.shown_at(later).0.is_none(),
        "old news goes"
    );
    let send = |h: &Harness<'static, Studio>, e: flexmogen::timeline::Edit| {
        h.state().sender().send(AppCommand::Edit(e)).unwrap()
    };
    send(&h, flexmogen::timeline::Edit::SetLength { frames: 1 });
    h.step();
    let later = Instant::now() + Duration::from_secs_f64(STATUS_SECONDS + 1.0);
    assert!(
        h.state().status.shown_at(later).0.is_some(),
        "an error stays until the user goes on"
    );
    send(&h, flexmogen::timeline::Edit::SetLength { frames: 500 });
    h.step();
    let later = Instant::now() + Duration::from_secs_f64(STATUS_SECONDS + 1.0);
    assert!(h.state().status.shown_at(later).0.is_none());
}

#[test]
fn recent_projects_imported_styles_and_overlays_persist_across_starts() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state/app_state.json");
    let start_with = |state: &std::path::Path| {
        let mut c = config();
        c.state_path = Some(state.to_path_buf());
        start(c)
    };
    let clip = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bandai/dataset-2_walk_elderly_002.bvh");
    let project = dir.path().join("shot.json");
    {
        let mut h = start_with(&state);
        wait(&mut h, "the style library", library_ready);
        let send =
            |h: &Harness<'static, Studio>, c: AppCommand| h.state().sender().send(c).unwrap();
        send(&h, AppCommand::ImportStyle(Some(clip.clone())));
        send(&h, AppCommand::SaveAs(Some(project.clone())));
        wait(&mut h, "the import and the save", |s| {
            s.busy == 0 && project.exists() && !s.library.is_checking()
        });
        h.state_mut().view3d.options.ghosts.enabled = false;
        h.state_mut().view3d.follow = false;
        send(&h, AppCommand::SetAutoGenerate(false));
        wait(&mut h, "the state file", |_| {
            std::fs::read_to_string(&state).is_ok_and(|t| {
                t.contains("\"ghosts\": false")
                    && t.contains("\"follow\": false")
                    && t.contains("\"auto_generate\": false")
            })
        });
    }
    let mut h = start_with(&state);
    wait(&mut h, "the style library", |s| {
        library_ready(s) && s.library.entries.iter().any(|e| e.path == clip)
    });
    assert_eq!(h.state().recent.first(), Some(&project));
    assert!(!h.state().view3d.options.ghosts.enabled);
    assert!(!h.state().view3d.follow);
    assert!(
        !h.state().generation.auto,
        "auto-regenerate stays off once turned off"
    );
    // A broken state file is reported, not fatal.
    std::fs::write(&state, "{ not json").unwrap();
    let h = start_with(&state);
    assert!(logged(h.state(), "App settings not restored"));
}

#[test]
fn dragging_the_end_marker_sets_the_length_in_one_undo_step_and_the_ruler_counts_timecode() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let before = h.state().timeline().clone();
    assert_eq!(before.frames(), 400);
    let marker = h.get_by_label("project end marker").rect().center();
    let left = lane_rect(&h, "timeline ruler").left();
    let to = Pos2::new(x_of(&h, left, 250.0), marker.y);
    drag(&mut h, marker, to);
    let frames = h.state().timeline().frames();
    assert!((248..=252).contains(&frames), "length {frames}");
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(
        *h.state().timeline(),
        before,
        "one undo step restores length and clips"
    );

    use flexmogen::app::timeline_widget::{format_frame, TimeUnit};
    assert_eq!(format_frame(130, 30, TimeUnit::Timecode), "00:00:04:10");
    assert_eq!(
        format_frame(30 * 3600 + 5, 30, TimeUnit::Timecode),
        "01:00:00:05"
    );
    assert_eq!(format_frame(45, 30, TimeUnit::Seconds), "1.5 s");
    // The inspector takes what the ruler shows.
    use flexmogen::app::timeline_widget::parse_frame;
    assert_eq!(
        parse_frame("00:00:04:10", 30, TimeUnit::Timecode),
        Some(130.0)
    );
    assert_eq!(parse_frame("4:10", 30, TimeUnit::Timecode), Some(130.0));
    assert_eq!(parse_frame("130", 30, TimeUnit::Timecode), Some(130.0));
    assert_eq!(parse_frame("1.5 s", 30, TimeUnit::Seconds), Some(45.0));
    assert_eq!(parse_frame("350 f", 30, TimeUnit::Frames), Some(350.0));
    assert_eq!(parse_frame("1:2:3:4:5", 30, TimeUnit::Timecode), None);
    assert_eq!(parse_frame("soon", 30, TimeUnit::Seconds), None);
    for _ in 0..2 {
        h.get_by_label_contains("Ruler:").click();
        h.step();
    }
    assert_eq!(h.state().timeline_ui.unit, TimeUnit::Timecode);
    h.step();
    h.get_by_label("Ruler: timecode");
}

#[test]
fn a_blend_is_dragged_from_its_grip_in_one_undo_step() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    let before = h.state().timeline().clone();
    let (start, _, _) = text_clips(&before)[1].clone();
    assert_eq!(before.text_tracks()[0].clips[1].blend_in, 0);
    let grip_rect = h
        .get_by_label(&format!(
            "blend in at frame {start} on text track 0: 0 frames"
        ))
        .rect();
    assert!(
        grip_rect.width() >= 12.0 && grip_rect.height() >= 12.0,
        "a grip one can hit: {grip_rect:?}"
    );
    let grip = grip_rect.center();
    let left = lane_rect(&h, "timeline ruler").left();
    // The grip sits at the blend's far end (start + blend / 2): 15 frames right is 30 frames.
    let to = Pos2::new(x_of(&h, left, start as f32 + 15.0), grip.y);
    drag(&mut h, grip, to);
    let blend = h.state().timeline().text_tracks()[0].clips[1].blend_in;
    assert!((28..=32).contains(&blend), "blend {blend}");
    h.step();
    h.get_by_label(&format!(
        "blend in at frame {start} on text track 0: {blend} frames"
    ));
    // The clip itself did not move or resize.
    assert_eq!(text_clips(h.state().timeline()), text_clips(&before));
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(*h.state().timeline(), before, "one undo step");
}

#[test]
fn m_adds_a_marker_at_the_playhead_and_shift_m_jumps_to_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    wait(&mut h, "the style library", library_ready);
    h.state_mut().view.playhead = 40;
    h.key_press(Key::M);
    h.step();
    h.state_mut().view.playhead = 120;
    h.key_press(Key::M);
    h.step();
    let markers: Vec<(u32, String)> = h
        .state()
        .timeline()
        .markers()
        .iter()
        .map(|m| (m.frame, m.name.clone()))
        .collect();
    assert_eq!(
        markers,
        [(40, "Marker 1".to_string()), (120, "Marker 2".to_string())]
    );
    h.state_mut().view.playhead = 0;
    h.key_press_modifiers(Modifiers::SHIFT, Key::M);
    h.step();
    assert_eq!(h.state().view.playhead, 40);
    h.key_press_modifiers(Modifiers::SHIFT, Key::M);
    h.step();
    assert_eq!(h.state().view.playhead, 120);
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::M);
    h.step();
    assert_eq!(h.state().view.playhead, 40);
    // One undo step each.
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(h.state().timeline().markers().len(), 1);
}
