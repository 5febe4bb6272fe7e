//! The background inference worker: one thread that owns the text embedder and a style-code cache,
//! runs one job at a time (Score → conditions → DDIM → decode → poses) and reports over a channel.
//! The app and the CLI both go through it, so there is one generation code path. No UI types.
//!
//! * Cancel: the job's flag is checked before every DDIM step (the sampler's cancel closure), so a
//!   cancelled job stops within one step and reports [`JobEvent::Cancelled`].
//! * Previews: x̂0 is decoded (VAE → features → poses) every `preview_every` steps or interval; the
//!   decode costs about one denoiser pass, so previews are rationed rather than sent every step.
//! * Sub-range regeneration: with [`JobRequest::regenerate`] the tokens outside the edited frames are
//!   pinned to the previous result's latent ([`super::ddim_sample_inpaint`]).
//! * Style codes are narrower than 64 per slot in small configs (tests): a code of `6 × w` values is
//!   stored slot by slot in the first `w` values of each 64-wide Score slot, and read back the same
//!   way, so the Score's layout stays [`StyleSlot`] order for every config.

use super::score::{
    ClipScoreInput, Score, ScoreError, ScoreInput, StyleCode, StyleCoder, StyleSlot, TextEmbedder,
    NUM_STYLE_PARTS, PART_DIM, STYLE_DIM,
};
use super::settings::SamplerSettings;
use super::{
    Conditions, DdimOptions, Guidance, InferenceError, Inpaint, Model, SampleOptions, StepPreview,
};
use crate::inference::manner::MannerStats;
use crate::inference::score::StyleSource;
use crate::io::IoError;
use crate::model::vocabulary::VocabularyIndex;
use crate::motion::features::{self, FeatureError, RootStart};
use crate::motion::foot_lock;
use crate::motion::Motion;
use candle_core::Tensor;
use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

/// The conditions of a job: style as clip paths (resolved on the worker, cached) or as codes.
#[derive(Clone, Debug)]
pub enum JobInput {
    Clips(ClipScoreInput),
    Resolved(ScoreInput),
}

impl JobInput {
    pub fn frames(&self) -> usize {
        match self {
            JobInput::Clips(c) => c.frames,
            JobInput::Resolved(s) => s.frames,
        }
    }
}

/// How often to decode and send a preview.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PreviewEvery {
    Never,
    /// Every `n` steps (and the last).
    Steps(usize),
    /// Keep previews at most this far apart, as far as the step time allows: a preview is decoded on
    /// the last step that would otherwise let the gap (one more step plus the decode) run past it.
    Interval(Duration),
}

/// A previous result whose latent is kept outside `frames` (sub-range regeneration).
#[derive(Clone, Debug)]
pub struct Regenerate {
    /// Frames to regenerate, `[start, end)`; widened to whole latent tokens.
    pub frames: Range<usize>,
    /// The previous result's clean latent `(1, N, C)` ([`JobEvent::Done`]'s).
    pub latent: Tensor,
    /// Locked frames: their whole tokens keep the latent even inside `frames`.
    pub locked: Vec<Range<usize>>,
}

#[derive(Clone, Debug)]
pub struct JobRequest {
    /// The conditions; their `frames` is the length generated.
    pub input: JobInput,
    pub sampler: SamplerSettings,
    pub preview_every: PreviewEvery,
    pub regenerate: Option<Regenerate>,
}

