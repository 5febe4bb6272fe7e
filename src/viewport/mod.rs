//! 3D viewport: a wgpu renderer of skeletons that drops into any egui panel.
//!
//! ```ignore
//! // main(): the viewport draws in egui's own pass, which needs MSAA and a depth buffer.
//! let mut options = eframe::NativeOptions::default();
//! PassConfig::RECOMMENDED.apply(&mut options);
//! // app creation:
//! let mut viewport = Viewport::new(render_state, PassConfig::of(&options))?;
//! // each frame, in a central panel:
//! let scene = scene::from_motion(&motion, playback.advance(dt), &SceneOptions::default());
//! viewport.ui(ui, &scene);
//! ```
//! Modules: [`camera`] (orbit camera math), [`playback`] (time control, ghosts), [`scene`] (the
//! plain data drawn, built from a `Motion`), [`geometry`] (CPU-side GPU data), `render` (wgpu).
//! Only `render` and [`Viewport`] touch the GPU or egui input.

pub mod bench;
pub mod camera;
pub mod geometry;
pub mod playback;
mod render;
pub mod scene;

pub use camera::{Aabb, OrbitCamera, Preset};
pub use playback::{GhostFrame, Ghosts, Playback};
pub use scene::{Palette, Scene, SceneOptions, SkeletonInstance};

use eframe::egui;
use eframe::egui_wgpu::{self, wgpu};
use std::sync::Arc;

/// What the last frame cost the GPU side, for the status bar and profiling.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    pub instances: u32,
    pub overlay_vertices: u32,
    pub draw_calls: u32,
    pub sample_count: u32,
    pub size: [u32; 2],
}

/// How eframe sets up egui's render pass, which the viewport draws into: pipelines must match it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PassConfig {
    /// `NativeOptions::multisampling` (0 or 1 = none).
    pub msaa_samples: u32,
    /// `NativeOptions::depth_buffer` bits (16, 24 or 32); 0 = no depth buffer.
    pub depth_bits: u8,
}

/// The default adapter's description (probed once, tens of ms), or `None` without one.
fn default_adapter() -> &'static Option<wgpu::AdapterInfo> {
    static INFO: std::sync::OnceLock<Option<wgpu::AdapterInfo>> = std::sync::OnceLock::new();
    INFO.get_or_init(|| {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .map(|a| a.get_info())
            .ok()
    })
}

/// Whether the default adapter is a software renderer (lavapipe, llvmpipe, SwiftShader): its
/// drawing runs on the CPU cores.
pub fn default_adapter_is_software() -> bool {
    default_adapter().as_ref().is_some_and(is_software)
}

/// Whether `info` describes a software renderer (its drawing runs on the CPU cores).
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

impl PassConfig {
    /// 4× MSAA and a 24-bit depth buffer.
    pub const RECOMMENDED: PassConfig = PassConfig {
        msaa_samples: 4,
        depth_bits: 24,
    };

    /// [`Self::RECOMMENDED`], without MSAA where the default adapter is a software renderer
    /// (lavapipe, llvmpipe, SwiftShader): there 4× MSAA doubles the viewport's frame time
    /// (`flexmogen bench --viewport`). Probes the adapter once (tens of ms).
    pub fn for_default_adapter() -> PassConfig {
        let info = default_adapter();
        let software = default_adapter_is_software();
        if let Some(i) = info.as_ref().filter(|_| software) {
            eprintln!(
                "viewport: software renderer ({}): MSAA off (FLEXMOGEN_MSAA=4 turns it on)",
                i.name
            );
        }
        PassConfig {
            msaa_samples: if software { 1 } else { 4 },
            ..Self::RECOMMENDED
        }
    }

    /// The configuration `options` will give egui's pass.
    pub fn of(options: &eframe::NativeOptions) -> PassConfig {
        PassConfig {
            msaa_samples: options.multisampling as u32,
            depth_bits: options.depth_buffer,
        }
    }

    /// Set `options` up for this configuration (call before `eframe::run_native`).
    pub fn apply(self, options: &mut eframe::NativeOptions) {
        options.multisampling = self.msaa_samples as u16;
        options.depth_buffer = self.depth_bits;
        options.stencil_buffer = 0;
    }

    fn depth_format(self) -> Option<wgpu::TextureFormat> {
        egui_wgpu::depth_format_from_bits(self.depth_bits, 0)
    }
}

/// Why a viewport could not be created.
#[derive(Debug, thiserror::Error)]
pub enum ViewportError {
    #[error(
        "the 3D viewport needs a depth buffer in egui's render pass: set eframe \
         NativeOptions.depth_buffer to 24 (see viewport::PassConfig::apply); got {0} bits"
    )]
    NoDepthBuffer(u8),
}

