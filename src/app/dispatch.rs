//! The app's command dispatch: every [`AppCommand`] and [`UICommand`] lands here, once per frame,
//! and becomes an edit, a file task, a generation request or a view change.

use super::commands::Dialog;
use super::*;

/// The style clips' files that are not there (resolved paths, each once).
pub(super) fn missing_files(tl: &Timeline) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = Vec::new();
    for c in tl.style_clips() {
        let p = tl.resolve_reference(&c.reference);
        if !p.is_file() && !out.contains(&p) {
            out.push(p);
        }
    }
    out
}

impl Studio {
    /// Drain the command channel: the one place that changes the document.
    pub fn handle_commands(&mut self, now: f64) {
        while let Ok(c) = self.rx.try_recv() {
            self.command(c, now);
        }
    }

    pub(super) fn command(&mut self, c: AppCommand, now: f64) {
        match c {
            AppCommand::Ui(u) => self.ui_command(u, now),
            AppCommand::Edit(e) => {
                let what = edit_name(&e);
                let asked = e.clone();
                match self.editor.apply(e) {
                    Ok(a) => {
                        self.view.select_created(&a);
                        self.status.acknowledge();
                        if let Some(note) = clamp_note(&asked, &a, self.editor.timeline()) {
                            self.status.info(note);
                        }
                        self.document_changed(now);
                    }
                    Err(err) => self.status.error(format!("Cannot {what}: {err}")),
                }
            }
            AppCommand::GestureUpdate(e) => {
                // A drag against a wall fails harmlessly: the previous preview stays.
                if self.editor.update_gesture(e).is_ok() {
                    self.document_changed(now);
                }
            }
            AppCommand::GestureEnd => {
                self.editor.end_gesture();
                self.status.acknowledge();
            }
            AppCommand::GestureCancel => {
                self.editor.cancel_gesture();
                self.document_changed(now);
            }
            AppCommand::AddTextClipAndEdit { track, start, end } => {
                match self.editor.apply(Edit::AddTextClip {
                    track,
                    start,
                    end,
                    prompt: String::new(),
                }) {
                    Ok(a) => {
                        self.view.select_created(&a);
                        if let Some(&id) = a.created.first() {
                            self.timeline_ui.editing = Some(InlineEdit::new(id, String::new()));
                        }
                        self.document_changed(now);
                    }
                    Err(err) => self.status.error(format!("Cannot add a text clip: {err}")),
                }
            }
            AppCommand::Open(p) => self.guard(Guarded::Open(p)),
            AppCommand::SaveAs(None) => self.dialog(Dialog::SaveProject),
            AppCommand::SaveAs(Some(p)) => self.save_to(p, true),
            AppCommand::Export(f, None) => self.dialog(Dialog::Export(f)),
            AppCommand::Export(f, Some(p)) => self.export(f, p),
            AppCommand::ImportStyle(None) => self.dialog(Dialog::ImportStyle),
            AppCommand::SetCharacter(None) => self.dialog(Dialog::Character),
            AppCommand::SetCharacter(Some(p)) => self.load_character(p),
            AppCommand::ImportStyle(Some(p)) => {
                self.import_style(p);
            }
            AppCommand::DropFiles { paths, target } => {
                let mut next = target;
                for p in paths {
                    let is_project = p
                        .extension()
                        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
                    if is_project {
                        self.guard(Guarded::Open(Some(p)));
                        continue;
                    }
                    // The library check (read + retarget, off the UI thread) decides; a clip is
                    // placed only when it passes, so a bad file changes nothing but the log.
                    let p = self.import_style(p);
                    if let Some((lane, start)) = next {
                        self.pending_drops.push((p, lane, start));
                        next = Some((lane, start + timeline_widget::NEW_STYLE_FRAMES));
                    }
                }
            }
            AppCommand::NewSeed => {
                use std::hash::BuildHasher;
                let seed = std::collections::hash_map::RandomState::new().hash_one(now.to_bits())
                    % 1_000_000;
                let mut s = *self.timeline().sampler();
                s.seed = seed;
                self.command(AppCommand::Edit(Edit::SetSampler(s)), now);
            }
            AppCommand::CancelGeneration => self.generation.cancel(),
            AppCommand::SetAutoGenerate(on) => self.generation.auto = on,
            AppCommand::SetSnapGrid(frames) => self.view.snap.grid = frames,
            AppCommand::Restore(yes) => {
                if let Some(ModalState::Recovery(r)) = self.modal.take() {
                    if yes {
                        let Recovered { timeline, project } = *r;
                        self.replace_document(timeline, project.clone(), now);
                        self.force_dirty = true;
                        self.status
                            .info("Restored the autosaved work; save it to keep it.");
                        // The project's saved take comes back with it: the current take if the
                        // work is as saved, else the one its locks keep frames from.
                        if let Some(path) = project {
                            self.spawn_task(move || TaskDone::RestoredTake {
                                take: project::load_take(&project::take_path(&path))
                                    .map(|t| t.map(Box::new))
                                    .map_err(|e| e.to_string()),
                                path,
                            });
                        }
                    } else {
                        self.discard_recovery();
                        self.status.info("Discarded the autosaved work.");
                    }
                }
            }
            AppCommand::Confirm(answer) => {
                if let Some(ModalState::Unsaved(g)) = self.modal.take() {
                    match answer {
                        Confirmation::Save => {
                            self.after_save = Some(g);
                            self.ui_command(UICommand::Save, now);
                        }
                        Confirmation::Discard => self.run_guarded(g),
                        Confirmation::Cancel => {}
                    }
                }
            }
            AppCommand::Quit => self.guard(Guarded::Quit),
            AppCommand::DialogClosed => self.status.info("No file chosen."),
            AppCommand::NoPortal(kind) => {
                self.builtin_files = true;
                self.status.info(
                    "This desktop has no file-chooser portal: using FlexMoGen's own file browser.",
                );
                let start = self.dialog_start(kind);
                self.open_browser(kind, start);
            }
            AppCommand::BrowserChose(kind, path) => self.browser_chose(kind, path),
        }
    }