#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error(transparent)]
    Score(#[from] ScoreError),
    #[error(transparent)]
    Inference(#[from] InferenceError),
    #[error("decoding the generated features: {0}")]
    Features(#[from] FeatureError),
    #[error("invalid job: {0}")]
    BadRequest(String),
    #[error("the worker thread has stopped")]
    Stopped,
    #[error("generation crashed: {0}")]
    Panicked(String),
}

/// Reports of a job, in order; the last is `Done`, `Failed` or `Cancelled`.
#[derive(Debug)]
pub enum JobEvent {
    /// Step `step` (1-based) of `steps` is done.
    Progress {
        step: usize,
        steps: usize,
        elapsed: Duration,
    },
    /// The decoded x̂0 after step `step` (1-based).
    Preview {
        motion: Motion,
        step: usize,
    },
    /// The result and its clean latent (keep it for a later sub-range regeneration).
    Done {
        motion: Motion,
        latent: Tensor,
    },
    Failed(WorkerError),
    Cancelled,
}

/// A started job: its events and a cancel flag its runner polls between steps. The worker's jobs send
/// [`JobEvent`]s; the app's generation backends send their own events through the same handle.
pub struct JobHandle<E> {
    pub events: Receiver<E>,
    pub cancel: Arc<AtomicBool>,
}

impl<E> JobHandle<E> {
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

impl JobHandle<JobEvent> {
    /// Blocks until the job ends, passing every event to `f`; returns the last one.
    pub fn wait(self, mut f: impl FnMut(&JobEvent)) -> JobEvent {
        for e in self.events.iter() {
            f(&e);
            if matches!(
                e,
                JobEvent::Done { .. } | JobEvent::Failed(_) | JobEvent::Cancelled
            ) {
                return e;
            }
        }
        JobEvent::Failed(WorkerError::Stopped)
    }
}

/// Called after every event is sent, so the receiver wakes up (the app passes `ctx.request_repaint`).
pub type Notify = Arc<dyn Fn() + Send + Sync>;

struct Job {
    request: JobRequest,
    events: Sender<JobEvent>,
    cancel: Arc<AtomicBool>,
    notify: Option<Notify>,
}

/// The background thread. Jobs run one after another; cancel a stale job before starting the next.
pub struct Worker {
    jobs: Option<Sender<Job>>,
    thread: Option<JoinHandle<()>>,
    model: Arc<Model>,
}

static NORMAL_PRIORITY: AtomicBool = AtomicBool::new(false);

/// From now on [`lower_thread_priority`] leaves generation threads at the normal priority (the app
/// on a software renderer, whose drawing threads would otherwise take the cores from them).
pub fn keep_normal_priority() {
    NORMAL_PRIORITY.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// Lower the calling thread's scheduling priority (nice 10; Linux: per thread), unless
/// [`keep_normal_priority`] was called. Generation is background work: where it shares the cores
/// with the UI, the UI wins.
pub fn lower_thread_priority() {
    if !NORMAL_PRIORITY.load(std::sync::atomic::Ordering::Relaxed) {
        set_nice(10);
    }
}

/// The lowest priority (nice 19), for one-off background work that must not slow a generation
/// (the app's prompt check).
pub fn lowest_thread_priority() {
    set_nice(19);
}

fn set_nice(n: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority has no memory effects; `who = 0` is the calling thread on Linux.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, n);
    }
}

impl Worker {
    /// Starts the thread; `text` is the text encoder ([`crate::model::text::TextEncoder`]) or a fake.
    pub fn spawn(model: Arc<Model>, text: impl TextEmbedder + Send + 'static) -> Worker {
        let (tx, rx) = mpsc::channel::<Job>();
        let m = model.clone();
        let thread = std::thread::Builder::new()
            .name("flexmogen-inference".into())
            .spawn(move || {
                lower_thread_priority();
                let mut text = text;
                let mut coder = ModelStyleCoder::new(m.clone());
                let mut actions = PromptActions::default();
                for job in rx {
                    run_job(&m, &mut text, &mut coder, &mut actions, job);
                }
            })
            .expect("spawning the inference thread");
        Worker {
            jobs: Some(tx),
            thread: Some(thread),
            model,
        }
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn start(&self, request: JobRequest) -> JobHandle<JobEvent> {
        self.start_notify(request, None)
    }

    /// [`Self::start`], calling `notify` after each event.
    pub fn start_notify(&self, request: JobRequest, notify: Option<Notify>) -> JobHandle<JobEvent> {
        self.start_with(request, Arc::new(AtomicBool::new(false)), notify)
    }

    /// [`Self::start_notify`] with a cancel flag the caller already shares (an adapter's own).
    pub fn start_with(
        &self,
        request: JobRequest,
        cancel: Arc<AtomicBool>,
        notify: Option<Notify>,
    ) -> JobHandle<JobEvent> {
        let (tx, rx) = mpsc::channel();
        let job = Job {
            request,
            events: tx.clone(),
            cancel: cancel.clone(),
            notify: notify.clone(),
        };
        let sent = self.jobs.as_ref().is_some_and(|j| j.send(job).is_ok());
        if !sent {
            let _ = tx.send(JobEvent::Failed(WorkerError::Stopped));
            if let Some(n) = notify {
                n();
            }
        }
        JobHandle { events: rx, cancel }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // Closing the queue ends the thread after its current job; do not wait for it (the UI
        // must not block on a long job at exit).
        self.jobs.take();
        self.thread.take();
    }
}

fn run_job(
    model: &Model,
    text: &mut dyn TextEmbedder,
    coder: &mut ModelStyleCoder,
    actions: &mut PromptActions,
    job: Job,
) {
    let send = |e: JobEvent| {
        let _ = job.events.send(e);
        if let Some(n) = &job.notify {
            n();
        }
    };
    if job.cancel.load(Ordering::Relaxed) {
        send(JobEvent::Cancelled);
        return;
    }
    // A bug in one job (or in a caller's embedder) must not take the thread and every later job
    // with it: report it as this job's failure.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        generate(
            model,
            text,
            coder,
            actions,
            &job.request,
            &job.cancel,
            &send,
        )
    }))
    .unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| p.downcast_ref::<&str>().copied())
            .unwrap_or("unknown panic");
        Err(WorkerError::Panicked(why.to_string()))
    });
    match result {
        Ok((motion, latent)) => send(JobEvent::Done { motion, latent }),
        Err(WorkerError::Inference(InferenceError::Cancelled)) => send(JobEvent::Cancelled),
        Err(e) => send(JobEvent::Failed(e)),
    }
}

