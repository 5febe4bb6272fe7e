//! The panels around the timeline: menu bar, status bar, style library (left), inspector and
//! generation controls (right), the viewport placeholder (centre) and the modals. They read state and
//! send [`AppCommand`]s; nothing here edits the document directly.

mod files;
mod generation;
mod inspector;
mod library;
mod modals;

use std::sync::mpsc::Sender;

use eframe::egui::{self, Color32, Response, RichText, Ui};

use super::commands::{AppCommand, Menu, UICommand};
use super::timeline_widget::{format_frame, TimelineWidget};
use super::{Severity, Studio};
use crate::timeline::Edit;

fn send(tx: &Sender<AppCommand>, c: AppCommand) {
    let _ = tx.send(c);
}

/// A drag sends gesture updates (one undo step at release); a typed value is one edit.
fn gesture_or_edit(resp: &Response, edit: Edit, tx: &Sender<AppCommand>) {
    if resp.dragged() {
        send(tx, AppCommand::GestureUpdate(edit));
    } else if resp.changed() {
        send(tx, AppCommand::Edit(edit));
    }
    if resp.drag_stopped() {
        send(tx, AppCommand::GestureEnd);
    }
}

const ERROR_RED: Color32 = Color32::from_rgb(255, 110, 100);

impl Studio {
    pub(super) fn panels(&mut self, ui: &mut Ui) {
        let tx = self.tx.clone();
        egui::Panel::top("menu_bar").show(ui, |ui| {
            egui::MenuBar::new().ui(ui, |ui| self.menu_bar(ui, &tx));
        });
        egui::Panel::bottom("status_bar")
            .exact_size(24.0)
            .show(ui, |ui| self.status_bar(ui));
        let tl_height = TimelineWidget::desired_height(self.timeline()) + 36.0;
        egui::Panel::bottom("timeline")
            .resizable(true)
            .default_size(tl_height)
            .min_size(120.0)
            .show(ui, |ui| self.timeline_panel(ui, &tx));
        egui::Panel::left("library")
            .resizable(true)
            .default_size(210.0)
            .min_size(160.0)
            .show(ui, |ui| self.library_panel(ui, &tx));
        egui::Panel::right("inspector")
            .resizable(true)
            .default_size(300.0)
            .min_size(240.0)
            .show(ui, |ui| {
                // Generate, Stop and the progress stay in view however long the inspector gets.
                egui::Panel::bottom("run controls")
                    .resizable(false)
                    .show(ui, |ui| {
                        ui.add_space(4.0);
                        self.run_controls(ui, &tx);
                        self.generation_status(ui);
                    });
                egui::ScrollArea::vertical().show(ui, |ui| {
                    self.inspector(ui, &tx);
                    ui.add_space(8.0);
                    ui.separator();
                    self.generation_panel(ui, &tx);
                });
            });
        egui::CentralPanel::default().show(ui, |ui| self.viewport_panel(ui));
    }

    fn command_button(&self, ui: &mut Ui, cmd: UICommand, tx: &Sender<AppCommand>) {
        let enabled = match cmd {
            UICommand::Undo => self.editor.can_undo(),
            UICommand::Redo => self.editor.can_redo(),
            UICommand::Duplicate | UICommand::Delete | UICommand::Copy => {
                !self.view.selection.is_empty()
            }
            UICommand::Paste => !self.clipboard.is_empty(),
            UICommand::Export(_) => self.generation.result.is_some(),
            UICommand::ClearCharacter => self.character.is_some(),
            UICommand::CompareTakes => {
                self.generation.comparing || self.generation.previous_take().is_some()
            }
            _ => true,
        };
        let text = match (cmd, &self.character) {
            (UICommand::ChooseCharacter, Some(c)) => format!(
                "Character… ({})",
                c.path.file_name().unwrap_or_default().to_string_lossy()
            ),
            _ => cmd.text().to_string(),
        };
        let mut b = egui::Button::new(text);
        if let Some(sc) = cmd.primary_shortcut() {
            b = b.shortcut_text(ui.ctx().format_shortcut(&sc));
        }
        let checked = match cmd {
            UICommand::ToggleSnap => Some(self.view.snap.enabled),
            UICommand::CompareTakes => Some(self.generation.comparing),
            _ => None,
        };
        if let Some(c) = checked {
            b = b.selected(c);
        }
        let r = ui.add_enabled(enabled, b);
        let r = match cmd {
            UICommand::Export(_) => r.on_disabled_hover_text("Generate the motion first"),
            UICommand::ChooseCharacter => r.on_hover_text(
                "Export on your own rig (BVH, or a skinned GLB/glTF): its joint names, hierarchy \
                 and rest pose, the path scaled by its leg length",
            ),
            _ => r,
        };
        if r.clicked() {
            send(tx, AppCommand::Ui(cmd));
            ui.close();
        }
    }

