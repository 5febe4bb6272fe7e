//! FlexMoGen Studio, the eframe app. Structure after rerun's viewer:
//!
//! - state in plain structs: the document and its history ([`Editor`]), view state
//!   ([`TimelineView`]), the style library, the generation controller, the status log;
//! - widgets read that state (and mutate view state) but send every document change, file action and
//!   generation request as an [`AppCommand`] over one mpsc channel, drained once per frame in
//!   [`Studio::handle_commands`];
//! - every shortcut is declared once in [`commands::BINDINGS`]; menus are generated from it;
//! - file dialogs, project I/O, imports, exports and generation run off the UI thread and report back
//!   through channels polled with `try_recv`, so the UI never blocks.
//!
//! The central panel is the 3D viewport ([`view3d`]): it shows [`Studio::preview`]
//! (generation::PreviewSlot) at the playhead. The real model runs behind
//! [`worker_backend::WorkerBackend`], loaded off the UI thread at startup.

mod background;
mod character;
pub mod commands;
mod dispatch;
mod document;
pub mod file_browser;
pub mod generation;
pub mod library;
mod panels;
pub mod persist;
pub mod profile;
pub mod prompt_check;
mod status;
mod tasks;
pub mod timeline_widget;
pub mod view3d;
pub mod worker_backend;

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;

use eframe::egui;

use crate::motion::Motion;
use crate::timeline::project::{self, Recovered};
use crate::timeline::{ClipId, CompiledTimeline, Edit, Editor, Timeline, TimelineView};

use crate::io::MotionFormat;
use commands::{AppCommand, Confirmation, UICommand};
use generation::{GenerationBackend, GenerationController, Notify};
use library::StyleLibrary;
pub use profile::FrameTimes;
use status::MAX_TOASTS;
pub use status::{Severity, StatusLog, Toast, STATUS_SECONDS, TOAST_SECONDS};
use tasks::TaskDone;
use timeline_widget::{InlineEdit, TimelineWidget};

/// How long a new, empty document is (10 s at 30 fps).
pub const NEW_DOCUMENT_FRAMES: u32 = 300;
/// Recent files kept in the File menu.
const MAX_RECENT: usize = 8;

/// How the app is started (the binary fills it from the environment; tests with temp paths).
pub struct AppConfig {
    pub assets_dir: PathBuf,
    /// The recovery journal every unsaved change is appended to; `None`: none kept.
    pub recovery_path: Option<PathBuf>,
    pub backend: Box<dyn GenerationBackend>,
    /// A recovery file found at start: offered for restore in a modal.
    pub recovered: Option<Recovered>,
    /// Show UI frame times in the status bar and report them on stderr.
    pub profile_ui: bool,
    pub quit_after: Option<f64>,
    /// Press Generate at these seconds after start (profiling regenerations, scripts/profile_ui.sh).
    pub generate_at: Vec<f64>,
    /// Start playing at once.
    pub play: bool,
    /// A problem found before the window opened (an unreadable recovery file), shown in the status
    /// line.
    pub startup_notice: Option<String>,
    /// A project to open at start (`flexmogen PROJECT.json`) instead of the demo.
    pub open: Option<PathBuf>,
    /// A character to export on and show in the viewport from the start (`--character RIG`).
    pub character: Option<PathBuf>,
    /// Where recent projects, imported styles and view settings persist (`persist`); `None`: not
    /// kept.
    pub state_path: Option<PathBuf>,
    /// Where the About box and the inspector's prompt check read what the model was trained on
    /// (`vocabulary.json` beside the weights, and the text encoder); `None`: no check.
    pub vocabulary: Option<(PathBuf, PathBuf)>,
    /// Use the app's own file browser for every file dialog, never the desktop's
    /// (`FLEXMOGEN_FILE_BROWSER=builtin`; tests). Without it, the app switches to its own browser the
    /// first time the desktop's dialog is missing.
    pub builtin_file_browser: bool,
}

impl AppConfig {
    pub fn new(backend: Box<dyn GenerationBackend>) -> Self {
        AppConfig {
            assets_dir: crate::model::assets_dir(),
            recovery_path: None,
            backend,
            recovered: None,
            profile_ui: false,
            quit_after: None,
            generate_at: Vec::new(),
            play: false,
            startup_notice: None,
            open: None,
            character: None,
            state_path: None,
            builtin_file_browser: false,
            vocabulary: None,
        }
    }
}