/// Score conditions → the model's per-token [`Conditions`] (slot widths as in the module doc).
pub fn conditions_from_score(model: &Model, score: &Score) -> Result<Conditions, WorkerError> {
    let mut c = model.conditions(score.tokens * model.config.frames_per_token);
    if c.tokens != score.tokens || c.text_dim != crate::model::TEXT_DIM {
        return Err(WorkerError::BadRequest(format!(
            "score has {} tokens, the model wants {} tokens of {}-d text",
            score.tokens, c.tokens, c.text_dim
        )));
    }
    let w = model.config.style.part_width;
    if w > PART_DIM {
        return Err(WorkerError::BadRequest(format!(
            "the model's style slots are {w} wide, the Score holds {PART_DIM}"
        )));
    }
    c.text.copy_from_slice(&score.text);
    c.has_text.copy_from_slice(&score.text_mask);
    for k in 0..score.tokens {
        let code = score.style_at(k);
        for s in StyleSlot::ALL {
            let dst = k * c.style_dim + s.index() * w;
            let src = s.index() * PART_DIM;
            c.style[dst..dst + w].copy_from_slice(&code[src..src + w]);
        }
        c.has_style[k] = score.style_mask[k * NUM_STYLE_PARTS..(k + 1) * NUM_STYLE_PARTS]
            .iter()
            .any(|&b| b);
    }
    Ok(c)
}

/// Token mask of a regeneration: `true` (keep) outside `frames` widened to whole tokens.
pub fn keep_mask(tokens: usize, frames: &Range<usize>, frames_per_token: usize) -> Vec<bool> {
    let a = frames.start / frames_per_token;
    let b = frames.end.div_ceil(frames_per_token);
    (0..tokens).map(|k| k < a || k >= b).collect()
}

fn features_to_motion(f: &features::Features, foot_lock: bool) -> Result<Motion, WorkerError> {
    let mut motion = features::decode(f, crate::motion::FPS as f32, RootStart::default())?;
    if foot_lock {
        foot_lock::clean_up(&mut motion, f);
    }
    Ok(motion)
}

