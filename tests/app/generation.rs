//! Generation wiring against a scripted test double: debounce, cancel-and-restart on edit, partial
//! ranges from `changed_range`, progress and the preview slot.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Sender};
use std::sync::{Arc, Mutex};

use flexmogen::app::generation::{
    GenerationBackend, GenerationController, GenerationEvent, GenerationRequest, JobHandle, Notify,
};
use flexmogen::motion::{rig, Motion};
use flexmogen::timeline::{Edit, Timeline};

/// One started job as the test sees it: what was asked, the event sender, the cancel flag.
type Job = (GenerationRequest, Sender<GenerationEvent>, Arc<AtomicBool>);

/// Hands every job's sender and cancel flag to the test, which plays the worker.
#[derive(Clone, Default)]
struct Scripted {
    jobs: Arc<Mutex<Vec<Job>>>,
}

impl GenerationBackend for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }
    fn start(&mut self, request: GenerationRequest, _notify: Notify) -> JobHandle<GenerationEvent> {
        let (tx, rx) = mpsc::channel();
        let cancel = Arc::new(AtomicBool::new(false));
        self.jobs
            .lock()
            .unwrap()
            .push((request, tx, cancel.clone()));
        JobHandle { events: rx, cancel }
    }
}

fn notify() -> Notify {
    Arc::new(|| {})
}

fn motion(frames: usize) -> Arc<Motion> {
    Arc::new(Motion::rest(rig::skeleton(), 30.0, frames))
}

#[test]
fn debounce_cancel_restart_partial_range_and_preview() {
    let backend = Scripted::default();
    let jobs = backend.jobs.clone();
    let mut g = GenerationController::new(Box::new(backend));
    let mut doc = Timeline::demo();
    doc.set_project_dir(Some(PathBuf::from(env!("CARGO_MANIFEST_DIR"))));
    let c0 = doc.compile();

    // An edit starts nothing until the debounce has passed.
    g.on_edit(0.0);
    g.poll(&c0, 0.2, notify());
    assert_eq!(jobs.lock().unwrap().len(), 0);
    g.poll(&c0, 0.45, notify());
    assert_eq!(jobs.lock().unwrap().len(), 1);
    assert!(g.is_running());
    assert_eq!(
        jobs.lock().unwrap()[0].0.range,
        None,
        "first job: whole timeline"
    );

    // Progress with a preview fills the progress bar and the preview slot.
    {
        let j = jobs.lock().unwrap();
        j[0].1
            .send(GenerationEvent::Progress {
                step: 25,
                steps: 100,
                preview: Some(motion(400)),
            })
            .unwrap();
    }
    g.poll(&c0, 1.45, notify());
    let p = g.progress().unwrap();
    assert_eq!((p.step, p.steps), (25, 100));
    assert!(
        (p.eta_seconds().unwrap() - 3.0).abs() < 1e-6,
        "1 s for 25 steps → 3 s left"
    );
    assert!(g.preview.motion.is_some() && !g.preview.is_final);

    // An edit during the job cancels it and restarts after the debounce.
    g.on_edit(1.5);
    assert!(
        jobs.lock().unwrap()[0].2.load(Ordering::Relaxed),
        "stale job cancelled"
    );
    assert!(!g.is_running());
    g.poll(&c0, 1.95, notify());
    assert_eq!(jobs.lock().unwrap().len(), 2);
    {
        let j = jobs.lock().unwrap();
        j[1].1.send(GenerationEvent::Finished(motion(400))).unwrap();
    }
    g.poll(&c0, 2.0, notify());
    assert!(!g.is_running());
    assert!(g.result.is_some() && g.preview.is_final);

    // Editing one prompt: the next job asks only for the frames whose conditions changed.
    let id = doc.text_tracks()[0].clips[1].id;
    doc.apply(Edit::SetPrompt {
        id,
        prompt: "a person runs".into(),
    })
    .unwrap();
    let c1 = doc.compile();
    g.on_edit(3.0);
    g.poll(&c1, 3.5, notify());
    let j = jobs.lock().unwrap();
    assert_eq!(j.len(), 3);
    assert_eq!(j[2].0.range, Some(200..400));
    assert!(j[2].0.previous.is_some(), "context for inpainting the rest");
}

#[test]
fn failures_and_cancel_are_reported_not_fatal() {
    let backend = Scripted::default();
    let jobs = backend.jobs.clone();
    let mut g = GenerationController::new(Box::new(backend));
    g.auto = false;
    let c = Timeline::demo().compile();
    g.on_edit(0.0);
    g.poll(&c, 10.0, notify());
    assert_eq!(
        jobs.lock().unwrap().len(),
        0,
        "auto off: edits start nothing"
    );
    g.start(&c, 10.0, notify());
    jobs.lock().unwrap()[0]
        .1
        .send(GenerationEvent::Failed("out of memory".into()))
        .unwrap();
    g.poll(&c, 10.1, notify());
    assert!(!g.is_running());
    assert_eq!(g.last_error.as_deref(), Some("out of memory"));
    g.start(&c, 11.0, notify());
    g.cancel();
    assert!(jobs.lock().unwrap()[1].2.load(Ordering::Relaxed));
    assert!(!g.is_running());
}