/// An action that would drop unsaved changes, waiting for the user's answer.
#[derive(Clone, Debug, PartialEq)]
pub enum Guarded {
    New,
    Open(Option<PathBuf>),
    Quit,
}

/// The modal on screen, if any.
#[derive(Debug)]
pub enum ModalState {
    Recovery(Box<Recovered>),
    Unsaved(Guarded),
    Shortcuts,
    AboutModel,
    /// The app's own file browser (no desktop portal).
    Files(Box<file_browser::FileBrowser>),
}

/// Requests from the menus and shortcuts to the viewport; it reads and clears them.
#[derive(Clone, Debug, Default)]
pub struct ViewportRequests {
    /// Bumped by the "frame character" shortcut.
    pub frame_character: u64,
}

/// Playback's frame rate while a take generates on a software renderer. Under lavapipe a frame
/// costs ~80 ms of the same two cores the denoiser runs on; at full rate the app's job took 1.7–1.9×
/// `flexmogen generate`'s time (scripts/profile_ui.sh --play).
pub const GENERATING_PLAYBACK_FPS: f64 = 8.0;

/// The whole app state. Public fields so tests (and the viewport) can read it.
pub struct Studio {
    pub editor: Editor,
    /// The project file, `None` until saved (the demo too).
    pub path: Option<PathBuf>,
    pub compiled: CompiledTimeline,
    pub view: TimelineView,
    pub timeline_ui: TimelineWidget,
    pub library: StyleLibrary,
    pub generation: GenerationController,
    pub status: StatusLog,
    /// Each prompt's nearest trained action (`prompt_check`).
    pub prompts: prompt_check::PromptCheck,
    /// The model and text encoder folders it starts on, once the window exists to be woken.
    vocabulary_paths: Option<(PathBuf, PathBuf)>,
    /// Errors on screen as toasts, oldest first.
    pub toasts: Vec<Toast>,
    pub modal: Option<ModalState>,
    pub recent: Vec<PathBuf>,
    /// Folders files were last chosen in by the app's browser, most recent first.
    pub recent_folders: Vec<PathBuf>,
    /// Clips copied with ctrl+C, for ctrl+V (also into another document).
    pub clipboard: Vec<crate::timeline::CopiedClip>,
    /// Every file dialog is the app's own browser (no desktop portal, or asked for).
    pub builtin_files: bool,
    /// Style clips' files found missing when the project was opened: kept in the document, marked
    /// on the timeline, left out of generation.
    pub missing_references: std::collections::HashSet<PathBuf>,
    pub viewport: ViewportRequests,
    pub frame_times: FrameTimes,
    pub profile_ui: bool,
    /// Frame and preview timings (`--profile-ui`).
    pub profile: profile::UiProfile,
    /// Close the window after this many seconds (`--quit-after`, for scripted profiling).
    pub quit_after: Option<f64>,
    /// Seconds at which to press Generate, latest first ([`AppConfig::generate_at`]).
    generate_at: Vec<f64>,
    /// The window draws with a software renderer (lavapipe, llvmpipe): its frames take the cores
    /// generation runs on, so playback slows while a take generates ([`GENERATING_PLAYBACK_FPS`]).
    pub software_renderer: bool,
    pub view3d: view3d::View3d,
    /// Real-time playback clock of the playhead (30 fps, loop region aware).
    pub player: crate::viewport::Playback,
    /// Export only the loop region (when there is one) instead of the whole timeline.
    pub export_loop_only: bool,
    /// The character exports put the motion on; `None`: the model skeleton.
    pub character: Option<Arc<crate::io::retarget::Character>>,
    /// The take as the character, for the viewport.
    pub character_view: character::CharacterView,
    /// An export asked for while the first take was still generating: it runs when that finishes.
    pending_export: Option<(crate::io::MotionFormat, PathBuf)>,
    state_path: Option<PathBuf>,
    /// The state last written (or read), to write only on change.
    saved_state: persist::AppState,
    state_writes: persist::Writer,
    /// The backend's state line last logged, to log each change once.
    backend_status: Option<String>,
    assets_dir: PathBuf,
    tx: Sender<AppCommand>,
    rx: Receiver<AppCommand>,
    task_tx: Sender<TaskDone>,
    task_rx: Receiver<TaskDone>,
    /// Background file tasks still running (shown as a spinner; tests wait on it).
    pub busy: usize,
    /// Set when the document was restored from a recovery file: unsaved although history is clean.
    force_dirty: bool,
    /// Run after the save that the unsaved-changes modal asked for.
    after_save: Option<Guarded>,
    journal: Option<project::Journal>,
    /// The document last appended to the journal.
    journaled: Option<Timeline>,
    /// The document when its unsaved work was last discarded (File > Quit, Discard): not written
    /// to the journal again in the frames before the window closes.
    discarded: Option<Timeline>,
    /// Files dropped on a style lane, waiting for their library check: (file, lane, start frame).
    pending_drops: Vec<(PathBuf, crate::timeline::LaneId, i64)>,
    /// Inspector prompt buffer: edits commit on Enter / focus loss, as one undo step.
    inspector_prompt: Option<(ClipId, String)>,
    title: String,
    allow_close: bool,
    ctx: Option<egui::Context>,
    started: bool,
}

