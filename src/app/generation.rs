//! Generation as the app sees it: a [`GenerationBackend`] starts a job from a compiled timeline and
//! reports progress over a channel; [`GenerationController`] owns the debounce, cancel-and-restart and
//! the preview slot. The real inference worker plugs in by implementing the trait (a small adapter),
//! nothing in the UI changes. No numeric work here: backends produce motion, the app stores it.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, TryRecvError};
use std::sync::Arc;
use std::time::Duration;

pub use crate::inference::worker::{JobHandle, Notify};
use crate::motion::Motion;
use crate::timeline::{changed_range, CompiledTimeline};

/// What one job is asked to do.
#[derive(Clone, Debug)]
pub struct GenerationRequest {
    pub compiled: CompiledTimeline,
    /// Frames whose conditions changed since the last finished result: a backend may regenerate only
    /// these (inpainting the rest from `previous`); `None` means the whole timeline.
    pub range: Option<Range<u32>>,
    /// The last finished result, the context for a partial regeneration.
    pub previous: Option<Arc<Motion>>,
    /// Frames of `previous` to keep exactly (the document's locks).
    pub locked: Vec<Range<u32>>,
}

/// Reports of a job, in order; the last is `Finished`, `Failed` or `Cancelled`.
#[derive(Clone, Debug)]
pub enum GenerationEvent {
    /// Step `step` of `steps` done; `preview` is the decoded x̂0 prediction when the backend has one.
    Progress {
        step: u32,
        steps: u32,
        preview: Option<Arc<Motion>>,
    },
    /// The whole timeline's motion (also outside a partial range).
    Finished(Arc<Motion>),
    Failed(String),
    Cancelled,
}

/// Starts generation jobs. Implementations must not block: run the work on a thread (or a worker)
/// and return at once.
pub trait GenerationBackend: Send {
    /// Shown beside the Generate button, so the user knows what produces the motion.
    fn name(&self) -> &str;
    /// A state line that may change (e.g. "loading model…", which weights are in use); the app logs
    /// each change in the status bar.
    fn status(&self) -> Option<String> {
        None
    }
    fn start(&mut self, request: GenerationRequest, notify: Notify) -> JobHandle<GenerationEvent>;
    /// The latent of a take this backend finished (shape, values), saved beside the take so that a
    /// partial regeneration after reopening inpaints around it.
    fn latent_of(&self, _take: &Arc<Motion>) -> Option<TakeLatent> {
        None
    }
    /// A take generated earlier (reopened) and its latent: later partial regenerations inpaint
    /// around it, so the rest of the take stays as it was.
    fn adopt(&mut self, _take: &Arc<Motion>, _latent: TakeLatent) {}
}

/// A take's latent outside any tensor library: `(1, tokens, channels)` and its values.
pub type TakeLatent = (Vec<usize>, Vec<f32>);

/// Pretends to denoise: `steps` ticks of `step_time` on a thread, rest poses of the model skeleton as
/// "previews" and result. For exercising the UI (`--simulate-generation`) and in tests; labelled as
/// such in the UI so nobody mistakes it for the model.
pub struct SimulatedBackend {
    pub step_time: Duration,
}

impl GenerationBackend for SimulatedBackend {
    fn name(&self) -> &str {
        "simulated (rest pose, no model)"
    }
    fn start(&mut self, request: GenerationRequest, notify: Notify) -> JobHandle<GenerationEvent> {
        let (tx, rx) = mpsc::channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        let step_time = self.step_time;
        std::thread::spawn(move || {
            let c = &request.compiled;
            let motion = Arc::new(Motion::rest(
                crate::motion::rig::skeleton(),
                c.fps as f32,
                c.frames as usize,
            ));
            let steps = c.sampler.steps.max(1);
            for step in 1..=steps {
                std::thread::sleep(step_time);
                if flag.load(Ordering::Relaxed) {
                    let _ = tx.send(GenerationEvent::Cancelled);
                    notify();
                    return;
                }
                let preview = (step % 10 == 0).then(|| motion.clone());
                if tx
                    .send(GenerationEvent::Progress {
                        step,
                        steps,
                        preview,
                    })
                    .is_err()
                {
                    return;
                }
                notify();
            }
            let _ = tx.send(GenerationEvent::Finished(motion));
            notify();
        });
        JobHandle { events: rx, cancel }
    }
}