    pub(super) fn ui_command(&mut self, u: UICommand, now: f64) {
        let sel = self.view.selected();
        let frames = self.timeline().frames();
        match u {
            UICommand::New => self.guard(Guarded::New),
            UICommand::Open => self.guard(Guarded::Open(None)),
            UICommand::Save => match self.path.clone() {
                Some(p) => self.save_to(p, false),
                None => self.command(AppCommand::SaveAs(None), now),
            },
            UICommand::SaveAs => self.command(AppCommand::SaveAs(None), now),
            UICommand::Export(f) => self.command(AppCommand::Export(f, None), now),
            UICommand::ImportStyle => self.command(AppCommand::ImportStyle(None), now),
            UICommand::ChooseCharacter => self.command(AppCommand::SetCharacter(None), now),
            UICommand::ClearCharacter => {
                self.character_view.reset();
                if self.character.take().is_some() {
                    self.status
                        .info("Exports put the motion on the model skeleton.");
                }
            }
            UICommand::Undo => {
                self.timeline_ui.editing = None;
                if self.editor.undo() {
                    self.document_changed(now);
                }
            }
            UICommand::Redo => {
                self.timeline_ui.editing = None;
                if self.editor.redo() {
                    self.document_changed(now);
                }
            }
            UICommand::Duplicate if !sel.is_empty() => {
                self.command(AppCommand::Edit(Edit::Duplicate { ids: sel }), now)
            }
            UICommand::Delete if !sel.is_empty() => {
                self.command(AppCommand::Edit(Edit::Delete { ids: sel }), now)
            }
            UICommand::Copy if !sel.is_empty() => {
                self.clipboard = self.editor.timeline().copy_clips(&sel);
                self.status
                    .info(format!("Copied {} clip(s).", self.clipboard.len()));
            }
            UICommand::Paste if !self.clipboard.is_empty() => {
                let clips = self.clipboard.clone();
                let at = i64::from(self.view.playhead);
                self.command(AppCommand::Edit(Edit::Paste { clips, at }), now)
            }
            UICommand::Paste => self
                .status
                .info("Nothing to paste: copy clips first (select them, ctrl+C)."),
            UICommand::Duplicate | UICommand::Delete | UICommand::Copy => self
                .status
                .info("Select a clip first (click it on the timeline)."),
            UICommand::SplitAtPlayhead => {
                let ph = self.view.playhead;
                let under: Vec<ClipId> = self
                    .timeline()
                    .clips_at(ph)
                    .into_iter()
                    .filter(|id| sel.contains(id))
                    .collect();
                let ids = (!under.is_empty()).then_some(under);
                self.command(AppCommand::Edit(Edit::SplitAt { ids, frame: ph }), now);
            }
            UICommand::SelectAll => {
                self.view.selection = self.timeline().clip_ids().into_iter().collect();
            }
            UICommand::PlayPause => self.view.playing = !self.view.playing,
            UICommand::StepBack => self.view.playhead = self.view.playhead.saturating_sub(1),
            UICommand::StepBack10 => self.view.playhead = self.view.playhead.saturating_sub(10),
            UICommand::StepForward => {
                self.view.playhead = (self.view.playhead + 1).min(frames.saturating_sub(1))
            }
            UICommand::StepForward10 => {
                self.view.playhead = (self.view.playhead + 10).min(frames.saturating_sub(1))
            }
            UICommand::GoToStart => self.view.playhead = 0,
            UICommand::GoToEnd => self.view.playhead = frames.saturating_sub(1),
            UICommand::AddMarker => {
                let n = self.timeline().markers().len() + 1;
                let edit = Edit::AddMarker {
                    frame: self.view.playhead,
                    name: format!("Marker {n}"),
                };
                self.command(AppCommand::Edit(edit), now);
            }
            UICommand::NextMarker | UICommand::PreviousMarker => {
                let ph = self.view.playhead;
                let tl = self.timeline();
                let to = if u == UICommand::NextMarker {
                    tl.marker_after(ph)
                } else {
                    tl.marker_before(ph)
                };
                match to.map(|m| m.frame) {
                    Some(f) => self.view.playhead = f.min(frames.saturating_sub(1)),
                    None => self.status.info("No marker that way."),
                }
            }
            UICommand::FrameViewport => self.viewport.frame_character += 1,
            UICommand::CompareTakes => {
                let msg = if self.generation.toggle_compare() {
                    "Showing the previous take (B shows the current one again)."
                } else if self.generation.previous_take().is_some() {
                    "Showing the current take."
                } else {
                    "No previous take to compare with yet."
                };
                self.status.info(msg);
            }
            UICommand::CycleTimeUnit => self.timeline_ui.unit = self.timeline_ui.unit.next(),
            UICommand::ToggleSnap => self.view.snap.enabled = !self.view.snap.enabled,
            UICommand::Generate => {
                if !self.missing_references.is_empty() {
                    // Files put back since the open count again (a few stats, on request only).
                    let before = self.missing_references.len();
                    self.missing_references.retain(|p| !p.is_file());
                    if self.missing_references.len() != before {
                        self.status
                            .info("A missing style file is back; it is used again.");
                        self.compiled = self.compile_document();
                    }
                }
                let notify = self.notify();
                self.generation.start(&self.compiled, now, notify);
            }
            UICommand::ShowShortcuts => self.modal = Some(ModalState::Shortcuts),
            UICommand::AboutModel => self.modal = Some(ModalState::AboutModel),
        }
    }

