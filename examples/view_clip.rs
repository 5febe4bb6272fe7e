//! Minimal viewer: plays one BVH clip in the viewport.
//!
//! `cargo run --example view_clip -- FILE.bvh [--profile [FRAMES]] [--msaa N] [--no-ghosts]`
//! Dataset-2 (Bandai) files load onto the model skeleton; other BVH files load as they are.
//! `--profile` repaints continuously without vsync and prints frame-time statistics every FRAMES
//! frames (default 300) to stderr.

use eframe::egui;
use flexmogen::io::{bvh, dataset};
use flexmogen::motion::Motion;
use flexmogen::viewport::{scene, PassConfig, Playback, Preset, SceneOptions, Viewport};
use std::path::{Path, PathBuf};
use std::time::Instant;

struct Args {
    path: PathBuf,
    profile: Option<usize>,
    msaa: u32,
    ghosts: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut path = None;
    let mut profile = None;
    let mut msaa = 4;
    let mut ghosts = true;
    let mut it = std::env::args().skip(1).peekable();
    while let Some(a) = it.next() {
        if a == "--profile" {
            let n = it.peek().and_then(|s| s.parse().ok());
            if n.is_some() {
                it.next();
            }
            profile = Some(n.unwrap_or(300));
        } else if a == "--msaa" {
            msaa = it
                .next()
                .and_then(|s| s.parse().ok())
                .ok_or("--msaa needs 1, 2 or 4")?;
        } else if a == "--no-ghosts" {
            ghosts = false;
        } else if path.is_none() {
            path = Some(PathBuf::from(a));
        } else {
            return Err(format!("unexpected argument {a}"));
        }
    }
    let path =
        path.ok_or("usage: view_clip FILE.bvh [--profile [FRAMES]] [--msaa N] [--no-ghosts]")?;
    Ok(Args {
        path,
        profile,
        msaa,
        ghosts,
    })
}

fn load(path: &Path) -> Result<Motion, String> {
    let is_dataset = dataset::ClipInfo::from_path(path).is_some();
    let motion = if is_dataset {
        dataset::load_clip(path)
    } else {
        bvh::read_file(path).map(|c| c.motion)
    };
    motion.map_err(|e| e.to_string())
}

/// Frame-time samples: the wall time between successive UI passes, i.e. a whole frame, plus the
/// CPU time the process (UI + lavapipe's render threads) spent over the same frames, which tells
/// the real cost apart from waiting on a busy machine.
struct Profiler {
    every: usize,
    last: Option<Instant>,
    samples: Vec<f64>,
    skipped: usize,
    cpu_start: Option<f64>,
}

/// Process CPU seconds (user + system) from /proc; None where there is no procfs.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}

impl Profiler {
    fn tick(&mut self, extra: &str) {
        let now = Instant::now();
        if let Some(last) = self.last.replace(now) {
            // The first frames include shader compilation and pipeline creation.
            if self.skipped < 30 {
                self.skipped += 1;
                return;
            }
            if self.samples.is_empty() {
                self.cpu_start = cpu_seconds();
            }
            self.samples.push((now - last).as_secs_f64() * 1000.0);
        }
        if self.samples.len() >= self.every {
            let mut s = std::mem::take(&mut self.samples);
            s.sort_by(f64::total_cmp);
            let mean = s.iter().sum::<f64>() / s.len() as f64;
            let median = s[s.len() / 2];
            let p95 = s[(s.len() * 95 / 100).min(s.len() - 1)];
            let cpu = match (self.cpu_start, cpu_seconds()) {
                (Some(a), Some(b)) => {
                    format!(", CPU {:.2} ms/frame", (b - a) * 1000.0 / s.len() as f64)
                }
                _ => String::new(),
            };
            eprintln!(
                "frame time over {} frames: mean {mean:.2} ms, median {median:.2} ms, p95 {p95:.2} ms ({:.1} fps mean){cpu} {extra}",
                s.len(),
                1000.0 / mean
            );
        }
    }
}

struct ViewClip {
    motion: Motion,
    name: String,
    playback: Playback,
    options: SceneOptions,
    viewport: Viewport,
    last: Instant,
    fps_avg: f32,
    profiler: Option<Profiler>,
}