/// The latest motion the viewport should show: a denoising preview or the finished result.
#[derive(Clone, Debug, Default)]
pub struct PreviewSlot {
    pub motion: Option<Arc<Motion>>,
    /// True once `motion` is a finished result (not an x̂0 preview).
    pub is_final: bool,
    /// Bumped on every change so a renderer can tell when to re-upload.
    pub version: u64,
}

/// Progress of the running job, for the progress bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    pub step: u32,
    pub steps: u32,
    /// Seconds since the job started.
    pub elapsed: f64,
}

impl Progress {
    pub fn fraction(&self) -> f32 {
        self.step as f32 / self.steps.max(1) as f32
    }
    /// Linear estimate of the time left, once a step has been timed.
    pub fn eta_seconds(&self) -> Option<f64> {
        (self.step > 0).then(|| {
            self.elapsed / f64::from(self.step) * f64::from(self.steps - self.step.min(self.steps))
        })
    }
}

struct Running {
    handle: JobHandle<GenerationEvent>,
    started: f64,
    /// Wall clock at the start, for the job timings of `--profile-ui`.
    wall: std::time::Instant,
    range: Option<Range<u32>>,
    compiled: CompiledTimeline,
    progress: Option<Progress>,
}

/// Debounce, cancel-and-restart and result bookkeeping. Times are the UI's clock in seconds
/// (`egui::InputState::time`), passed in so tests drive it without sleeping.
pub struct GenerationController {
    backend: Box<dyn GenerationBackend>,
    pub auto: bool,
    /// Seconds between the last edit and an automatic start.
    pub debounce: f64,
    deadline: Option<f64>,
    running: Option<Running>,
    /// Conditions of the last finished result, to compute the changed range against.
    finished: Option<CompiledTimeline>,
    pub result: Option<Arc<Motion>>,
    pub preview: PreviewSlot,
    pub last_error: Option<String>,
    /// Range asked of the last started job (`None`: whole timeline).
    pub last_range: Option<Range<u32>>,
    pub jobs_started: u32,
    /// Finished takes with their conditions, newest first: an undo back to earlier conditions gets
    /// its take back at once, and A/B compares with the one before.
    takes: std::collections::VecDeque<(CompiledTimeline, Arc<Motion>)>,
    /// The viewport shows the previous take instead of the current one.
    pub comparing: bool,
    /// The document's locked frames: kept from the current take by every regeneration.
    pub locks: Vec<Range<u32>>,
    /// Every finished job: wall seconds from start to result, frames, and the range it regenerated
    /// (`None`: all of it). Read by `--profile-ui`.
    pub job_times: Vec<(f64, u32, Option<Range<u32>>)>,
}

/// Takes kept for undo and A/B (a 2,000-frame take is about 1.3 MB).
const KEPT_TAKES: usize = 8;

impl GenerationController {
    pub fn new(backend: Box<dyn GenerationBackend>) -> Self {
        GenerationController {
            backend,
            auto: true,
            debounce: 0.4,
            deadline: None,
            running: None,
            finished: None,
            result: None,
            preview: PreviewSlot::default(),
            last_error: None,
            last_range: None,
            jobs_started: 0,
            takes: Default::default(),
            comparing: false,
            locks: Vec::new(),
            job_times: Vec::new(),
        }
    }

    pub fn backend_name(&self) -> &str {
        self.backend.name()
    }

    pub fn backend_status(&self) -> Option<String> {
        self.backend.status()
    }

    pub fn is_running(&self) -> bool {
        self.running.is_some()
    }

    pub fn progress(&self) -> Option<Progress> {
        self.running.as_ref().and_then(|r| r.progress)
    }

