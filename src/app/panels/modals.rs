//! The modal dialogs: restoring an autosave, unsaved changes, the shortcut list.

use eframe::egui::{self, RichText, Ui};

use super::files::{browser_modal, BrowserOutcome};
use super::send;
use crate::app::commands::{AppCommand, Confirmation, BINDINGS};
use crate::app::{Guarded, ModalState, Studio};

impl Studio {
    pub(in crate::app) fn modals(&mut self, ui: &mut Ui) {
        let ctx = ui.ctx().clone();
        let tx = self.tx.clone();
        if matches!(self.modal, Some(ModalState::Files(_))) {
            let places = self.browser_places();
            let notify = self.notify();
            let Some(ModalState::Files(b)) = &mut self.modal else {
                unreachable!("checked above")
            };
            match browser_modal(&ctx, b, &places, &notify) {
                BrowserOutcome::Open => {}
                BrowserOutcome::Cancelled => {
                    self.modal = None;
                    self.status.info("No file chosen.");
                }
                BrowserOutcome::Chose(p) => {
                    let kind = b.purpose;
                    self.modal = None;
                    send(&tx, AppCommand::BrowserChose(kind, p));
                }
            }
            return;
        }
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
            Some(ModalState::AboutModel) => {
                let r = egui::Modal::new(egui::Id::unique("about model modal")).show(&ctx, |ui| {
                    ui.set_width(520.0);
                    ui.heading("About this model");
                    ui.label(RichText::new(self.generation.backend_name()).weak());
                    if let Some(s) = self.generation.backend_status() {
                        ui.label(RichText::new(s).weak().small());
                    }
                    ui.add_space(6.0);
                    match &self.prompts.vocabulary {
                        Some(v) => {
                            ui.label(RichText::new("Trained actions").strong());
                            for a in &v.actions {
                                ui.label(format!("{}  ·  e.g. \"{}\"", a.name, a.captions[0]));
                            }
                            ui.add_space(6.0);
                            ui.label(RichText::new("Trained manners").strong());
                            ui.label(v.manners.join(", "));
                            ui.add_space(6.0);
                            ui.label(
                                RichText::new(format!(
                                    "A prompt counts as outside these actions below a {}.",
                                    v.calibration
                                ))
                                .small(),
                            );
                        }
                        None => {
                            let why = self
                                .prompts
                                .unavailable
                                .clone()
                                .unwrap_or_else(|| "loading…".into());
                            ui.label(format!(
                                "What the model was trained on is not known: {why}."
                            ));
                        }
                    }
                    ui.add_space(8.0);
                    ui.button("Close").clicked()
                });
                if r.should_close() || r.inner {
                    self.modal = None;
                }
            }
            Some(ModalState::Files(_)) | None => {}
        }
    }

    /// The browser's shortcuts: home, the project's folder, the shipped styles, the working folder
    /// and the recent folders (each once, existing ones only).
    fn browser_places(&self) -> Vec<(String, std::path::PathBuf)> {
        let mut out: Vec<(String, std::path::PathBuf)> = Vec::new();
        let mut add = |name: String, p: std::path::PathBuf| {
            if p.is_dir() && !out.iter().any(|(_, q)| *q == p) {
                out.push((name, p));
            }
        };
        if let Some(h) = std::env::var_os("HOME") {
            add("Home".into(), h.into());
        }
        if let Some(d) = self.timeline().project_dir() {
            add("Project folder".into(), d.to_path_buf());
        }
        add("Shipped styles".into(), self.assets_dir.join("styles"));
        if let Ok(d) = std::env::current_dir() {
            add("Working folder".into(), d);
        }
        for d in &self.recent_folders {
            let name = d.file_name().map_or_else(
                || d.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            add(format!("Recent: {name}"), d.clone());
        }
        out
    }
}
