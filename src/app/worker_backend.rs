//! The real generation backend: the inference [`Worker`] behind the app's [`GenerationBackend`].
//! Loading the model and the text encoder takes seconds, so it happens on a thread at startup; jobs
//! started meanwhile wait for it on their forwarding thread, never on the UI thread. Each job gets a
//! small forwarding thread that turns worker events into the app's and keeps the latents of the last
//! few results, so a later partial regeneration can inpaint around the edited range, also after an
//! undo brought an earlier take back.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use candle_core::Tensor;

use super::generation::{GenerationBackend, GenerationEvent, GenerationRequest, JobHandle, Notify};
use crate::inference::load_model;
use crate::inference::worker::{JobEvent, PreviewEvery, Regenerate, Worker};
use crate::model::text::TextEncoder;
use crate::motion::Motion;

/// Latents kept for inpainting (a 2,000-frame take's is 500 × 32 floats).
const KEPT_LATENTS: usize = 8;

enum Load {
    Loading,
    Ready(Arc<Worker>),
    Failed(String),
}

struct Shared {
    load: Mutex<Load>,
    ready: Condvar,
    /// One-line state for the UI ("loading model…", the weights in use, or why it failed).
    status: Mutex<String>,
    /// Recent finished results and their latents, newest first, for inpainting (as many as the app
    /// keeps takes).
    last: Mutex<std::collections::VecDeque<(Arc<Motion>, Tensor)>>,
}

impl Shared {
    /// Keeps `take`'s latent for later inpainting, newest first.
    fn remember(&self, take: Arc<Motion>, latent: Tensor) {
        let mut last = self.last.lock().expect("last lock");
        last.push_front((take, latent));
        last.truncate(KEPT_LATENTS);
    }
}

/// Where the model and the text encoder are loaded from.
#[derive(Clone, Debug)]
pub struct ModelPaths {
    pub model_dir: PathBuf,
    pub text_dir: PathBuf,
}

impl ModelPaths {
    /// `assets/models/default` and `assets/text_encoder` under `assets`.
    pub fn under(assets: &Path) -> Self {
        ModelPaths {
            model_dir: assets.join("models").join("default"),
            text_dir: assets.join("text_encoder"),
        }
    }
}

pub struct WorkerBackend {
    shared: Arc<Shared>,
}

impl WorkerBackend {
    /// Starts loading on a thread and returns at once; `wake` is called when loading ends.
    pub fn spawn_loading(paths: ModelPaths, wake: Option<Notify>) -> Self {
        let shared = Arc::new(Shared {
            load: Mutex::new(Load::Loading),
            ready: Condvar::new(),
            status: Mutex::new("loading model…".into()),
            last: Mutex::new(Default::default()),
        });
        let s = shared.clone();
        std::thread::spawn(move || {
            let result = load_model(&paths.model_dir).and_then(|(model, line)| {
                let text = TextEncoder::load(&paths.text_dir)
                    .map_err(|e| format!("cannot load the text encoder: {e}"))?;
                Ok((Worker::spawn(Arc::new(model), text), line))
            });
            let (state, line) = match result {
                Ok((w, line)) => (Load::Ready(Arc::new(w)), line),
                Err(e) => (Load::Failed(e.clone()), e),
            };
            *s.status.lock().expect("status lock") = line;
            *s.load.lock().expect("load lock") = state;
            s.ready.notify_all();
            if let Some(w) = wake {
                w();
            }
        });
        WorkerBackend { shared }
    }

    /// A backend over a worker that is already running (tests, embedding).
    pub fn with_worker(worker: Worker, status: impl Into<String>) -> Self {
        WorkerBackend {
            shared: Arc::new(Shared {
                load: Mutex::new(Load::Ready(Arc::new(worker))),
                ready: Condvar::new(),
                status: Mutex::new(status.into()),
                last: Mutex::new(Default::default()),
            }),
        }
    }
}

/// Blocks (on the job's thread) until loading ends or the job is cancelled.
fn wait_ready(shared: &Shared, cancel: &AtomicBool) -> Option<Result<Arc<Worker>, String>> {
    let mut g = shared.load.lock().expect("load lock");
    loop {
        match &*g {
            Load::Ready(w) => return Some(Ok(w.clone())),
            Load::Failed(e) => return Some(Err(e.clone())),
            Load::Loading if cancel.load(Ordering::Relaxed) => return None,
            Load::Loading => {
                g = shared
                    .ready
                    .wait_timeout(g, Duration::from_millis(100))
                    .expect("load lock")
                    .0;
            }
        }
    }
}

impl GenerationBackend for WorkerBackend {
    fn name(&self) -> &str {
        "FlexMoGen model (inference worker)"
    }

    fn latent_of(&self, take: &Arc<Motion>) -> Option<super::generation::TakeLatent> {
        let last = self.shared.last.lock().expect("last lock");
        let (_, z) = last.iter().find(|(m, _)| Arc::ptr_eq(m, take))?;
        let values = z.flatten_all().ok()?.to_vec1::<f32>().ok()?;
        Some((z.dims().to_vec(), values))
    }

