//! The style library panel (left): the reference clips to drag onto style lanes, and importing more.

use std::sync::mpsc::Sender;

use eframe::egui::{self, RichText, Ui};

use super::{send, ERROR_RED};
use crate::app::commands::AppCommand;
use crate::app::library::{EntryState, LibraryEntry, StyleDrag};
use crate::app::Studio;

impl Studio {
    pub(super) fn library_panel(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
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
            if style_entry(ui, e, selected) {
                clicked = Some(i);
            }
        }
        if let Some(i) = clicked {
            self.library.selected = Some(i);
        }
        ui.add_space(8.0);
        import_controls(ui, tx, &self.library.entries);
    }
}

/// One library row, a drag source once the clip has checked out; true when clicked.
fn style_entry(ui: &mut Ui, e: &LibraryEntry, selected: bool) -> bool {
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
            // A long file name ends in "…" on one line (the tooltip has the whole path).
            .truncate()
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
            drag_preview(ui, &e.name);
        }
    }
    r.clicked()
}

/// A drag payload alone shows nothing under the pointer: this label says what is being dragged.
fn drag_preview(ui: &Ui, name: &str) {
    ui.ctx().set_cursor_icon(egui::CursorIcon::Grabbing);
    if let Some(p) = ui.ctx().pointer_interact_pos() {
        egui::Area::new(egui::Id::unique("style drag preview"))
            .order(egui::Order::Tooltip)
            .fixed_pos(p + egui::vec2(12.0, 4.0))
            .interactable(false)
            .show(ui.ctx(), |ui| {
                egui::Frame::popup(ui.style()).show(ui, |ui| {
                    ui.label(format!("style: {name}"));
                });
            });
    }
}

/// The path being typed lives in egui's temp data, so the panel keeps no state of its own for it. It
/// stays after "Import path" until the library holds that clip checked, so a failed import's typo
/// can be fixed.
fn import_controls(ui: &mut Ui, tx: &Sender<AppCommand>, entries: &[LibraryEntry]) {
    if ui
        .button("Import BVH…")
        .on_hover_text("Add a reference clip of any skeleton (retargeted onto the model's)")
        .clicked()
    {
        send(tx, AppCommand::ImportStyle(None));
    }
    ui.label(RichText::new("…or import by path:").weak().small());
    let id = egui::Id::unique("import path");
    let sent_id = egui::Id::unique("import path sent");
    let mut path: String = ui.data_mut(|d| d.get_temp(id).unwrap_or_default());
    let r = ui.add(
        egui::TextEdit::singleline(&mut path)
            .hint_text("/path/to/clip.bvh")
            .desired_width(f32::INFINITY),
    );
    let enter = r.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
    if (ui.button("Import path").clicked() || enter) && !path.trim().is_empty() {
        send(tx, AppCommand::ImportStyle(Some(path.trim().into())));
        ui.data_mut(|d| d.insert_temp(sent_id, true));
    }
    let sent = ui.data(|d| d.get_temp(sent_id).unwrap_or(false)) && !r.changed();
    let typed = std::path::absolute(path.trim()).ok();
    let imported = typed.is_some_and(|t| {
        entries
            .iter()
            .any(|e| e.path == t && matches!(e.state, EntryState::Ready { .. }))
    });
    if sent && imported {
        path.clear();
    }
    ui.data_mut(|d| d.insert_temp(sent_id, sent && !imported));
    ui.data_mut(|d| d.insert_temp(id, path));
}