impl eframe::App for ViewClip {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let now = Instant::now();
        let dt = (now - self.last).as_secs_f64();
        self.last = now;
        if dt > 0.0 {
            self.fps_avg = self.fps_avg * 0.9 + 0.1 / dt as f32;
        }
        if ui.input(|i| i.key_pressed(egui::Key::Space)) {
            self.playback.toggle();
        }
        // Clamp so a stall (window drag, breakpoint) does not jump the clip ahead.
        let frame = self.playback.advance(dt.min(0.25));
        let scene = scene::from_motion(&self.motion, frame, &self.options);

        let mut preset = None;
        let mut frame_now = false;
        egui::Panel::top("view_clip_bar").show(ui, |ui| {
            ui.horizontal(|ui| {
                let label = if self.playback.playing {
                    "Pause"
                } else {
                    "Play"
                };
                if ui.button(label).clicked() {
                    self.playback.toggle();
                }
                let mut speed = self.playback.speed;
                ui.add(
                    egui::Slider::new(&mut speed, 0.25..=2.0)
                        .text("speed")
                        .fixed_decimals(2),
                );
                self.playback.set_speed(speed);
                ui.checkbox(&mut self.playback.looping, "loop");
                ui.checkbox(&mut self.options.ghosts.enabled, "ghosts");
                ui.checkbox(&mut self.viewport.follow, "follow");
                ui.separator();
                for p in Preset::ALL {
                    if ui.button(p.name()).clicked() {
                        preset = Some(p);
                    }
                }
                if ui.button("Frame (F)").clicked() {
                    frame_now = true;
                }
                ui.separator();
                ui.label(format!(
                    "{}  frame {}/{}  {:.0} fps",
                    self.name, frame, self.playback.frames, self.fps_avg
                ));
            });
        });
        if let Some(p) = preset {
            self.viewport.set_preset(p, &scene);
        }
        if frame_now {
            self.viewport.frame(&scene);
        }
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| {
                self.viewport.ui(ui, &scene);
            });

        if let Some(p) = &mut self.profiler {
            let s = self.viewport.stats();
            p.tick(&format!(
                "[{}x{} px, {}x MSAA, {} capsule instances, {} draw calls]",
                s.size[0], s.size[1], s.sample_count, s.instances, s.draw_calls
            ));
            ui.ctx().request_repaint();
        } else if self.playback.playing {
            ui.ctx().request_repaint();
        }
    }
}

fn main() -> Result<(), String> {
    let args = parse_args()?;
    let motion = load(&args.path)?;
    let name = args
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1280.0, 720.0])
            .with_title(format!("FlexMoGen viewer: {name}")),
        ..Default::default()
    };
    // The viewport draws in egui's pass: give it 4x MSAA and a depth buffer.
    PassConfig {
        msaa_samples: args.msaa,
        ..PassConfig::RECOMMENDED
    }
    .apply(&mut options);
    // egui's dithering costs a noticeable share of a frame on a software rasterizer.
    options.dithering = false;
    let pass = PassConfig::of(&options);
    if args.profile.is_some() {
        options.wgpu_options.surface.present_mode = eframe::wgpu::PresentMode::AutoNoVsync;
    }
    let profile = args.profile;
    let mut scene_options = SceneOptions::default();
    scene_options.ghosts.enabled = args.ghosts;
    eframe::run_native(
        "flexmogen-view-clip",
        options,
        Box::new(move |cc| {
            let rs = cc
                .wgpu_render_state
                .as_ref()
                .ok_or("the viewport needs the wgpu renderer")?;
            eprintln!(
                "adapter: {} ({:?})",
                rs.adapter.get_info().name,
                rs.adapter.get_info().backend
            );
            let playback = Playback::new(motion.num_frames(), motion.fps);
            Ok(Box::new(ViewClip {
                playback,
                motion,
                name,
                options: scene_options,
                viewport: {
                    let mut v = Viewport::new(rs, pass)?;
                    v.follow = true; // clips walk out of a fixed frame in a few seconds
                    v
                },
                last: Instant::now(),
                fps_avg: 0.0,
                profiler: profile.map(|every| Profiler {
                    every,
                    last: None,
                    samples: Vec::new(),
                    skipped: 0,
                    cpu_start: None,
                }),
            }))
        }),
    )
    .map_err(|e| e.to_string())
}
