//! The panels around the timeline: menu bar, status bar, style library (left), inspector and
//! generation controls (right), the viewport placeholder (centre) and the modals. They read state and
//! send [`AppCommand`]s; nothing here edits the document directly.

use std::sync::mpsc::Sender;

use eframe::egui::{self, Color32, Response, RichText, Ui};

use super::commands::{AppCommand, Confirmation, Menu, UICommand, BINDINGS};
use super::generation::Progress;
use super::library::{EntryState, StyleDrag};
use super::timeline_widget::{format_frame, lane_color, lane_title, TimelineWidget};
use super::{Guarded, ModalState, Severity, Studio};
use crate::inference::{SamplerSettings, MAX_STEPS};
use crate::timeline::{ClipRef, Edit, LaneId, MAX_STRENGTH};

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
            UICommand::Duplicate | UICommand::Delete => !self.view.selection.is_empty(),
            UICommand::Export(_) => self.generation.result.is_some(),
            _ => true,
        };
        let mut b = egui::Button::new(cmd.text());
        if let Some(sc) = cmd.primary_shortcut() {
            b = b.shortcut_text(ui.ctx().format_shortcut(&sc));
        }
        let checked = match cmd {
            UICommand::ToggleSeconds => Some(self.timeline_ui.show_seconds),
            UICommand::ToggleSnap => Some(self.view.snap.enabled),
            _ => None,
        };
        if let Some(c) = checked {
            b = b.selected(c);
        }
        let r = ui.add_enabled(enabled, b);
        let r = if matches!(cmd, UICommand::Export(_)) {
            r.on_disabled_hover_text("Generate the motion first")
        } else {
            r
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

    fn status_bar(&mut self, ui: &mut Ui) {
        ui.horizontal_centered(|ui| {
            if self.busy > 0 {
                ui.spinner();
            }
            if let Some((sev, msg)) = self.status.last() {
                let text = RichText::new(msg);
                let text = match sev {
                    Severity::Error => text.color(ERROR_RED),
                    Severity::Info => text,
                };
                let r = ui.label(text);
                if self.status.messages.len() > 1 {
                    r.on_hover_ui(|ui| {
                        for (s, m) in self.status.messages.iter().rev().take(12) {
                            let t = RichText::new(m);
                            ui.label(if *s == Severity::Error {
                                t.color(ERROR_RED)
                            } else {
                                t
                            });
                        }
                    });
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
                    format_frame(self.view.playhead, doc.fps(), self.timeline_ui.show_seconds),
                    format_frame(doc.frames(), doc.fps(), self.timeline_ui.show_seconds)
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
        let doc = self.editor.timeline();
        self.timeline_ui
            .show(ui, doc, &mut self.view, &self.library, tx);
    }

    fn library_panel(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.add_space(4.0);
        ui.heading("Style library");
        ui.label(
            RichText::new("Drag a style onto the Style lane or a body-part lane.")
                .weak()
                .small(),
        );
        ui.add_space(4.0);
        if self.library.entries.is_empty() {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label("checking the shipped clips…");
            });
        }
        let mut clicked = None;
        for (i, e) in self.library.entries.iter().enumerate() {
            let selected = self.library.selected == Some(i);
            let (detail, ok) = match &e.state {
                EntryState::Checking => ("checking…".to_string(), false),
                EntryState::Ready { frames } => (
                    format!("{:.1} s", *frames as f32 / crate::motion::FPS as f32),
                    true,
                ),
                EntryState::Invalid(_) => ("invalid".to_string(), false),
            };
            let origin = if e.shipped { "" } else { " · imported" };
            let name = RichText::new(&e.name);
            let name = if matches!(e.state, EntryState::Invalid(_)) {
                name.color(ERROR_RED)
            } else {
                name
            };
            let r = ui.add(
                egui::Button::selectable(selected, name)
                    .right_text(RichText::new(format!("{detail}{origin}")).weak())
                    .min_size(egui::vec2(ui.available_width(), 22.0))
                    .sense(egui::Sense::click_and_drag()),
            );
            let r = match &e.state {
                EntryState::Invalid(why) => r.on_hover_text(why.as_str()),
                _ => r.on_hover_text(format!("{}\ndrag onto a style lane", e.path.display())),
            };
            if ok {
                r.dnd_set_drag_payload(StyleDrag {
                    path: e.path.clone(),
                    name: e.name.clone(),
                });
                if r.dragged() {
                    ui.ctx().set_cursor_icon(egui::CursorIcon::Grabbing);
                    if let Some(p) = ui.ctx().pointer_interact_pos() {
                        egui::Area::new(egui::Id::unique("style drag preview"))
                            .order(egui::Order::Tooltip)
                            .fixed_pos(p + egui::vec2(12.0, 4.0))
                            .interactable(false)
                            .show(ui.ctx(), |ui| {
                                egui::Frame::popup(ui.style()).show(ui, |ui| {
                                    ui.label(format!("style: {}", e.name));
                                });
                            });
                    }
                }
            }
            if r.clicked() {
                clicked = Some(i);
            }
        }
        if let Some(i) = clicked {
            self.library.selected = Some(i);
        }
        ui.add_space(8.0);
        if ui
            .button("Import BVH…")
            .on_hover_text("Add a reference clip of any skeleton (retargeted onto the model's)")
            .clicked()
        {
            send(tx, AppCommand::ImportStyle(None));
        }
        ui.label(RichText::new("…or import by path:").weak().small());
        let id = egui::Id::unique("import path");
        let mut path: String = ui.data_mut(|d| d.get_temp(id).unwrap_or_default());
        let r = ui.add(
            egui::TextEdit::singleline(&mut path)
                .hint_text("/path/to/clip.bvh")
                .desired_width(f32::INFINITY),
        );
        let enter = r.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
        if (ui.button("Import path").clicked() || enter) && !path.trim().is_empty() {
            send(tx, AppCommand::ImportStyle(Some(path.trim().into())));
            path.clear();
        }
        ui.data_mut(|d| d.insert_temp(id, path));
    }

    fn inspector(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.add_space(4.0);
        ui.heading("Inspector");
        let doc = self.editor.timeline();
        let sel = self.view.selected();
        let fps = doc.fps() as f32;
        let clip = match sel.as_slice() {
            [] => {
                ui.label(
                    RichText::new(
                        "Select a clip on the timeline to edit it.\nDouble-click an empty lane to \
                         add one.",
                    )
                    .weak(),
                );
                self.inspector_prompt = None;
                return;
            }
            [id] => doc.clip(*id),
            many => {
                ui.label(format!("{} clips selected", many.len()));
                let style: Vec<_> = many
                    .iter()
                    .filter(|id| matches!(doc.clip(**id), Some((_, ClipRef::Style(_)))))
                    .copied()
                    .collect();
                if let Some((_, ClipRef::Style(first))) = style.first().and_then(|id| doc.clip(*id))
                {
                    let mut s = first.strength;
                    let r = ui.add(egui::Slider::new(&mut s, 0.0..=MAX_STRENGTH).text("strength"));
                    gesture_or_edit(
                        &r,
                        Edit::SetStrength {
                            ids: style,
                            strength: s,
                        },
                        tx,
                    );
                }
                return;
            }
        };
        let Some((lane, clip)) = clip else {
            return;
        };
        let (start, end) = (clip.start(), clip.end());
        egui::Grid::new("inspector grid")
            .num_columns(2)
            .spacing([8.0, 6.0])
            .show(ui, |ui| {
                ui.label("Lane");
                ui.horizontal(|ui| {
                    let (r, p) = ui.allocate_painter(egui::vec2(10.0, 10.0), egui::Sense::hover());
                    p.rect_filled(r.rect, 2.0, lane_color(lane));
                    match &clip {
                        ClipRef::Style(_) => {
                            egui::ComboBox::from_id_salt("lane picker")
                                .selected_text(lane_title(doc, lane))
                                .show_ui(ui, |ui| {
                                    for l in doc.lanes().into_iter().filter(|l| !l.is_text()) {
                                        if ui
                                            .selectable_label(l == lane, lane_title(doc, l))
                                            .clicked()
                                            && l != lane
                                        {
                                            send(
                                                tx,
                                                AppCommand::Edit(Edit::MoveToLane {
                                                    ids: vec![clip.id()],
                                                    lane: l,
                                                }),
                                            );
                                        }
                                    }
                                });
                        }
                        ClipRef::Text(_) => {
                            ui.label(lane_title(doc, lane));
                        }
                    }
                });
                ui.end_row();

                let l = ui.label("Start");
                ui.horizontal(|ui| {
                    let mut s = start;
                    let r = ui
                        .add(egui::DragValue::new(&mut s).range(0..=end).suffix(" f"))
                        .labelled_by(l.id);
                    gesture_or_edit(
                        &r,
                        Edit::ResizeStart {
                            id: clip.id(),
                            new: i64::from(s),
                        },
                        tx,
                    );
                    ui.label(RichText::new(format!("{:.2} s", start as f32 / fps)).weak());
                });
                ui.end_row();
                let l = ui.label("End");
                ui.horizontal(|ui| {
                    let mut e = end;
                    let r = ui
                        .add(
                            egui::DragValue::new(&mut e)
                                .range(start..=doc.frames())
                                .suffix(" f"),
                        )
                        .labelled_by(l.id);
                    gesture_or_edit(
                        &r,
                        Edit::ResizeEnd {
                            id: clip.id(),
                            new: i64::from(e),
                        },
                        tx,
                    );
                    ui.label(RichText::new(format!("{:.2} s", end as f32 / fps)).weak());
                });
                ui.end_row();
                ui.label("Length");
                ui.label(format!(
                    "{} f  ·  {:.2} s",
                    end - start,
                    (end - start) as f32 / fps
                ));
                ui.end_row();

                if let ClipRef::Style(s) = &clip {
                    ui.label("Reference");
                    let resolved = doc.resolve_reference(&s.reference);
                    let name = super::library::style_name(&s.reference);
                    egui::ComboBox::from_id_salt("reference picker")
                        .selected_text(name)
                        .show_ui(ui, |ui| {
                            for e in self.library.usable() {
                                if ui.selectable_label(e.path == resolved, &e.name).clicked() {
                                    send(
                                        tx,
                                        AppCommand::Edit(Edit::SetReference {
                                            ids: vec![clip.id()],
                                            reference: e.path.clone(),
                                        }),
                                    );
                                }
                            }
                        })
                        .response
                        .on_hover_text(resolved.display().to_string());
                    ui.end_row();
                    let l = ui.label("Strength");
                    let mut st = s.strength;
                    let r = ui
                        .add(
                            egui::Slider::new(&mut st, 0.0..=MAX_STRENGTH)
                                .show_value(false)
                                .text(format!("{:.2}", s.strength)),
                        )
                        .labelled_by(l.id);
                    gesture_or_edit(
                        &r,
                        Edit::SetStrength {
                            ids: vec![clip.id()],
                            strength: st,
                        },
                        tx,
                    );
                    ui.end_row();
                }
            });
        if let ClipRef::Text(t) = &clip {
            ui.add_space(4.0);
            ui.label("Prompt");
            let buf = match &mut self.inspector_prompt {
                Some((id, b)) if *id == t.id => b,
                slot => {
                    *slot = Some((t.id, t.prompt.clone()));
                    &mut slot.as_mut().expect("just set").1
                }
            };
            let r = ui.add(
                egui::TextEdit::multiline(buf)
                    .desired_rows(2)
                    .desired_width(f32::INFINITY)
                    .hint_text("a person walks forward")
                    .return_key(None),
            );
            if !r.has_focus() && !r.lost_focus() && *buf != t.prompt {
                // Changed elsewhere (undo, inline edit): follow the document.
                *buf = t.prompt.clone();
            }
            let enter = r.has_focus()
                && ui.input(|i| i.key_pressed(egui::Key::Enter) && !i.modifiers.shift);
            if (r.lost_focus() || enter) && *buf != t.prompt {
                send(
                    tx,
                    AppCommand::Edit(Edit::SetPrompt {
                        id: t.id,
                        prompt: buf.trim().to_string(),
                    }),
                );
            }
            ui.label(
                RichText::new("Enter commits · shift+Enter: new line")
                    .weak()
                    .small(),
            );
        }
        if let LaneId::Part(p) = lane {
            ui.label(
                RichText::new(format!(
                    "Overrides the whole-body style for the {} here.",
                    p.name()
                ))
                .weak()
                .small(),
            );
        }
    }

    fn generation_panel(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.heading("Generation");
        let s: SamplerSettings = *self.editor.timeline().sampler();
        let d = SamplerSettings::default();
        egui::Grid::new("sampler grid")
            .num_columns(2)
            .spacing([8.0, 6.0])
            .show(ui, |ui| {
                let l = ui.label("Steps");
                let mut steps = s.steps;
                let r = ui
                    .add(egui::DragValue::new(&mut steps).range(1..=MAX_STEPS))
                    .labelled_by(l.id);
                gesture_or_edit(&r, Edit::SetSampler(SamplerSettings { steps, ..s }), tx);
                ui.end_row();
                let l = ui
                    .label("Text weight")
                    .on_hover_text(format!(
                        "w_content: classifier-free guidance on the prompt \
                         (recommended for the shipped model: {:.2})",
                        d.w_content
                    ));
                let mut wc = s.w_content;
                let r = ui
                    .add(
                        egui::Slider::new(&mut wc, 0.0..=5.0)
                            .show_value(false)
                            .text(format!("{:.2}", s.w_content)),
                    )
                    .labelled_by(l.id);
                gesture_or_edit(
                    &r,
                    Edit::SetSampler(SamplerSettings { w_content: wc, ..s }),
                    tx,
                );
                ui.end_row();
                let l = ui
                    .label("Style weight")
                    .on_hover_text(format!(
                        "w_style: classifier-free guidance on the style \
                         (recommended for the shipped model: {:.2}; higher follows the references \
                         more closely and switches styles more sharply, at some cost to the prompt)",
                        d.w_style
                    ));
                let mut ws = s.w_style;
                let r = ui
                    .add(
                        egui::Slider::new(&mut ws, 0.0..=5.0)
                            .show_value(false)
                            .text(format!("{:.2}", s.w_style)),
                    )
                    .labelled_by(l.id);
                gesture_or_edit(
                    &r,
                    Edit::SetSampler(SamplerSettings { w_style: ws, ..s }),
                    tx,
                );
                ui.end_row();
                let l = ui.label("Seed");
                ui.horizontal(|ui| {
                    let mut seed = s.seed;
                    let r = ui.add(egui::DragValue::new(&mut seed)).labelled_by(l.id);
                    gesture_or_edit(&r, Edit::SetSampler(SamplerSettings { seed, ..s }), tx);
                    if ui.button("New seed").clicked() {
                        send(tx, AppCommand::NewSeed);
                    }
                });
                ui.end_row();
            });
        let mut foot_lock = s.foot_lock;
        if ui
            .checkbox(&mut foot_lock, "Clean up foot contacts")
            .on_hover_text(
                "Pin planted feet where they land and take their slide off the root's path",
            )
            .changed()
        {
            send(
                tx,
                AppCommand::Edit(Edit::SetSampler(SamplerSettings { foot_lock, ..s })),
            );
        }
        let mut auto = self.generation.auto;
        if ui
            .checkbox(&mut auto, "Regenerate automatically after edits")
            .changed()
        {
            send(tx, AppCommand::SetAutoGenerate(auto));
        }
        ui.horizontal(|ui| {
            let running = self.generation.is_running();
            let g = ui.add(
                egui::Button::new(RichText::new("Generate").strong())
                    .min_size(egui::vec2(90.0, 24.0)),
            );
            if g.on_hover_text("Generate the motion now (ctrl+G)")
                .clicked()
            {
                send(tx, AppCommand::Ui(UICommand::Generate));
            }
            if ui
                .add_enabled(running, egui::Button::new("Stop"))
                .on_hover_text("Cancel the running generation")
                .clicked()
            {
                send(tx, AppCommand::CancelGeneration);
            }
        });
        let now = ui.input(|i| i.time);
        if let Some(p) = self.generation.progress() {
            ui.add(egui::ProgressBar::new(p.fraction()).text(progress_text(&p)));
        } else if self.generation.is_running() {
            ui.add(egui::ProgressBar::new(0.0).text("starting…"));
        } else if let Some(w) = self.generation.pending_in(now) {
            ui.add(egui::ProgressBar::new(0.0).text(format!("starting in {w:.1} s")));
        } else if let Some(m) = &self.generation.result {
            ui.label(format!("Done: {} frames.", m.num_frames()));
        }
        if let Some(r) = &self.generation.last_range {
            ui.label(
                RichText::new(format!("regenerating frames {}–{} only", r.start, r.end))
                    .weak()
                    .small(),
            );
        }
        if let Some(e) = &self.generation.last_error {
            ui.label(RichText::new(e).color(ERROR_RED));
        }
        ui.label(
            RichText::new(format!("backend: {}", self.generation.backend_name()))
                .weak()
                .small(),
        );
        if let Some(line) = self.generation.backend_status() {
            ui.label(RichText::new(line).weak().small());
        }
    }

    fn viewport_panel(&mut self, ui: &mut Ui) {
        let motion = self.generation.preview.motion.clone();
        let label = match (&motion, self.generation.preview.is_final) {
            (Some(m), true) => format!("result · {} frames", m.num_frames()),
            (Some(_), false) => "denoising preview".to_string(),
            (None, _) => "no motion generated yet".to_string(),
        };
        self.view3d.ui(
            ui,
            motion.as_deref(),
            self.view.playhead as usize,
            self.viewport.frame_character,
            &label,
        );
    }

    pub(super) fn modals(&mut self, ui: &mut Ui) {
        let ctx = ui.ctx().clone();
        let tx = self.tx.clone();
        match &self.modal {
            Some(ModalState::Recovery(r)) => {
                let from = r
                    .project
                    .as_ref()
                    .map_or("an unsaved project".to_string(), |p| {
                        p.display().to_string()
                    });
                egui::Modal::new(egui::Id::unique("recovery modal")).show(&ctx, |ui| {
                    ui.set_width(380.0);
                    ui.heading("Restore unsaved work?");
                    ui.label(format!(
                        "FlexMoGen Studio did not close cleanly. An autosave of {from} was found."
                    ));
                    ui.add_space(8.0);
                    ui.horizontal(|ui| {
                        if ui.button("Restore").clicked() {
                            send(&tx, AppCommand::Restore(true));
                        }
                        if ui.button("Discard").clicked() {
                            send(&tx, AppCommand::Restore(false));
                        }
                    });
                });
            }
            Some(ModalState::Unsaved(g)) => {
                let what = match g {
                    Guarded::New => "starting a new project",
                    Guarded::Open(_) => "opening another project",
                    Guarded::Quit => "quitting",
                };
                let r = egui::Modal::new(egui::Id::unique("unsaved modal")).show(&ctx, |ui| {
                    ui.set_width(360.0);
                    ui.heading("Unsaved changes");
                    ui.label(format!("Save the changes to this project before {what}?"));
                    ui.add_space(8.0);
                    ui.horizontal(|ui| {
                        if ui.button("Save").clicked() {
                            send(&tx, AppCommand::Confirm(Confirmation::Save));
                        }
                        if ui.button("Discard").clicked() {
                            send(&tx, AppCommand::Confirm(Confirmation::Discard));
                        }
                        if ui.button("Cancel").clicked() {
                            send(&tx, AppCommand::Confirm(Confirmation::Cancel));
                        }
                    });
                });
                if r.should_close() {
                    send(&tx, AppCommand::Confirm(Confirmation::Cancel));
                }
            }
            Some(ModalState::Shortcuts) => {
                let r = egui::Modal::new(egui::Id::unique("shortcuts modal")).show(&ctx, |ui| {
                    ui.heading("Keyboard shortcuts");
                    egui::Grid::new("shortcut grid")
                        .striped(true)
                        .show(ui, |ui| {
                            for b in BINDINGS {
                                ui.label(
                                    RichText::new(ctx.format_shortcut(&b.shortcut)).monospace(),
                                );
                                ui.label(b.command.text());
                                ui.end_row();
                            }
                        });
                    ui.label(
                        RichText::new("Single-key shortcuts are off while typing in a text field.")
                            .weak(),
                    );
                    ui.button("Close").clicked()
                });
                if r.should_close() || r.inner {
                    self.modal = None;
                }
            }
            None => {}
        }
    }
}

fn progress_text(p: &Progress) -> String {
    match p.eta_seconds() {
        Some(eta) => format!("step {}/{} · ETA {:.1} s", p.step, p.steps, eta),
        None => format!("step {}/{}", p.step, p.steps),
    }
}
