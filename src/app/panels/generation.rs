//! The generation controls (right): sampler settings under the inspector; generate / stop, the
//! progress and the backend of the running generation in a strip at the panel's foot.

use std::sync::mpsc::Sender;

use eframe::egui::{self, RichText, Ui};

use super::{gesture_or_edit, send, ERROR_RED};
use crate::app::commands::{AppCommand, UICommand};
use crate::app::generation::Progress;
use crate::app::Studio;
use crate::inference::{SamplerSettings, MAX_STEPS};
use crate::timeline::{Edit, MAX_FRAMES, MIN_CLIP_FRAMES};

impl Studio {
    pub(super) fn generation_panel(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.heading("Generation");
        let doc = self.editor.timeline();
        length_row(ui, doc.frames(), doc.fps(), tx);
        let s: SamplerSettings = *doc.sampler();
        sampler_grid(ui, s, tx);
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
    }

    /// Generate / Stop and auto-regenerate: in their own strip at the foot of the right panel
    /// (`panels`), always in view.
    pub(super) fn run_controls(&self, ui: &mut Ui, tx: &Sender<AppCommand>) {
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
    }

    /// Progress, or the auto-generation countdown, or the last result; then what was regenerated,
    /// the last error and the backend.
    pub(super) fn generation_status(&self, ui: &mut Ui) {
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
}

/// The project's length in frames (with its seconds beside it): an undoable edit that trims clips
/// past the new end.
fn length_row(ui: &mut Ui, frames: u32, fps: u32, tx: &Sender<AppCommand>) {
    ui.horizontal(|ui| {
        let l = ui.label("Project length").on_hover_text(
            "Frames in the project; clips past a shorter end are trimmed (undo restores them)",
        );
        let mut f = frames;
        let r = ui
            .add(
                egui::DragValue::new(&mut f)
                    .range(MIN_CLIP_FRAMES..=MAX_FRAMES)
                    .suffix(" f"),
            )
            .labelled_by(l.id);
        gesture_or_edit(&r, Edit::SetLength { frames: f }, tx);
        ui.label(RichText::new(format!("{:.2} s", frames as f32 / fps.max(1) as f32)).weak());
    });
}

/// Each value widget is `labelled_by` its row's label, so assistive tools name it by the setting.
fn sampler_grid(ui: &mut Ui, s: SamplerSettings, tx: &Sender<AppCommand>) {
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
            let hover = format!(
                "w_content: classifier-free guidance on the prompt \
                     (recommended for the shipped model: {:.2})",
                d.w_content
            );
            weight_row(ui, "Text weight", &hover, s.w_content, 5.0, tx, |w_content| {
                SamplerSettings { w_content, ..s }
            });
            let hover = format!(
                "w_style: classifier-free guidance on the style \
                     (recommended for the shipped model: {:.2}; higher follows the references \
                     more closely and switches styles more sharply, at some cost to the prompt)",
                d.w_style
            );
            weight_row(ui, "Style weight", &hover, s.w_style, 5.0, tx, |w_style| {
                SamplerSettings { w_style, ..s }
            });
            let hover = "w_manner: how far each reference's posture (mean joint angles of every body \
                 part it styles) and swing amplitude are imposed on the generated motion, beside \
                 the learned style code: 0 = off, 1 = matched. Works for manners the model never saw; \
                 a reference of another action than the prompt's passes nothing.";
            weight_row(ui, "Posture match", hover, s.manner_weight, 1.0, tx, |manner_weight| {
                SamplerSettings { manner_weight, ..s }
            });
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
}

/// One grid row: a labelled slider over `0..=max` showing `value` with two decimals; moving it sends
/// the sampler settings `with` makes of the new value (a drag is one undo step).
fn weight_row(
    ui: &mut Ui,
    label: &str,
    hover: &str,
    value: f32,
    max: f32,
    tx: &Sender<AppCommand>,
    with: impl Fn(f32) -> SamplerSettings,
) {
    let l = ui.label(label).on_hover_text(hover);
    let mut v = value;
    let r = ui
        .add(
            egui::Slider::new(&mut v, 0.0..=max)
                .show_value(false)
                .text(format!("{value:.2}")),
        )
        .labelled_by(l.id);
    gesture_or_edit(&r, Edit::SetSampler(with(v)), tx);
    ui.end_row();
}

fn progress_text(p: &Progress) -> String {
    match p.eta_seconds() {
        Some(eta) => format!("step {}/{} · ETA {:.1} s", p.step, p.steps, eta),
        None => format!("step {}/{}", p.step, p.steps),
    }
}
