//! The app's real backend (the inference worker behind `GenerationBackend`) on a tiny random model:
//! a whole-timeline job, then a partial one that inpaints around the edited range.

use candle_core::Device;
use flexmogen::app::generation::{GenerationBackend, GenerationEvent, GenerationRequest, Notify};
use flexmogen::app::worker_backend::WorkerBackend;
use flexmogen::inference::worker::Worker;
use flexmogen::inference::Model;
use flexmogen::model::ModelConfig;
use flexmogen::motion::Motion;
use flexmogen::timeline::Timeline;
use std::path::PathBuf;
use std::sync::Arc;

use crate::common::FakeText;

fn run(backend: &mut WorkerBackend, request: GenerationRequest) -> (usize, usize, Arc<Motion>) {
    let notify: Notify = Arc::new(|| {});
    let h = backend.start(request, notify);
    let (mut progress, mut previews) = (0, 0);
    for e in h.events.iter() {
        match e {
            GenerationEvent::Progress { preview, .. } => {
                progress += 1;
                previews += usize::from(preview.is_some());
            }
            GenerationEvent::Finished(m) => return (progress, previews, m),
            other => panic!("unexpected {other:?}"),
        }
    }
    panic!("no result");
}

#[test]
fn demo_timeline_generates_and_regenerates_a_range() {
    let model = Model::random(&ModelConfig::tiny(), 1, &Device::Cpu).unwrap();
    let mut backend =
        WorkerBackend::with_worker(Worker::spawn(Arc::new(model), FakeText::default()), "tiny");
    assert_eq!(backend.status().as_deref(), Some("tiny"));
    let mut tl = Timeline::demo();
    tl.set_project_dir(Some(PathBuf::from(env!("CARGO_MANIFEST_DIR"))));
    let mut compiled = tl.compile();
    compiled.sampler.steps = 4;
    let frames = compiled.frames as usize;

    let (progress, previews, first) = run(
        &mut backend,
        GenerationRequest {
            compiled: compiled.clone(),
            range: None,
            previous: None,
        },
    );
    assert!(progress >= 4, "{progress} progress events");
    assert!(previews >= 1);
    assert_eq!(first.num_frames(), frames);
    assert_eq!(first.num_joints(), 21);

    let (_, _, second) = run(
        &mut backend,
        GenerationRequest {
            compiled,
            range: Some(200..240),
            previous: Some(first.clone()),
        },
    );
    assert_eq!(second.num_frames(), frames);
    // Far before the range, poses match the previous result (features equal there).
    for f in 0..150 {
        for (a, b) in first.rotations(f).iter().zip(second.rotations(f)) {
            assert!(
                a.abs_diff_eq(*b, 1e-4) || a.abs_diff_eq(-*b, 1e-4),
                "frame {f}"
            );
        }
    }
}