    fn menu_items(&self, ui: &mut Ui, menu: Menu, tx: &Sender<AppCommand>) {
        for cmd in UICommand::ALL.iter().filter(|c| c.menu() == menu) {
            self.command_button(ui, *cmd, tx);
        }
    }

    fn menu_bar(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.menu_button("File", |ui| {
            self.menu_items(ui, Menu::File, tx);
            ui.checkbox(&mut self.export_loop_only, "Export the loop region only");
            ui.menu_button("Recent", |ui| {
                if self.recent.is_empty() {
                    ui.label(RichText::new("no recent projects").weak());
                }
                for p in &self.recent {
                    if ui.button(p.display().to_string()).clicked() {
                        send(tx, AppCommand::Open(Some(p.clone())));
                        ui.close();
                    }
                }
            });
            ui.separator();
            if ui.button("Quit").clicked() {
                send(tx, AppCommand::Quit);
                ui.close();
            }
        });
        ui.menu_button("Edit", |ui| self.menu_items(ui, Menu::Edit, tx));
        ui.menu_button("View", |ui| self.menu_items(ui, Menu::View, tx));
        ui.menu_button("Playback", |ui| self.menu_items(ui, Menu::Playback, tx));
        ui.menu_button("Help", |ui| self.menu_items(ui, Menu::Help, tx));
    }

    /// The error toasts, bottom right above the status bar; a click on one dismisses it.
    pub(in crate::app) fn toasts_ui(&mut self, ui: &mut Ui) {
        if self.toasts.is_empty() {
            return;
        }
        let now = ui.input(|i| i.time);
        let mut dismissed = None;
        egui::Area::new(egui::Id::unique("error toasts"))
            .order(egui::Order::Foreground)
            .anchor(egui::Align2::RIGHT_BOTTOM, egui::vec2(-12.0, -34.0))
            .interactable(true)
            .show(ui.ctx(), |ui| {
                ui.set_max_width(420.0);
                for (i, t) in self.toasts.iter_mut().enumerate() {
                    let r = egui::Frame::popup(ui.style())
                        .stroke(egui::Stroke::new(1.0, ERROR_RED))
                        .show(ui, |ui| {
                            ui.horizontal_top(|ui| {
                                ui.label(RichText::new(&t.text).color(ERROR_RED));
                                ui.small_button("Dismiss").clicked()
                            })
                            .inner
                        });
                    if r.inner {
                        dismissed = Some(i);
                    }
                    if r.response.hovered() {
                        t.since = now;
                    }
                }
            });
        if let Some(i) = dismissed {
            self.toasts.remove(i);
        }
    }