impl Studio {
    /// The app on the demo project, with `assets_dir/..` as its project dir so `assets/styles/…`
    /// references resolve.
    pub fn new(config: AppConfig) -> Self {
        let mut demo = Timeline::demo();
        demo.set_project_dir(config.assets_dir.parent().map(Path::to_path_buf));
        let (tx, rx) = mpsc::channel();
        let (task_tx, task_rx) = mpsc::channel();
        let compiled = demo.compile();
        let mut s = Studio {
            editor: Editor::new(demo),
            path: None,
            compiled,
            view: TimelineView {
                playing: config.play,
                ..TimelineView::default()
            },
            timeline_ui: TimelineWidget::default(),
            library: StyleLibrary::new(),
            generation: GenerationController::new(config.backend),
            status: StatusLog::default(),
            toasts: Vec::new(),
            prompts: prompt_check::PromptCheck::none(),
            vocabulary_paths: config.vocabulary,
            modal: config.recovered.map(|r| ModalState::Recovery(Box::new(r))),
            recent: Vec::new(),
            recent_folders: Vec::new(),
            builtin_files: config.builtin_file_browser,
            missing_references: Default::default(),
            viewport: ViewportRequests::default(),
            frame_times: FrameTimes::default(),
            profile_ui: config.profile_ui,
            profile: profile::UiProfile::default(),
            quit_after: config.quit_after,
            generate_at: {
                let mut g = config.generate_at.clone();
                g.sort_by(|a, b| b.total_cmp(a));
                g
            },
            software_renderer: false,
            view3d: view3d::View3d::default(),
            player: crate::viewport::Playback::new(0, crate::motion::FPS as f32),
            export_loop_only: false,
            character: None,
            character_view: Default::default(),
            pending_export: None,
            state_path: config.state_path.clone(),
            saved_state: persist::AppState::default(),
            state_writes: persist::Writer::default(),
            backend_status: None,
            assets_dir: config.assets_dir,
            tx,
            rx,
            task_tx,
            task_rx,
            busy: 0,
            force_dirty: false,
            after_save: None,
            journal: config.recovery_path.map(project::Journal::open),
            journaled: None,
            discarded: None,
            inspector_prompt: None,
            clipboard: Vec::new(),
            pending_drops: Vec::new(),
            title: String::new(),
            allow_close: false,
            ctx: None,
            started: false,
        };
        s.status.info(
            "Demo project loaded. Double-click a lane to add a clip; drag styles from the library.",
        );
        if let Some(notice) = config.startup_notice {
            s.status.error(notice);
        }
        if let Some(path) = &config.state_path {
            match persist::load(path) {
                Ok(state) => s.restore_state(state),
                Err(e) => s.status.error(format!("App settings not restored: {e}")),
            }
        }
        if let Some(p) = config.open {
            // Through the command queue, as File → Open does (a recovery offer still comes first).
            let _ = s.tx.send(AppCommand::Open(Some(p)));
        }
        if let Some(p) = config.character {
            s.character_view.show = true;
            let _ = s.tx.send(AppCommand::SetCharacter(Some(p)));
        }
        s
    }

    pub fn timeline(&self) -> &Timeline {
        self.editor.timeline()
    }

    pub fn is_dirty(&self) -> bool {
        self.force_dirty || self.editor.is_dirty()
    }

    /// The sender widgets use; also for tests and the real worker's adapters.
    pub fn sender(&self) -> Sender<AppCommand> {
        self.tx.clone()
    }

    /// The latest preview motion, for the viewport.
    pub fn preview(&self) -> Option<&Arc<Motion>> {
        self.generation.preview.motion.as_ref()
    }