    fn adopt(&mut self, take: &Arc<Motion>, (shape, values): super::generation::TakeLatent) {
        let Ok(z) = Tensor::from_vec(values, shape.as_slice(), &candle_core::Device::Cpu) else {
            return;
        };
        self.shared.remember(take.clone(), z);
    }

    fn status(&self) -> Option<String> {
        Some(self.shared.status.lock().expect("status lock").clone())
    }

    fn start(&mut self, request: GenerationRequest, notify: Notify) -> JobHandle<GenerationEvent> {
        let (tx, rx) = mpsc::channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        let shared = self.shared.clone();
        std::thread::spawn(move || {
            let send = |e: GenerationEvent| {
                // Wake the UI for previews and endings only: a repaint per step would have the window
                // (on a software renderer: the same two cores) compete with the denoiser it shows.
                let wake = !matches!(&e, GenerationEvent::Progress { preview: None, .. });
                let _ = tx.send(e);
                if wake {
                    notify();
                }
            };
            let worker = match wait_ready(&shared, &flag) {
                None => return send(GenerationEvent::Cancelled),
                Some(Err(e)) => return send(GenerationEvent::Failed(e)),
                Some(Ok(w)) => w,
            };
            let mut job = request.compiled.job();
            // A preview decode costs about one denoiser pass: a few per second is enough to watch,
            // and DESIGN.md asks for one at least every 250 ms. The worker decodes early enough that
            // the next step would not push the gap past this deadline. The UI picks a preview up on
            // its next frame, so on a software renderer (~82 ms frames under lavapipe) gaps come in
            // whole frames, and a 200 ms deadline often waited a third frame (scripts/profile_ui.sh;
            // benches/README.md has the gaps measured at each deadline). Previews cost the worker
            // about 12 % of its time at 120 ms against 7 % at 200. With a GPU's 16 ms frames the gap is the deadline
            // plus at most one frame.
            // FLEXMOGEN_PREVIEW_MS overrides it (profiling).
            let ms = std::env::var("FLEXMOGEN_PREVIEW_MS")
                .ok()
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(120);
            job.preview_every = PreviewEvery::Interval(Duration::from_millis(ms));
            let mut locked: Vec<std::ops::Range<usize>> = request
                .locked
                .iter()
                .map(|r| r.start as usize..r.end as usize)
                .collect();
            if let (Some(range), Some(prev)) = (&request.range, &request.previous) {
                let last = shared.last.lock().expect("last lock");
                let cfg = &worker.model().config;
                let tokens = (request.compiled.frames as usize).div_ceil(cfg.frames_per_token);
                let shape = [1, tokens, cfg.latent_dim()];
                if let Some((m, latent)) = last.iter().find(|(m, _)| Arc::ptr_eq(m, prev)) {
                    // A latent read back from a take file must fit this model before it is used.
                    if m.num_frames() == request.compiled.frames as usize && latent.dims() == shape
                    {
                        job.regenerate = Some(Regenerate {
                            locked: locked.clone(),
                            frames: range.start as usize..range.end as usize,
                            latent: latent.clone(),
                        });
                        // The frames of the kept tokens are the previous take's exactly: its
                        // latent alone does not give them back where a last projection in feature
                        // space (the manner term's) made them.
                        let fpt = cfg.frames_per_token;
                        let a = range.start as usize / fpt * fpt;
                        let b = (range.end as usize).div_ceil(fpt) * fpt;
                        locked = crate::motion::splice::merge_ranges(
                            locked
                                .iter()
                                .cloned()
                                .chain([0..a, b..request.compiled.frames as usize]),
                        );
                    }
                }
            }
            let h = worker.start_with(job, flag, None);
            for e in h.events.iter() {
                match e {
                    JobEvent::Progress { step, steps, .. } => send(GenerationEvent::Progress {
                        step: step as u32,
                        steps: steps as u32,
                        preview: None,
                    }),
                    JobEvent::Preview { mut motion, step } => {
                        // A preview shows the locked frames as they will stay, not the
                        // denoiser's guess at them.
                        if let Some(prev) = request.previous.as_ref().filter(|_| !locked.is_empty())
                        {
                            crate::motion::splice::keep_locked(&mut motion, prev, &locked);
                        }
                        send(GenerationEvent::Progress {
                            step: step as u32,
                            steps: request.compiled.sampler.steps.max(1),
                            preview: Some(Arc::new(motion)),
                        })
                    }
                    JobEvent::Done { mut motion, latent } => {
                        if let Some(prev) = request.previous.as_ref().filter(|_| !locked.is_empty())
                        {
                            crate::motion::splice::keep_locked(&mut motion, prev, &locked);
                        }
                        let m = Arc::new(motion);
                        shared.remember(m.clone(), latent);
                        return send(GenerationEvent::Finished(m));
                    }
                    JobEvent::Failed(e) => return send(GenerationEvent::Failed(e.to_string())),
                    JobEvent::Cancelled => return send(GenerationEvent::Cancelled),
                }
            }
            send(GenerationEvent::Failed(
                "the inference worker stopped".into(),
            ));
        });
        JobHandle { events: rx, cancel }
    }
}
