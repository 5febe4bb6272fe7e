//! The app's own file browser drawn as a modal (state and rules in `app::file_browser`).

use std::path::PathBuf;

use eframe::egui::{self, Key, RichText, TextEdit, Ui};

use super::ERROR_RED;
use crate::app::file_browser::{human_size, Entry, FileBrowser, Listing};
use crate::app::generation::Notify;

const LIST_HEIGHT: f32 = 300.0;

/// What the user did with the browser this frame.
pub(in crate::app) enum BrowserOutcome {
    Open,
    Cancelled,
    Chose(PathBuf),
}

/// One frame of the browser. `places` are the shortcuts on the left (name, folder).
pub(in crate::app) fn browser_modal(
    ctx: &egui::Context,
    b: &mut FileBrowser,
    places: &[(String, PathBuf)],
    notify: &Notify,
) -> BrowserOutcome {
    b.poll();
    let mut out = BrowserOutcome::Open;
    let r = egui::Modal::new(egui::Id::unique("file browser")).show(ctx, |ui| {
        ui.set_width(640.0);
        ui.heading(b.purpose.title());
        ui.horizontal(|ui| {
            if ui.button("Up").on_hover_text("The parent folder").clicked() {
                b.up(notify);
            }
            let l = ui.label("Folder");
            let r = ui
                .add(TextEdit::singleline(&mut b.dir_text).desired_width(f32::INFINITY))
                .labelled_by(l.id);
            if r.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter)) {
                if let Some(p) = b.submit_folder(notify) {
                    out = BrowserOutcome::Chose(p);
                }
            }
        });
        ui.separator();
        // A fixed height: the modal is centred on its size, so it must not change between frames.
        ui.horizontal_top(|ui| {
            ui.set_height(LIST_HEIGHT);
            ui.vertical(|ui| {
                ui.set_width(150.0);
                ui.label(RichText::new("Places").strong());
                for (name, path) in places {
                    let r = ui
                        .selectable_label(b.dir == *path, name)
                        .on_hover_text(path.display().to_string());
                    if r.clicked() {
                        b.go_to(path.clone(), notify);
                    }
                }
            });
            ui.separator();
            ui.vertical(|ui| {
                egui::ScrollArea::vertical()
                    .id_salt("file browser listing")
                    .max_height(LIST_HEIGHT)
                    .auto_shrink([false, true])
                    .show(ui, |ui| {
                        if let Some(p) = listing(ui, b, notify) {
                            out = BrowserOutcome::Chose(p);
                        }
                    });
            });
        });
        ui.separator();
        ui.horizontal(|ui| {
            let l = ui.label("File name");
            let r = ui
                .add(TextEdit::singleline(&mut b.name).desired_width(f32::INFINITY))
                .labelled_by(l.id);
            if r.changed() {
                b.replace_armed = None;
            }
            if r.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter)) {
                if let Some(p) = b.confirm(notify) {
                    out = BrowserOutcome::Chose(p);
                }
            }
        });
        if let Some(m) = &b.message {
            ui.colored_label(ERROR_RED, m);
        }
        ui.horizontal(|ui| {
            let types = b.purpose.extensions().join(", ");
            ui.checkbox(&mut b.show_all, "Show all files")
                .on_hover_text(format!("Off: folders and .{types} files only"));
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                if ui.button(b.action_label()).clicked() {
                    if let Some(p) = b.confirm(notify) {
                        out = BrowserOutcome::Chose(p);
                    }
                }
                if ui.button("Cancel").clicked() {
                    out = BrowserOutcome::Cancelled;
                }
            });
        });
    });
    if r.should_close() && matches!(out, BrowserOutcome::Open) {
        out = BrowserOutcome::Cancelled;
    }
    if b.is_loading() {
        ctx.request_repaint_after(std::time::Duration::from_millis(50));
    }
    out
}

/// The folder's entries; a double-clicked file is the choice.
fn listing(ui: &mut Ui, b: &mut FileBrowser, notify: &Notify) -> Option<PathBuf> {
    let entries: Vec<Entry> = match &b.listing {
        Listing::Loading => {
            ui.spinner();
            return None;
        }
        Listing::Failed(e) => {
            ui.colored_label(ERROR_RED, e);
            return None;
        }
        Listing::Ready(_) => b.visible().into_iter().cloned().collect(),
    };
    if entries.is_empty() {
        let types = b.purpose.extensions().join(", ");
        ui.label(RichText::new(format!("No folders or .{types} files here.")).weak());
    }
    let mut chose = None;
    for (i, e) in entries.iter().enumerate() {
        // Folders end in a slash, as in a shell listing (egui's fonts have no folder glyph).
        let text = if e.is_dir {
            RichText::new(format!("{}/", e.name)).strong()
        } else {
            RichText::new(e.name.as_str())
        };
        let r = ui
            .horizontal(|ui| {
                let r = ui.selectable_label(b.selected == Some(i), text);
                if !e.is_dir {
                    ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                        ui.label(RichText::new(human_size(e.size)).weak().small());
                    });
                }
                r
            })
            .inner;
        if r.double_clicked() {
            chose = b.activate(i, notify);
        } else if r.clicked() {
            b.select(i);
        }
    }
    chose
}