fn generate(
    model: &Model,
    text: &mut dyn TextEmbedder,
    coder: &mut ModelStyleCoder,
    actions: &mut PromptActions,
    req: &JobRequest,
    cancel: &AtomicBool,
    send: &dyn Fn(JobEvent),
) -> Result<(Motion, Tensor), WorkerError> {
    let started = Instant::now();
    let frames = req.input.frames();
    if frames == 0 {
        return Err(ScoreError::NoFrames.into());
    }
    if let Err(e) = req.sampler.validate() {
        return Err(WorkerError::BadRequest(e));
    }
    let input = match &req.input {
        JobInput::Clips(c) => c.resolve(coder)?,
        JobInput::Resolved(s) => s.clone(),
    };
    let score = Score::compile(&input, text)?;
    let mut cond = conditions_from_score(model, &score)?;
    if let (JobInput::Clips(clips), true) = (&req.input, req.sampler.manner_weight != 0.0) {
        let actions = actions.of_tokens(model, text, &score)?;
        set_manner_targets(&mut cond, &score, clips, coder, model, &actions)?;
    }
    let opts = SampleOptions {
        ddim: DdimOptions {
            steps: req.sampler.steps as usize,
            eta: 0.0,
            seed: req.sampler.seed,
        },
        guidance: Guidance {
            w_content: req.sampler.w_content,
            w_style: req.sampler.w_style,
            ..Guidance::RECOMMENDED
        },
        manner_weight: req.sampler.manner_weight,
        ..SampleOptions::default()
    };
    let keep = req.regenerate.as_ref().map(|r| {
        let fpt = model.config.frames_per_token;
        let mut keep = keep_mask(cond.tokens, &r.frames, fpt);
        for l in &r.locked {
            for (k, kept) in keep.iter_mut().enumerate() {
                *kept |= k * fpt >= l.start && (k + 1) * fpt <= l.end;
            }
        }
        keep
    });
    if let Some(k) = &keep {
        cond.manner.release(k);
    }
    let inpaint = match (&req.regenerate, &keep) {
        (Some(r), Some(k)) => Some(Inpaint {
            latent: &r.latent,
            keep: k,
        }),
        _ => None,
    };
    let mut last_preview: Option<Instant> = None;
    let mut preview_error: Option<WorkerError> = None;
    // The last step's and the last preview decode's durations, to see a deadline coming.
    let mut last_step_at = Instant::now();
    let mut step_cost = Duration::ZERO;
    let mut decode_cost = Duration::ZERO;
    let mut on_step = |s: &StepPreview| {
        let step = s.step + 1;
        step_cost = last_step_at.elapsed();
        last_step_at = Instant::now();
        send(JobEvent::Progress {
            step,
            steps: s.steps,
            elapsed: started.elapsed(),
        });
        let due = match req.preview_every {
            PreviewEvery::Never => false,
            PreviewEvery::Steps(n) => step.is_multiple_of(n.max(1)) || step == s.steps,
            PreviewEvery::Interval(d) => {
                last_preview.is_none_or(|t| t.elapsed() + step_cost + decode_cost >= d)
            }
        };
        if !due || cancel.load(Ordering::Relaxed) || preview_error.is_some() {
            return;
        }
        let started_preview = Instant::now();
        let preview = model
            .decode(s.x0, frames, opts.decode_chunk_tokens)
            .map_err(WorkerError::from)
            .and_then(|f| features_to_motion(&f, req.sampler.foot_lock));
        decode_cost = started_preview.elapsed();
        // The gap is measured between sends, so the next deadline counts from this one.
        last_preview = Some(Instant::now());
        last_step_at = Instant::now();
        match preview {
            Ok(motion) => send(JobEvent::Preview { motion, step }),
            Err(e) => preview_error = Some(e),
        }
    };
    let check = || cancel.load(Ordering::Relaxed);
    let z = model.sample_inpaint(&cond, &opts, inpaint.as_ref(), &mut on_step, &check)?;
    if let Some(e) = preview_error {
        return Err(e);
    }
    let f = model.decode_guided(&z, frames, &cond, &opts)?;
    Ok((features_to_motion(&f, req.sampler.foot_lock)?, z))
}

mod references;
pub use references::*;
