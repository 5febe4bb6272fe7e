//! `flexmogen bench --viewport`: the 3D renderer alone, offscreen, on the adapter wgpu picks (Mesa's
//! lavapipe on a machine without a GPU), so its frame cost is measured apart from egui and the window
//! system. Each frame builds the scene from the motion at the next frame (CPU), uploads, draws and
//! waits for the GPU: the whole cost of a new pose on screen.

use super::render::{Buffers, FrameCallback, Gpu};
use super::scene::{self, SceneOptions};
use super::OrbitCamera;
use crate::motion::Motion;
use eframe::egui_wgpu::wgpu;
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct ViewportBenchOptions {
    pub width: u32,
    pub height: u32,
    /// Timed frames per configuration (after 10 warm-up frames).
    pub frames: usize,
}

impl Default for ViewportBenchOptions {
    fn default() -> Self {
        ViewportBenchOptions {
            width: 1280,
            height: 720,
            frames: 120,
        }
    }
}

/// What a benchmark frame draws: everything, or everything but one part, or nothing (the cost of
/// clearing and resolving alone), so the report says where the time goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Drawn {
    All,
    NoBackground,
    NoOverlay,
    NoCapsules,
    Nothing,
}

impl Drawn {
    fn label(self) -> &'static str {
        match self {
            Drawn::All => "all",
            Drawn::NoBackground => "no background",
            Drawn::NoOverlay => "no overlay",
            Drawn::NoCapsules => "no capsules",
            Drawn::Nothing => "nothing (clear+resolve)",
        }
    }

    /// Leave this configuration's parts out of `frame`.
    fn apply(self, frame: &mut FrameCallback) {
        use Drawn::*;
        if matches!(self, NoCapsules | Nothing) {
            frame.capsules.clear();
            frame.opaque = 0;
        }
        if matches!(self, NoOverlay | Nothing) {
            frame.overlay.clear();
        }
        if matches!(self, NoBackground | Nothing) {
            frame.background = false;
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewportBenchRow {
    pub msaa: u32,
    pub ghosts: bool,
    pub drawn: Drawn,
    pub instances: usize,
    pub median_ms: f64,
    pub p90_ms: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewportBenchReport {
    pub adapter: String,
    pub width: u32,
    pub height: u32,
    pub rows: Vec<ViewportBenchRow>,
}

impl std::fmt::Display for ViewportBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "viewport offscreen {}×{} on {}",
            self.width, self.height, self.adapter
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "  msaa {}  ghosts {:<5}  {:<22} {:>4} capsules  median {:6.2} ms ({:5.1} fps)  p90 {:6.2} ms",
                r.msaa,
                r.ghosts,
                r.drawn.label(),
                r.instances,
                r.median_ms,
                1000.0 / r.median_ms,
                r.p90_ms
            )?;
        }
        Ok(())
    }
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Render `motion` frame after frame at MSAA 4 and 1, with and without ghosts.
pub fn run(motion: &Motion, o: &ViewportBenchOptions) -> Result<ViewportBenchReport, String> {
    if motion.num_frames() == 0 {
        return Err("the motion has no frames".into());
    }
    let (device, queue, info) = open_device()?;
    let bench = Bench {
        device: &device,
        queue: &queue,
        motion,
        frames: o.frames,
        aspect: o.width as f32 / o.height.max(1) as f32,
    };
    let mut rows = Vec::new();
    for msaa in [4u32, 1] {
        let gpu = Arc::new(Gpu::new(&device, COLOR_FORMAT, msaa, DEPTH_FORMAT));
        let targets = Targets::new(&device, o, msaa);
        for &(ghosts, drawn) in configs(msaa) {
            rows.push(bench.row(&gpu, &targets, msaa, ghosts, drawn)?);
        }
    }
    Ok(ViewportBenchReport {
        adapter: format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend),
        width: o.width,
        height: o.height,
        rows,
    })
}

/// What egui's surface gets on lavapipe: not sRGB, so the shaders encode (the costlier path).
const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Bgra8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth24Plus;

/// Untimed frames first, so first-use costs (buffer growth, driver caches) stay out of the numbers.
const WARM_UP: usize = 10;

