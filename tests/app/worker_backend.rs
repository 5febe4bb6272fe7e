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
    let (progress, previews, m) = run_with_previews(backend, request);
    (progress, previews.len(), m)
}

/// Progress events, the previews and the result of one job.
fn run_with_previews(
    backend: &mut WorkerBackend,
    request: GenerationRequest,
) -> (usize, Vec<Arc<Motion>>, Arc<Motion>) {
    let notify: Notify = Arc::new(|| {});
    let h = backend.start(request, notify);
    let (mut progress, mut previews) = (0, Vec::new());
    for e in h.events.iter() {
        match e {
            GenerationEvent::Progress { preview, .. } => {
                progress += 1;
                previews.extend(preview);
            }
            GenerationEvent::Finished(m) => return (progress, previews, m),
            other => panic!("unexpected {other:?}"),
        }
    }
    panic!("no result");
}

/// Poses of `frames` agree (a rotation and its negation are the same).
fn same_poses(a: &Motion, b: &Motion, frames: std::ops::Range<usize>) {
    for f in frames {
        for (x, y) in a.rotations(f).iter().zip(b.rotations(f)) {
            assert!(
                x.abs_diff_eq(*y, 1e-4) || x.abs_diff_eq(-*y, 1e-4),
                "frame {f}"
            );
        }
    }
}

/// The real backend on a tiny random model.
fn tiny_backend() -> WorkerBackend {
    let model = Model::random(&ModelConfig::tiny(), 1, &Device::Cpu).unwrap();
    WorkerBackend::with_worker(Worker::spawn(Arc::new(model), FakeText::default()), "tiny")
}

/// The demo timeline's conditions at 4 steps.
fn demo_conditions() -> flexmogen::timeline::CompiledTimeline {
    let mut tl = Timeline::demo();
    tl.set_project_dir(Some(PathBuf::from(env!("CARGO_MANIFEST_DIR"))));
    let mut compiled = tl.compile();
    compiled.sampler.steps = 4;
    compiled
}

#[test]
fn demo_timeline_generates_and_regenerates_a_range() {
    let mut backend = tiny_backend();
    assert_eq!(backend.status().as_deref(), Some("tiny"));
    let compiled = demo_conditions();
    let frames = compiled.frames as usize;

    let (progress, previews, first) = run(
        &mut backend,
        GenerationRequest {
            compiled: compiled.clone(),
            range: None,
            previous: None,
            locked: vec![],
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
            locked: vec![],
        },
    );
    assert_eq!(second.num_frames(), frames);
    // Far before the range, poses match the previous result (features equal there).
    same_poses(&first, &second, 0..150);
}

/// A take saved with its latent and adopted by a fresh backend (a reopened project) is inpainted
/// around an edit, not generated again from scratch.
#[test]
fn a_reopened_take_keeps_its_frames_outside_an_edit() {
    let mut backend = tiny_backend();
    let compiled = demo_conditions();
    let request = |range, previous, seed| {
        let mut compiled = compiled.clone();
        compiled.sampler.seed = seed;
        GenerationRequest {
            compiled,
            range,
            previous,
            locked: vec![],
        }
    };
    let (_, _, first) = run(&mut backend, request(None, None, 1));
    let latent = backend
        .latent_of(&first)
        .expect("the backend has the take's latent");

    // Saved and read back, as a project's take file does.
    let dir = tempfile::tempdir().unwrap();
    let path = flexmogen::timeline::project::take_path(&dir.path().join("p.json"));
    flexmogen::timeline::project::save_take(&path, &first, "c", Some(&latent)).unwrap();
    let saved = flexmogen::timeline::project::load_take(&path)
        .unwrap()
        .unwrap();
    let reopened = Arc::new(saved.motion);
    let mut fresh = tiny_backend();
    fresh.adopt(&reopened, saved.latent.unwrap());
    // Another seed: only the inpainting can keep frames far from the edit as they were.
    let (_, _, second) = run(
        &mut fresh,
        request(Some(200..240), Some(reopened.clone()), 2),
    );
    same_poses(&first, &second, 0..150);
}

/// Locked frames come back exactly when everything else regenerates with another seed.
#[test]
fn locked_frames_survive_a_regeneration_with_another_seed() {
    let mut backend = tiny_backend();
    let mut compiled = demo_conditions();
    let frames = compiled.frames;
    let (_, _, first) = run(
        &mut backend,
        GenerationRequest {
            compiled: compiled.clone(),
            range: None,
            previous: None,
            locked: vec![],
        },
    );
    compiled.sampler.seed += 1;
    let (_, previews, second) = run_with_previews(
        &mut backend,
        GenerationRequest {
            compiled,
            range: Some(0..frames),
            previous: Some(first.clone()),
            locked: std::iter::once(100..200).collect(),
        },
    );
    for f in 100..200 {
        assert_eq!(first.rotations(f), second.rotations(f), "frame {f}");
        assert_eq!(first.translations(f), second.translations(f), "frame {f}");
    }
    // While it denoises, the preview already shows the locked frames as they stay.
    assert!(!previews.is_empty());
    for p in &previews {
        for f in 100..200 {
            assert_eq!(first.rotations(f), p.rotations(f), "preview, frame {f}");
            assert_eq!(
                first.translations(f),
                p.translations(f),
                "preview, frame {f}"
            );
        }
    }
    let moved = (300..400).any(|f| {
        first
            .rotations(f)
            .iter()
            .zip(second.rotations(f))
            .any(|(a, b)| !a.abs_diff_eq(*b, 1e-3))
    });
    assert!(moved, "the unlocked frames regenerated");
}