    /// Run `g` now, or ask first when it would drop unsaved changes.
    pub(super) fn guard(&mut self, g: Guarded) {
        if self.is_dirty() {
            self.modal = Some(ModalState::Unsaved(g));
        } else {
            self.run_guarded(g);
        }
    }

    pub(super) fn run_guarded(&mut self, g: Guarded) {
        let now = self.ctx.as_ref().map_or(0.0, |c| c.input(|i| i.time));
        match g {
            Guarded::New => {
                let mut tl = Timeline::new(NEW_DOCUMENT_FRAMES);
                tl.set_project_dir(None);
                self.replace_document(tl, None, now);
                self.status.info("New project.");
            }
            Guarded::Open(None) => self.dialog(Dialog::OpenProject),
            Guarded::Open(Some(path)) => {
                // Opening counts as confirmed now; load off the UI thread.
                self.force_dirty = false;
                self.spawn_task(move || {
                    let result = project::load(&path)
                        .map(Box::new)
                        .map_err(|e| e.to_string());
                    let take = project::load_take(&project::take_path(&path))
                        .map(|t| t.map(Box::new))
                        .map_err(|e| e.to_string());
                    let missing = result
                        .as_ref()
                        .map_or_else(|_| Vec::new(), |tl| missing_files(tl));
                    TaskDone::Loaded {
                        path,
                        result,
                        take,
                        missing,
                    }
                });
            }
            Guarded::Quit => {
                self.discard_recovery();
                self.allow_close = true;
                if let Some(c) = &self.ctx {
                    c.send_viewport_cmd(egui::ViewportCommand::Close);
                }
            }
        }
    }
}

