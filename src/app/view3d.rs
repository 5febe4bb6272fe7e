//! The central panel: the wgpu [`Viewport`] showing the latest preview or result at the timeline's
//! playhead, with a small toolbar (camera presets, ghosts, follow, frame). The renderer exists only
//! when eframe runs on wgpu; tests (and a failed GPU start) get a plain placeholder instead.

use eframe::egui::{self, Color32, RichText, Ui};
use eframe::egui_wgpu;

use crate::motion::Motion;
use crate::viewport::{scene, PassConfig, Preset, SceneOptions, Viewport};

pub struct View3d {
    viewport: Option<Viewport>,
    /// Why there is no renderer, for the placeholder.
    unavailable: String,
    pub options: SceneOptions,
    /// Keep the camera over the character while playing (the viewport's, kept here so it persists
    /// and holds before the renderer exists).
    pub follow: bool,
    /// `ViewportRequests::frame_character` already handled.
    framed: u64,
    /// The "on character" box: `None` without a character, else whether the take is drawn on it.
    pub on_character: Option<bool>,
}

impl Default for View3d {
    fn default() -> Self {
        View3d {
            viewport: None,
            unavailable: "no GPU renderer in this session".into(),
            options: SceneOptions::default(),
            follow: true,
            framed: 0,
            on_character: None,
        }
    }
}

impl View3d {
    /// Create the renderer in eframe's wgpu state (`pass` must describe eframe's render pass).
    pub fn attach(&mut self, render_state: Option<&egui_wgpu::RenderState>, pass: PassConfig) {
        match render_state {
            Some(rs) => match Viewport::new(rs, pass) {
                Ok(v) => self.viewport = Some(v),
                Err(e) => self.unavailable = e.to_string(),
            },
            None => self.unavailable = "eframe is not running on wgpu".into(),
        }
    }

    pub fn has_renderer(&self) -> bool {
        self.viewport.is_some()
    }

    /// Draw the toolbar and the view. `motion` is what to show (preview or result), `frame` the
    /// playhead, `frame_requests` the F-key counter, `label` a one-line state for the corner.
    pub fn ui(
        &mut self,
        ui: &mut Ui,
        motion: Option<&Motion>,
        frame: usize,
        frame_requests: u64,
        label: &str,
    ) {
        let scene = motion
            .map(|m| scene::from_motion(m, frame, &self.options))
            .unwrap_or_default();
        ui.horizontal(|ui| {
            for p in Preset::ALL {
                if ui.small_button(p.name()).clicked() {
                    if let Some(v) = &mut self.viewport {
                        v.set_preset(p, &scene);
                    }
                }
            }
            ui.separator();
            ui.checkbox(&mut self.options.ghosts.enabled, "ghosts");
            ui.checkbox(&mut self.options.show_trajectory, "path");
            if let Some(show) = &mut self.on_character {
                ui.checkbox(show, "on character")
                    .on_hover_text("Draw the take on the chosen character (File > Character…)");
            }
            if let Some(v) = &mut self.viewport {
                ui.checkbox(&mut self.follow, "follow");
                v.follow = self.follow;
            }
            if ui
                .small_button("frame (F)")
                .on_hover_text("fit the character in view")
                .clicked()
            {
                if let Some(v) = &mut self.viewport {
                    v.frame(&scene);
                }
            }
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                ui.label(RichText::new(label).weak().small());
            });
        });
        if frame_requests != self.framed {
            self.framed = frame_requests;
            if let Some(v) = &mut self.viewport {
                v.frame(&scene);
            }
        }
        match &mut self.viewport {
            Some(v) => {
                v.ui(ui, &scene);
            }
            None => placeholder(ui, &self.unavailable, motion.is_some()),
        }
    }
}

fn placeholder(ui: &mut Ui, why: &str, has_motion: bool) {
    let rect = ui.available_rect_before_wrap();
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 4.0, Color32::from_gray(22));
    let what = if has_motion {
        "motion ready"
    } else {
        "no motion generated yet"
    };
    painter.text(
        rect.center(),
        egui::Align2::CENTER_CENTER,
        format!("3D viewport unavailable ({why}) · {what}"),
        egui::FontId::proportional(13.0),
        Color32::from_gray(120),
    );
    ui.allocate_rect(rect, egui::Sense::hover());
}