    /// Window title: file name, a dot when dirty.
    pub fn window_title(&self) -> String {
        let name = self.path.as_ref().and_then(|p| p.file_name()).map_or_else(
            || "demo (unsaved)".to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let dirty = if self.is_dirty() { "* " } else { "" };
        format!("{dirty}{name} — FlexMoGen Studio")
    }

    fn wake(&self) -> impl Fn() + Send + Sync + 'static {
        let ctx = self.ctx.clone();
        move || {
            if let Some(c) = &ctx {
                c.request_repaint();
            }
        }
    }

    fn notify(&self) -> Notify {
        Arc::new(self.wake())
    }

    /// One frame of the whole app inside `ui` (the eframe root, or a test harness).
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let t0 = std::time::Instant::now();
        let ctx = ui.ctx().clone();
        if self.ctx.is_none() {
            self.ctx = Some(ctx.clone());
        }
        if !self.started {
            self.started = true;
            let dir = self.assets_dir.join("styles");
            let wake = self.wake();
            self.library.scan_shipped(dir, wake);

            let w = ui.available_width();
            TimelineWidget::fit(&mut self.view, self.editor.timeline(), w);
            // With auto-regenerate on, the opened document is generated right away.
            self.generation.on_edit(ui.input(|i| i.time));
        }
        let now = ui.input(|i| i.time);

        // Shortcuts first (bare keys only when no text field has focus), then the panels.
        if self.modal.is_none() {
            let typing = ctx.egui_wants_keyboard_input();
            let cmds = ui.input_mut(|i| commands::consume_shortcuts(i, typing));
            for c in cmds {
                let _ = self.tx.send(AppCommand::Ui(c));
            }
        }
        let (dropped, pointer) = ui.input(|i| {
            let paths: Vec<PathBuf> = i
                .raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect();
            (paths, i.pointer.latest_pos())
        });
        if !dropped.is_empty() {
            let target = pointer.and_then(|p| self.timeline_ui.file_drop_target(p));
            let _ = self.tx.send(AppCommand::DropFiles {
                paths: dropped,
                target,
            });
        }
        self.poll_background(now);
        self.playback(ui, now);

        self.panels(ui);
        self.update_toasts(now);
        self.toasts_ui(ui);
        self.modals(ui);
        self.handle_commands(now);
        self.close_guard(&ctx);
        self.journal_changes();

        let title = self.window_title();
        if title != self.title {
            ctx.send_viewport_cmd(egui::ViewportCommand::Title(title.clone()));
            self.title = title;
        }
        if let Some(wait) = self.generation.pending_in(now) {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(wait + 0.01));
        }
        if self.busy > 0 || self.library.is_checking() {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
        let build_ms = t0.elapsed().as_secs_f32() * 1000.0;
        self.frame_times.push(build_ms);
        if self.profile_ui {
            let generating = self.generation.is_running();
            self.profile
                .preview(self.generation.preview.version, generating, t0);
            let input = profile::handled_input(&ctx);
            self.profile.frame(t0, build_ms, generating, input);
        }
        if let Some(&at) = self.generate_at.last() {
            if now >= at {
                self.generate_at.pop();
                self.ui_command(UICommand::Generate, now);
            } else {
                ctx.request_repaint_after(std::time::Duration::from_secs_f64(at - now + 0.01));
            }
        }
        if let Some(q) = self.quit_after {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(
                (q - now).max(0.0) + 0.01,
            ));
            if now >= q {
                if self.profile_ui {
                    eprintln!("{}", self.profile.report());
                    for (secs, frames, range) in &self.generation.job_times {
                        let what = range
                            .as_ref()
                            .map_or("all".to_string(), |r| format!("{}..{}", r.start, r.end));
                        eprintln!("generation job: {secs:.3} s wall, {frames} frames, {what}");
                    }
                }
                self.quit_after = None;
                self.allow_close = true;
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
    }

    /// New errors become toasts; expired ones go (a hovered toast stays: its time restarts).
    fn update_toasts(&mut self, now: f64) {
        for e in self.status.take_unseen_errors() {
            self.toasts.push(Toast {
                text: e,
                since: now,
            });
        }
        if self.toasts.len() > MAX_TOASTS {
            self.toasts.drain(..self.toasts.len() - MAX_TOASTS);
        }
        self.toasts.retain(|t| now - t.since < TOAST_SECONDS);
        if let (Some(first), Some(ctx)) = (self.toasts.first(), &self.ctx) {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(
                (first.since + TOAST_SECONDS - now).max(0.0) + 0.01,
            ));
        }
    }

    /// Space plays the playhead in real time through the viewport's clock, looping inside the loop
    /// region if there is one, else the whole timeline.
    fn playback(&mut self, ui: &egui::Ui, _now: f64) {
        if !self.view.playing {
            return;
        }
        let doc = self.editor.timeline();
        let (s, e) = doc.loop_region().unwrap_or((0, doc.frames()));
        let p = &mut self.player;
        p.fps = doc.fps() as f32;
        p.frames = e.saturating_sub(s) as usize;
        p.looping = true;
        p.playing = true;
        let ph = self.view.playhead;
        if ph < s || ph >= e {
            p.seek(0);
        } else if p.frame() != (ph - s) as usize {
            p.seek((ph - s) as usize); // the user moved the playhead
        }
        let dt = ui.input(|i| i.stable_dt).min(0.25) as f64;
        self.view.playhead = s + p.advance(dt) as u32;
        if self.software_renderer && self.generation.is_running() {
            // Playback keeps real time and skips frames; previews still wake the window.
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_secs_f64(
                    1.0 / GENERATING_PLAYBACK_FPS,
                ));
        } else {
            ui.ctx().request_repaint();
        }
    }
}