    fn status_bar(&mut self, ui: &mut Ui) {
        ui.horizontal_centered(|ui| {
            if self.busy > 0 {
                ui.spinner();
            }
            let (shown, changes_in) = self.status.shown_at(std::time::Instant::now());
            if let Some(d) = changes_in {
                ui.ctx().request_repaint_after(d);
            }
            if shown.is_none() && !self.status.messages.is_empty() {
                // Old news has gone from the line; its history is a hover away.
                let r = ui.label(RichText::new("messages").weak());
                r.on_hover_ui(|ui| message_history(ui, &self.status.messages));
            }
            if let Some((sev, msg)) = shown {
                let text = RichText::new(msg);
                let text = match sev {
                    _ if self.status.last_is_acknowledged() => text.weak(),
                    Severity::Error => text.color(ERROR_RED),
                    Severity::Info => text,
                };
                let r = ui.label(text);
                if self.status.messages.len() > 1 {
                    r.on_hover_ui(|ui| message_history(ui, &self.status.messages));
                }
            }
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                let doc = self.editor.timeline();
                ui.label(format!(
                    "frame {} / {}  ·  {:.2} s",
                    self.view.playhead,
                    doc.frames(),
                    self.view.playhead as f32 / doc.fps() as f32
                ));
                if self.profile_ui {
                    if let Some(ms) = self.frame_times.median() {
                        ui.label(format!("ui {ms:.2} ms median  ·"));
                    }
                }
            });
        });
    }

    fn timeline_panel(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.horizontal(|ui| {
            let play = if self.view.playing { "Pause" } else { "Play" };
            if ui
                .button(play)
                .on_hover_text("Play / pause (Space)")
                .clicked()
            {
                send(tx, AppCommand::Ui(UICommand::PlayPause));
            }
            if ui
                .button("|<")
                .on_hover_text("Go to start (Home)")
                .clicked()
            {
                send(tx, AppCommand::Ui(UICommand::GoToStart));
            }
            if ui.button(">|").on_hover_text("Go to end (End)").clicked() {
                send(tx, AppCommand::Ui(UICommand::GoToEnd));
            }
            let doc = self.editor.timeline();
            ui.label(
                RichText::new(format!(
                    "{} / {}",
                    format_frame(self.view.playhead, doc.fps(), self.timeline_ui.unit),
                    format_frame(doc.frames(), doc.fps(), self.timeline_ui.unit)
                ))
                .monospace(),
            );
            ui.separator();
            let mut snap = self.view.snap.enabled;
            if ui
                .checkbox(&mut snap, "Snap")
                .on_hover_text("Snap to frames, clip edges and the playhead")
                .changed()
            {
                send(tx, AppCommand::Ui(UICommand::ToggleSnap));
            }
            let mut seconds = self.view.snap.grid > 0;
            if ui
                .add_enabled(
                    self.view.snap.enabled,
                    egui::Checkbox::new(&mut seconds, "to seconds"),
                )
                .on_hover_text("Snap to whole seconds as well")
                .changed()
            {
                send(
                    tx,
                    AppCommand::SetSnapGrid(if seconds { doc.fps() } else { 0 }),
                );
            }
            if ui
                .button("Fit")
                .on_hover_text("Zoom to show the whole timeline")
                .clicked()
            {
                let w = ui.available_rect_before_wrap().right();
                TimelineWidget::fit(&mut self.view, doc, w);
            }
            ui.label(
                RichText::new(
                    "double-click a lane: add clip · drag: move · edges: resize · S: split · \
                     ctrl+wheel: zoom · shift+drag ruler: loop",
                )
                .weak()
                .small(),
            );
        });
        let mut marks = crate::app::timeline_widget::ClipMarks {
            missing_files: &self.missing_references,
            unknown_prompts: Default::default(),
        };
        for c in self
            .editor
            .timeline()
            .text_tracks()
            .iter()
            .flat_map(|t| &t.clips)
        {
            if self.prompts.place(&c.prompt).is_some_and(|n| n.outside) {
                marks.unknown_prompts.insert(c.id);
            }
        }
        let doc = self.editor.timeline();
        self.timeline_ui
            .show(ui, doc, &mut self.view, &self.library, &marks, tx);
    }

    fn viewport_panel(&mut self, ui: &mut Ui) {
        let mut motion = self.generation.preview.motion.clone();
        // On the character, where it is shown and the take has been put on it.
        let on = self
            .character
            .as_ref()
            .filter(|_| self.character_view.show)
            .zip(motion.as_ref().filter(|_| self.generation.preview.is_final))
            .and_then(|(c, m)| {
                self.character_view
                    .on_character(m)
                    .map(|on| (c, on.clone()))
            });
        let label = match (&motion, self.generation.preview.is_final) {
            (Some(m), true) if self.generation.comparing => {
                format!("PREVIOUS take · {} frames (B: current)", m.num_frames())
            }
            // A take of other conditions than the timeline's (an edit since, auto off, or a job
            // still to come) says so.
            (Some(m), true) if self.generation.current_take(&self.compiled).is_none() => {
                let next = if self.generation.is_running() {
                    "regenerating"
                } else if self.generation.pending_in(ui.input(|i| i.time)).is_some() {
                    "regenerating soon"
                } else {
                    "Generate (ctrl+G) to update"
                };
                format!(
                    "OUT OF DATE: the timeline changed since this take · {} frames · {next}",
                    m.num_frames()
                )
            }
            (Some(m), true) => format!("result · {} frames", m.num_frames()),
            (Some(_), false) => "denoising preview".to_string(),
            (None, _) => "no motion generated yet".to_string(),
        };
        let label = match on {
            Some((c, m)) => {
                motion = Some(m);
                let name = c.path.file_name().unwrap_or_default().to_string_lossy();
                format!("{label} · on {name}")
            }
            None => label,
        };
        self.view3d.on_character = self.character.as_ref().map(|_| self.character_view.show);
        self.view3d.ui(
            ui,
            motion.as_deref(),
            self.view.playhead as usize,
            self.viewport.frame_character,
            &label,
        );
        if let Some(show) = self.view3d.on_character {
            self.character_view.show = show;
        }
    }
}

/// The last dozen status messages, newest first (the status line's hover).
fn message_history(ui: &mut Ui, messages: &[(Severity, String)]) {
    for (s, m) in messages.iter().rev().take(12) {
        let t = RichText::new(m);
        ui.label(if *s == Severity::Error {
            t.color(ERROR_RED)
        } else {
            t
        });
    }
}