fn open_device() -> Result<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo), String> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .map_err(|e| format!("no GPU adapter: {e}"))?;
    let info = adapter.get_info();
    let (device, queue) =
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default()))
            .map_err(|e| format!("cannot open the adapter: {e}"))?;
    Ok((device, queue, info))
}

/// Everything, then without ghosts, then one part left out at a time: where the time goes.
fn configs(msaa: u32) -> &'static [(bool, Drawn)] {
    if msaa > 1 {
        &[
            (true, Drawn::All),
            (false, Drawn::All),
            (true, Drawn::NoBackground),
            (true, Drawn::NoOverlay),
            (true, Drawn::NoCapsules),
            (true, Drawn::Nothing),
        ]
    } else {
        &[(true, Drawn::All), (false, Drawn::All)]
    }
}

/// The offscreen stand-in for egui's pass: colour and depth at `msaa` samples, resolved to a
/// single-sample colour target when multisampled.
struct Targets {
    color: wgpu::TextureView,
    resolve: Option<wgpu::TextureView>,
    depth: wgpu::TextureView,
}

impl Targets {
    fn new(device: &wgpu::Device, o: &ViewportBenchOptions, msaa: u32) -> Targets {
        let size = wgpu::Extent3d {
            width: o.width,
            height: o.height,
            depth_or_array_layers: 1,
        };
        let target = |format, samples, usage| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some("bench target"),
                    size,
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
                .create_view(&wgpu::TextureViewDescriptor::default())
        };
        let color = target(COLOR_FORMAT, msaa, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let resolve = (msaa > 1).then(|| {
            target(
                COLOR_FORMAT,
                1,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            )
        });
        let depth = target(DEPTH_FORMAT, msaa, wgpu::TextureUsages::RENDER_ATTACHMENT);
        Targets {
            color,
            resolve,
            depth,
        }
    }
}

/// What stays the same across the benchmark's configurations.
struct Bench<'a> {
    device: &'a wgpu::Device,
    queue: &'a wgpu::Queue,
    motion: &'a Motion,
    /// Timed frames per configuration.
    frames: usize,
    aspect: f32,
}

impl Bench<'_> {
    /// Time one configuration: fresh buffers and a camera framed on the first pose, then
    /// `WARM_UP` untimed frames and `frames` timed ones.
    fn row(
        &self,
        gpu: &Arc<Gpu>,
        targets: &Targets,
        msaa: u32,
        ghosts: bool,
        drawn: Drawn,
    ) -> Result<ViewportBenchRow, String> {
        let mut opts = SceneOptions::default();
        opts.ghosts.enabled = ghosts;
        let mut buffers = Buffers::new(self.device, gpu);
        let mut camera = OrbitCamera::default();
        if let Some(b) = scene::from_motion(self.motion, 0, &opts).bounds() {
            camera.frame(b, self.aspect);
        }
        let mut times = Vec::with_capacity(self.frames);
        let mut instances = 0;
        for i in 0..self.frames + WARM_UP {
            let t = Instant::now();
            let scene = scene::from_motion(self.motion, i % self.motion.num_frames(), &opts);
            let mut frame =
                FrameCallback::build(gpu, &mut buffers, self.device, &scene, &camera, self.aspect);
            drawn.apply(&mut frame);
            instances = frame.capsules.len();
            self.draw(&frame, targets)?;
            if i >= WARM_UP {
                times.push(t.elapsed().as_secs_f64() * 1000.0);
            }
        }
        Ok(ViewportBenchRow {
            msaa,
            ghosts,
            drawn,
            instances,
            median_ms: quantile(&mut times, 0.5),
            p90_ms: quantile(&mut times, 0.9),
        })
    }

    /// Upload, draw, submit and wait for the GPU, so the time covers the whole frame, not only its
    /// submission.
    fn draw(&self, frame: &FrameCallback, targets: &Targets) -> Result<(), String> {
        frame.upload(self.queue);
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
        {
            let pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("bench pass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &targets.color,
                    depth_slice: None,
                    resolve_target: targets.resolve.as_ref(),
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &targets.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            let mut pass = pass.forget_lifetime();
            frame.draw(&mut pass);
        }
        self.queue.submit([enc.finish()]);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| format!("the GPU did not finish: {e}"))?;
        Ok(())
    }
}