    /// Seconds until an automatic start is due, if one is.
    pub fn pending_in(&self, now: f64) -> Option<f64> {
        self.deadline.map(|d| (d - now).max(0.0))
    }

    /// The document changed. A running job is now stale: cancel it; with auto on, (re)start after the
    /// debounce.
    pub fn on_edit(&mut self, now: f64) {
        if let Some(r) = self.running.take() {
            r.handle.cancel();
            if !self.auto {
                self.last_error = Some("cancelled: the timeline changed".into());
            }
        }
        if self.auto {
            self.deadline = Some(now + self.debounce);
        }
    }

    /// Drop a pending automatic start (the Generate button still starts one).
    pub fn hold(&mut self) {
        self.deadline = None;
    }

    /// The backend's latent of `take`, if it has it.
    pub fn latent_of(&self, take: &Arc<Motion>) -> Option<TakeLatent> {
        self.backend.latent_of(take)
    }

    /// The finished result when it was generated from exactly `compiled` (what a save keeps).
    pub fn current_take(&self, compiled: &CompiledTimeline) -> Option<Arc<Motion>> {
        match (&self.finished, &self.result) {
            (Some(c), Some(m)) if c == compiled => Some(m.clone()),
            _ => None,
        }
    }

    /// A take generated earlier from `compiled` (a project's saved take) becomes the result, as if
    /// it had just finished: nothing pending or running regenerates it.
    pub fn adopt(
        &mut self,
        compiled: &CompiledTimeline,
        motion: Arc<Motion>,
        latent: Option<TakeLatent>,
    ) {
        if let Some(l) = latent {
            self.backend.adopt(&motion, l);
        }
        self.stop_quietly();
        self.keep(compiled, &motion);
        self.show_result(compiled.clone(), motion);
    }

    /// A take of other conditions (a saved take under a restored or changed document) as the one
    /// the document's locks keep frames from: the next generation regenerates around them, with
    /// auto on as after an edit.
    pub fn adopt_for_locks(&mut self, motion: Arc<Motion>, latent: Option<TakeLatent>, now: f64) {
        if let Some(l) = latent {
            self.backend.adopt(&motion, l);
        }
        self.stop_quietly();
        self.comparing = false;
        self.finished = None;
        self.result = Some(motion.clone());
        self.preview.motion = Some(motion);
        self.preview.is_final = true;
        self.preview.version += 1;
        if self.auto {
            self.deadline = Some(now + self.debounce);
        }
    }

    /// Nothing runs or is due any more (a take is there already, so it is no cancellation).
    fn stop_quietly(&mut self) {
        if let Some(r) = self.running.take() {
            r.handle.cancel();
        }
        self.deadline = None;
    }

    fn show_result(&mut self, compiled: CompiledTimeline, motion: Arc<Motion>) {
        self.comparing = false;
        self.finished = Some(compiled);
        self.result = Some(motion.clone());
        self.preview.motion = Some(motion);
        self.preview.is_final = true;
        self.preview.version += 1;
    }

    fn keep(&mut self, compiled: &CompiledTimeline, motion: &Arc<Motion>) {
        self.takes.retain(|(c, _)| c != compiled);
        self.takes.push_front((compiled.clone(), motion.clone()));
        self.takes.truncate(KEPT_TAKES);
    }

    /// The document now has `compiled` conditions: when a kept take was generated from them (an
    /// undo, a redo, a toggle back), it is the result again and nothing regenerates. Returns whether
    /// one was.
    pub fn recall(&mut self, compiled: &CompiledTimeline) -> bool {
        let Some((c, m)) = self.takes.iter().find(|(c, _)| c == compiled).cloned() else {
            return false;
        };
        self.stop_quietly();
        self.keep(&c, &m);
        self.show_result(c, m);
        true
    }

    /// The take before the current one, if any.
    pub fn previous_take(&self) -> Option<&Arc<Motion>> {
        let current = self.finished.as_ref();
        self.takes
            .iter()
            .find(|(c, _)| Some(c) != current)
            .map(|(_, m)| m)
    }