/// Moves `item` to the front of a most-recent-first list of at most [`MAX_RECENT`].
fn push_front_unique(list: &mut Vec<PathBuf>, item: &Path) {
    list.retain(|p| p != item);
    list.insert(0, item.to_path_buf());
    list.truncate(MAX_RECENT);
}

/// The eframe wrapper.
pub struct StudioApp {
    pub studio: Studio,
}

impl eframe::App for StudioApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.studio.ui(ui);
    }

    fn on_exit(&mut self) {
        if !self.studio.is_dirty() {
            self.studio.discard_recovery();
        }
        // Whatever was asked of the journal is on disk before the process ends.
        if let Some(j) = &self.studio.journal {
            j.flush();
        }
    }
}

/// Open the app window (the binary's no-argument path).
pub fn run(config: AppConfig) -> anyhow::Result<()> {
    // The viewport draws in egui's own pass: its pipelines must match the pass's MSAA and depth.
    let mut pass_config = crate::viewport::PassConfig::for_default_adapter();
    if crate::viewport::default_adapter_is_software() {
        // A software renderer's threads take the cores at normal priority: generation below them
        // got a sliver while the viewport played (the app's job took 2–5× `flexmogen generate`'s
        // generation, scripts/profile_ui.sh --play). There generation keeps the normal priority
        // and playback slows instead (GENERATING_PLAYBACK_FPS).
        crate::inference::worker::keep_normal_priority();
    }
    // The compute pool (candle's matmuls) runs below the UI thread's priority, so a generation
    // cannot starve the window; built before anything else touches rayon.
    let _ = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("flexmogen-compute-{i}"))
        .start_handler(|_| crate::inference::worker::lower_thread_priority())
        .build_global();
    let mut options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("FlexMoGen Studio")
            .with_inner_size([1280.0, 800.0])
            .with_min_inner_size([800.0, 500.0]),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    // Overrides: FLEXMOGEN_MSAA=1|4 (samples), FLEXMOGEN_VSYNC=0 (no vsync, for frame timing).
    if let Some(n) = std::env::var("FLEXMOGEN_MSAA")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        pass_config.msaa_samples = n;
    }
    if std::env::var("FLEXMOGEN_VSYNC").is_ok_and(|v| v == "0") {
        options.wgpu_options.surface.present_mode = eframe::wgpu::PresentMode::AutoNoVsync;
    }
    pass_config.apply(&mut options);
    let pass = crate::viewport::PassConfig::of(&options);
    eframe::run_native(
        "FlexMoGen Studio",
        options,
        Box::new(move |cc| {
            cc.egui_ctx.set_theme(egui::Theme::Dark);
            let mut studio = Studio::new(config);
            studio.software_renderer = cc
                .wgpu_render_state
                .as_ref()
                .is_some_and(|rs| crate::viewport::is_software(&rs.adapter.get_info()));
            studio.view3d.attach(cc.wgpu_render_state.as_ref(), pass);
            Ok(Box::new(StudioApp { studio }))
        }),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the window: {e}"))
}