/// What a typed edit became when the timeline clamped it (a clip keeps at least
/// [`crate::timeline::MIN_CLIP_FRAMES`] frames and stays clear of its neighbours), said rather than
/// done silently.
fn clamp_note(asked: &Edit, applied: &crate::timeline::Applied, doc: &Timeline) -> Option<String> {
    let why = format!(
        "a clip keeps at least {} frames, inside the project and clear of its neighbours",
        crate::timeline::MIN_CLIP_FRAMES
    );
    match *asked {
        Edit::ResizeStart { id, new } => {
            let got = doc.clip(id)?.1.start();
            (i64::from(got) != new).then(|| format!("Start set to {got}, not {new}: {why}."))
        }
        Edit::ResizeEnd { id, new } => {
            let got = doc.clip(id)?.1.end();
            (i64::from(got) != new).then(|| format!("End set to {got}, not {new}: {why}."))
        }
        Edit::Move { delta, .. } if applied.changed && applied.delta != delta => Some(format!(
            "Moved by {} frames, not {delta}: {why}.",
            applied.delta
        )),
        _ => None,
    }
}

/// What an edit does, for error messages ("Cannot split at frame 12: …").
fn edit_name(e: &Edit) -> &'static str {
    match e {
        Edit::AddTextClip { .. } => "add a text clip",
        Edit::AddStyleClip { .. } => "add a style clip",
        Edit::Move { .. } => "move",
        Edit::ResizeStart { .. } | Edit::ResizeEnd { .. } => "resize",
        Edit::SplitAt { .. } => "split",
        Edit::Duplicate { .. } => "duplicate",
        Edit::Paste { .. } => "paste",
        Edit::Delete { .. } => "delete",
        Edit::SetPrompt { .. } => "set the prompt",
        Edit::SetStrength { .. } => "set the strength",
        Edit::SetReference { .. } => "set the reference",
        Edit::MoveToLane { .. } => "move to that lane",
        Edit::SetMute { .. } | Edit::SetSolo { .. } => "change the lane",
        Edit::AddTextTrack { .. } | Edit::RemoveTextTrack { .. } | Edit::RenameTextTrack { .. } => {
            "change the text tracks"
        }
        Edit::SetLoop { .. } => "set the loop",
        Edit::SetLock { .. } => "change the locked frames",
        Edit::SetBlend { .. } => "set the blend",
        Edit::AddMarker { .. } => "add a marker",
        Edit::RemoveMarker { .. } => "remove the marker",
        Edit::RenameMarker { .. } => "rename the marker",
        Edit::MoveMarker { .. } => "move the marker",
        Edit::SetLength { .. } => "change the length",
        Edit::SetSampler(_) => "change the sampler",
    }
}