    /// A/B: show the previous take in the viewport, or the current one again. Returns whether the
    /// previous one is now shown (false when there is none).
    pub fn toggle_compare(&mut self) -> bool {
        let shown = if self.comparing {
            self.result.clone()
        } else {
            self.previous_take().cloned()
        };
        let Some(m) = shown else {
            self.comparing = false;
            return false;
        };
        self.comparing = !self.comparing;
        self.preview.motion = Some(m);
        self.preview.is_final = true;
        self.preview.version += 1;
        self.comparing
    }

    /// Start now (the Generate button), cancelling a running job.
    pub fn start(&mut self, compiled: &CompiledTimeline, now: f64, notify: Notify) {
        if let Some(r) = self.running.take() {
            r.handle.cancel();
        }
        self.deadline = None;
        let range = match (&self.finished, &self.result) {
            (Some(old), Some(_))
                if old.frames == compiled.frames && old.sampler == compiled.sampler =>
            {
                // Nothing changed gives None: regenerate everything (the user asked for it).
                changed_range(old, compiled).map(|r| r.start as u32..r.end as u32)
            }
            _ => None,
        };
        // With locks, everything else regenerates around the current take (inpainting), also when
        // the sampler changed.
        let locking = !self.locks.is_empty()
            && self
                .result
                .as_ref()
                .is_some_and(|m| m.num_frames() == compiled.frames as usize);
        let range = match range {
            None if locking => Some(0..compiled.frames),
            r => r,
        };
        let request = GenerationRequest {
            compiled: compiled.clone(),
            range: range.clone(),
            previous: self.result.clone(),
            locked: if locking {
                self.locks.clone()
            } else {
                Vec::new()
            },
        };
        self.last_range = range;
        self.last_error = None;
        self.jobs_started += 1;
        let handle = self.backend.start(request, notify);
        self.running = Some(Running {
            handle,
            started: now,
            wall: std::time::Instant::now(),
            range: self.last_range.clone(),
            compiled: compiled.clone(),
            progress: None,
        });
    }

    pub fn cancel(&mut self) {
        self.deadline = None;
        if let Some(r) = self.running.take() {
            r.handle.cancel();
            self.last_error = Some("generation cancelled".into());
        }
    }

    /// Once per frame: start a due job and drain events without blocking. Returns true when something
    /// changed (the caller repaints).
    pub fn poll(&mut self, compiled: &CompiledTimeline, now: f64, notify: Notify) -> bool {
        let mut changed = false;
        if self.deadline.is_some_and(|d| now >= d) {
            self.start(compiled, now, notify);
            changed = true;
        }
        let Some(r) = self.running.as_mut() else {
            return changed;
        };
        loop {
            match r.handle.events.try_recv() {
                Ok(GenerationEvent::Progress {
                    step,
                    steps,
                    preview,
                }) => {
                    r.progress = Some(Progress {
                        step,
                        steps,
                        elapsed: now - r.started,
                    });
                    if let Some(m) = preview {
                        self.comparing = false;
                        self.preview.motion = Some(m);
                        self.preview.is_final = false;
                        self.preview.version += 1;
                    }
                }
                Ok(GenerationEvent::Finished(m)) => {
                    let r = self.running.take().expect("running");
                    self.job_times.push((
                        r.wall.elapsed().as_secs_f64(),
                        r.compiled.frames,
                        r.range.clone(),
                    ));
                    self.keep(&r.compiled, &m);
                    self.show_result(r.compiled, m);
                    return true;
                }
                Ok(GenerationEvent::Failed(e)) => {
                    self.running = None;
                    self.last_error = Some(e);
                    return true;
                }
                Ok(GenerationEvent::Cancelled) | Err(TryRecvError::Disconnected) => {
                    self.running = None;
                    return true;
                }
                Err(TryRecvError::Empty) => return changed,
            }
            changed = true;
        }
    }
}