/// The viewport widget: owns its camera and GPU buffers.
pub struct Viewport {
    pub camera: OrbitCamera,
    /// Keep the camera target over the character's root while playing.
    pub follow: bool,
    gpu: Arc<render::Gpu>,
    device: wgpu::Device,
    buffers: render::Buffers,
    /// Size of the last frame in physical pixels (for the aspect ratio when framing).
    size: [u32; 2],
    /// Frame the character on the first scene that has one.
    needs_framing: bool,
    stats: FrameStats,
}

impl Viewport {
    /// `pass` must describe the app's egui pass (`PassConfig::of(&native_options)`).
    pub fn new(
        render_state: &egui_wgpu::RenderState,
        pass: PassConfig,
    ) -> Result<Viewport, ViewportError> {
        let depth = pass
            .depth_format()
            .ok_or(ViewportError::NoDepthBuffer(pass.depth_bits))?;
        let gpu = Arc::new(render::Gpu::new(
            &render_state.device,
            render_state.target_format,
            pass.msaa_samples.max(1),
            depth,
        ));
        let buffers = render::Buffers::new(&render_state.device, &gpu);
        Ok(Viewport {
            camera: OrbitCamera::default(),
            // On: a walking or running character would otherwise leave the view.
            follow: true,
            gpu,
            device: render_state.device.clone(),
            buffers,
            size: [16, 9],
            needs_framing: true,
            stats: FrameStats::default(),
        })
    }

    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// MSAA samples of the pass drawn into.
    pub fn sample_count(&self) -> u32 {
        self.gpu.sample_count
    }

    pub fn set_preset(&mut self, preset: Preset, scene: &Scene) {
        self.camera.set_preset(preset);
        self.frame(scene);
    }

    /// Fit the scene's character in view (F key); with no character yet, on the first scene that has
    /// one.
    pub fn frame(&mut self, scene: &Scene) {
        match scene.bounds() {
            Some(b) => {
                let aspect = self.aspect();
                self.camera.frame(b, aspect);
                self.needs_framing = false;
            }
            None => self.needs_framing = true,
        }
    }

    fn aspect(&self) -> f32 {
        self.size[0] as f32 / self.size[1].max(1) as f32
    }

    /// Draw `scene` filling the available space; handles camera input when hovered.
    pub fn ui(&mut self, ui: &mut egui::Ui, scene: &Scene) -> egui::Response {
        let (rect, response) =
            ui.allocate_exact_size(ui.available_size(), egui::Sense::click_and_drag());
        let ppp = ui.ctx().pixels_per_point();
        let size = [
            (rect.width() * ppp).round().max(1.0) as u32,
            (rect.height() * ppp).round().max(1.0) as u32,
        ];
        self.size = size;
        self.handle_input(ui, &response, scene, rect);
        if self.needs_framing {
            self.frame(scene);
        }
        if self.follow {
            if let Some(p) = scene.focus() {
                self.camera.follow(p);
            }
        }

        let callback = render::FrameCallback::build(
            &self.gpu,
            &mut self.buffers,
            &self.device,
            scene,
            &self.camera,
            size[0] as f32 / size[1] as f32,
        );
        let instances = callback.capsules.len() as u32;
        self.stats = FrameStats {
            instances,
            overlay_vertices: callback.overlay.len() as u32,
            draw_calls: 1
                + u32::from(!callback.overlay.is_empty())
                + u32::from(callback.opaque > 0)
                + u32::from(instances > callback.opaque),
            sample_count: self.gpu.sample_count,
            size,
        };
        ui.painter()
            .add(egui_wgpu::Callback::new_paint_callback(rect, callback));
        response
    }

    /// Orbit: left drag. Pan: middle drag or shift + left drag. Dolly: wheel. F: frame.
    fn handle_input(
        &mut self,
        ui: &egui::Ui,
        response: &egui::Response,
        scene: &Scene,
        rect: egui::Rect,
    ) {
        let shift = ui.input(|i| i.modifiers.shift);
        let d = response.drag_delta();
        if response.dragged_by(egui::PointerButton::Middle)
            || (shift && response.dragged_by(egui::PointerButton::Primary))
        {
            self.camera.pan(d.x, d.y, rect.height());
        } else if response.dragged_by(egui::PointerButton::Primary) {
            self.camera.orbit(d.x, d.y);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.camera.dolly(scroll / 50.0);
            }
            if ui.input(|i| i.key_pressed(egui::Key::F)) {
                self.frame(scene);
            }
        }
        if response.double_clicked() {
            self.frame(scene);
        }
    }
}
