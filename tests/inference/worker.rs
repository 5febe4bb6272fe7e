//! The inference worker on a tiny random model: events, previews, cancel, determinism, reference
//! errors, style codes from BVH files and sub-range regeneration by latent inpainting.

use candle_core::Device;
use flexmogen::inference::score::*;
use flexmogen::inference::worker::*;
use flexmogen::inference::{Model, SamplerSettings};
use flexmogen::model::ModelConfig;
use flexmogen::motion::rig::BodyPart;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use crate::common::FakeText;

fn worker() -> Worker {
    let model = Model::random(&ModelConfig::tiny(), 3, &Device::Cpu).unwrap();
    Worker::spawn(Arc::new(model), FakeText::default())
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bandai")
        .join(name)
}

fn request(frames: usize, steps: u32, seed: u64) -> JobRequest {
    JobRequest {
        input: JobInput::Clips(ClipScoreInput {
            frames,
            text: vec![TextInterval {
                blend_in: 0,
                start: 0,
                end: frames as i64,
                prompt: "a person walks forward".into(),
            }],
            ..Default::default()
        }),
        sampler: SamplerSettings {
            steps,
            seed,
            ..Default::default()
        },
        preview_every: PreviewEvery::Never,
        regenerate: None,
    }
}

fn done(e: JobEvent) -> (flexmogen::motion::Motion, candle_core::Tensor) {
    match e {
        JobEvent::Done { motion, latent } => (motion, latent),
        other => panic!("expected Done, got {other:?}"),
    }
}

#[test]
fn progress_per_step_previews_and_result() {
    let w = worker();
    let mut req = request(40, 6, 1);
    req.preview_every = PreviewEvery::Steps(2);
    let mut progress = Vec::new();
    let mut previews = Vec::new();
    let last = w.start(req).wait(|e| match e {
        JobEvent::Progress { step, steps, .. } => progress.push((*step, *steps)),
        JobEvent::Preview { motion, step } => previews.push((*step, motion.num_frames())),
        _ => {}
    });
    assert_eq!(progress, (1..=6).map(|s| (s, 6)).collect::<Vec<_>>());
    assert_eq!(previews, vec![(2, 40), (4, 40), (6, 40)]);
    let (motion, latent) = done(last);
    assert_eq!(motion.num_frames(), 40);
    assert_eq!(motion.num_joints(), 21);
    assert_eq!(latent.dims(), &[1, 10, ModelConfig::tiny().latent_dim()]);
}

#[test]
fn interval_previews_come_before_their_deadline() {
    let steps_with_previews = |every: PreviewEvery| {
        let mut req = request(40, 6, 1);
        req.preview_every = every;
        let mut seen = Vec::new();
        worker().start(req).wait(|e| {
            if let JobEvent::Preview { step, .. } = e {
                seen.push(*step)
            }
        });
        seen
    };
    // A deadline already passed: every step previews. One far away: only the first step does.
    assert_eq!(
        steps_with_previews(PreviewEvery::Interval(std::time::Duration::ZERO)),
        (1..=6).collect::<Vec<_>>()
    );
    assert_eq!(
        steps_with_previews(PreviewEvery::Interval(std::time::Duration::from_secs(3600))),
        vec![1]
    );
}

#[test]
fn cancel_stops_before_the_next_step() {
    let w = worker();
    let seen = Arc::new(AtomicUsize::new(0));
    // The notify hook runs on the worker right after each event: cancelling there, after the 3rd
    // progress event, must leave no 4th step.
    let cancel_slot: Arc<std::sync::Mutex<Option<Arc<std::sync::atomic::AtomicBool>>>> =
        Default::default();
    let (s, c) = (seen.clone(), cancel_slot.clone());
    let notify: Notify = Arc::new(move || {
        if s.fetch_add(1, Ordering::SeqCst) + 1 == 3 {
            if let Some(flag) = c.lock().unwrap().as_ref() {
                flag.store(true, Ordering::SeqCst);
            }
        }
    });
    // The lock is held until the flag is installed, so the hook cannot run before it is there.
    let h = {
        let mut guard = cancel_slot.lock().unwrap();
        let h = w.start_notify(request(40, 50, 1), Some(notify));
        *guard = Some(h.cancel.clone());
        h
    };
    let mut steps = 0;
    let last = h.wait(|e| {
        if matches!(e, JobEvent::Progress { .. }) {
            steps += 1;
        }
    });
    assert!(matches!(last, JobEvent::Cancelled), "{last:?}");
    assert_eq!(steps, 3);
}

#[test]
fn same_seed_same_motion_other_seed_differs() {
    let w = worker();
    let (a, za) = done(w.start(request(24, 4, 9)).wait(|_| {}));
    let (b, zb) = done(w.start(request(24, 4, 9)).wait(|_| {}));
    let (c, _) = done(w.start(request(24, 4, 10)).wait(|_| {}));
    assert_eq!(a.rotations, b.rotations);
    assert_eq!(a.translations, b.translations);
    assert_eq!(
        za.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        zb.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    assert_ne!(a.rotations, c.rotations);
}

#[test]
fn missing_reference_fails_naming_the_file() {
    let w = worker();
    let mut req = request(24, 3, 0);
    let missing = PathBuf::from("/nonexistent/styles/elderly_missing.bvh");
    if let JobInput::Clips(c) = &mut req.input {
        c.style = vec![StyleInterval {
            blend_in: 0,
            start: 0,
            end: 24,
            code: missing.clone(),
            strength: 1.0,
        }];
    }
    match w.start(req).wait(|_| {}) {
        JobEvent::Failed(e) => {
            let msg = e.to_string();
            assert!(msg.contains("elderly_missing.bvh"), "{msg}");
        }
        other => panic!("expected Failed, got {other:?}"),
    }
}

#[test]
fn style_codes_from_bvh_are_cached_and_usable() {
    let model = Arc::new(Model::random(&ModelConfig::tiny(), 3, &Device::Cpu).unwrap());
    let mut coder = ModelStyleCoder::new(model.clone());
    let path = fixture("dataset-2_run_active_001.bvh");
    let a = coder.style_code(&path).unwrap();
    let b = coder.style_code(&path).unwrap();
    assert_eq!(a, b);
    assert_eq!(coder.cached(), 1);
    assert!(a.0.iter().all(|v| v.is_finite()));
    // Tiny config: 8 values per slot, stored at the start of each 64-wide slot.
    let w = model.config.style.part_width;
    for s in StyleSlot::ALL {
        assert!(a.part(s)[w..].iter().all(|&v| v == 0.0));
    }

    let w = Worker::spawn(model, FakeText::default());
    let (plain, _) = done(w.start(request(24, 3, 0)).wait(|_| {}));
    let mut req = request(24, 3, 0);
    // The learned path alone: the manner term moves the legs whatever the weights.
    req.sampler.manner_weight = 0.0;
    if let JobInput::Clips(c) = &mut req.input {
        c.parts[BodyPart::Legs] = vec![StyleInterval {
            blend_in: 0,
            start: 0,
            end: 24,
            code: path,
            strength: 1.0,
        }];
    }
    let (styled, _) = done(w.start(req).wait(|_| {}));
    // SAM gates are zero at random init, so a style cannot move the output yet (up to rounding of
    // the larger CFG batch).
    for (a, b) in plain.rotations.iter().zip(&styled.rotations) {
        assert!(
            a.abs_diff_eq(*b, 1e-3) || a.abs_diff_eq(-*b, 1e-3),
            "{a} vs {b}"
        );
    }
}

/// 48 frames of `prompt` at 3 steps, `reference` on the legs lane, no foot cleanup.
fn legs_styled(prompt: &str, reference: &Path, manner_weight: f32) -> JobRequest {
    let mut req = request(48, 3, 0);
    req.sampler.manner_weight = manner_weight;
    req.sampler.foot_lock = false;
    if let JobInput::Clips(c) = &mut req.input {
        c.text[0].prompt = prompt.into();
        c.parts[BodyPart::Legs] = vec![StyleInterval {
            blend_in: 0,
            start: 0,
            end: 48,
            code: reference.to_path_buf(),
            strength: 1.0,
        }];
    }
    req
}

#[test]
fn the_manner_term_gives_a_lane_its_references_posture_and_only_that_lane() {
    use flexmogen::inference::manner::MannerStats;
    use flexmogen::model::style::StyleSlot;
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/default");
    let model = Arc::new(Model::load(&shipped).unwrap());
    let path = fixture("dataset-2_walk_elderly_002.bvh");
    let target = ModelStyleCoder::new(model.clone()).manner(&path).unwrap();
    let w = Worker::spawn(model.clone(), FakeText::default());
    let run = |manner_weight: f32| {
        let req = legs_styled("a person walks forward", &path, manner_weight);
        let (m, _) = done(w.start(req).wait(|_| {}));
        let f = flexmogen::motion::features::encode(&m).unwrap();
        model.manner_of(&f).unwrap()
    };
    let dist = |a: &MannerStats, b: &MannerStats, s: StyleSlot| -> f32 {
        let i = s.index();
        a.mean[i]
            .iter()
            .zip(&b.mean[i])
            .map(|(x, y)| (x - y).abs())
            .sum::<f32>()
            / a.mean[i].len() as f32
    };
    let (plain, matched) = (run(0.0), run(1.0));
    assert!(
        model.manner_gate.is_some(),
        "the shipped model has its manner gate"
    );
    for leg in [StyleSlot::LeftLeg, StyleSlot::RightLeg] {
        let (before, after) = (dist(&plain, &target, leg), dist(&matched, &target, leg));
        // Not exact: the moved 6D rotation features are made rotations again when decoded.
        assert!(after < 0.2 * before, "{leg:?}: {before} → {after}");
    }
    // The arms have no reference: the term imposes nothing on them (they still follow what the
    // legs' change does to the shared latent).
    let (arm, leg) = (
        dist(&matched, &target, StyleSlot::LeftArm),
        dist(&matched, &target, StyleSlot::LeftLeg),
    );
    assert!(arm > 3.0 * leg, "arm {arm} vs leg {leg} from the reference");
}

#[test]
fn the_manner_gate_keeps_a_reference_of_another_action_out() {
    // The elderly walk on the legs lane, with the real text encoder: under a walk prompt the gate
    // is open (the test above shows the legs then take its posture); under a wave prompt it is
    // shut, and the take is exactly the one without the term.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/default");
    let model = Arc::new(Model::load(&shipped).unwrap());
    let text = flexmogen::model::text::TextEncoder::load(
        flexmogen::model::text::TextEncoder::default_dir(),
    )
    .unwrap();
    let w = Worker::spawn(model.clone(), text);
    let path = fixture("dataset-2_walk_elderly_002.bvh");
    let run = |prompt: &str, manner_weight: f32| {
        done(
            w.start(legs_styled(prompt, &path, manner_weight))
                .wait(|_| {}),
        )
        .0
    };
    let wave = "a person waves with both hands";
    let (off, on) = (run(wave, 0.0), run(wave, 1.0));
    assert_eq!(
        off.rotations, on.rotations,
        "a walk reference moved a wave's legs"
    );
    let (off, on) = (
        run("a person walks forward", 0.0),
        run("a person walks forward", 1.0),
    );
    assert_ne!(
        off.rotations, on.rotations,
        "the gate shut on a walk's own reference"
    );
}

#[test]
fn long_references_are_read_through_a_window() {
    let clip = flexmogen::io::bvh::read_file(&fixture("dataset-2_walk_elderly_002.bvh")).unwrap();
    let short = reference_window(&clip.motion);
    assert_eq!(short.num_frames(), clip.motion.num_frames());
    let mut long = clip.motion.clone();
    for _ in 0..6 {
        let l = long.clone();
        long.rotations.extend_from_slice(&l.rotations);
        long.translations.extend_from_slice(&l.translations);
    }
    let n = long.num_frames();
    let keep = (REFERENCE_WINDOW_SECONDS * long.fps).ceil() as usize;
    assert!(n > keep, "{n} frames");
    let w = reference_window(&long);
    assert_eq!(w.num_frames(), keep);
    let start = (n - keep) / 2;
    assert_eq!(w.rotations(0), long.rotations(start));
}

#[test]
fn regenerating_a_range_keeps_the_latent_outside_it() {
    let w = worker();
    let frames = 240; // 60 tokens; tiny receptive field = 2 layers × K 2 = 4 tokens
    let (_, prev) = done(w.start(request(frames, 5, 1)).wait(|_| {}));

    // Edit the prompt over frames 100..140 (tokens 25..35) and regenerate only there.
    let mut req = request(frames, 5, 1);
    if let JobInput::Clips(c) = &mut req.input {
        c.text = vec![
            TextInterval {
                blend_in: 0,
                start: 0,
                end: 100,
                prompt: "a person walks forward".into(),
            },
            TextInterval {
                blend_in: 0,
                start: 100,
                end: 140,
                prompt: "a person waves with the right hand".into(),
            },
            TextInterval {
                blend_in: 0,
                start: 140,
                end: frames as i64,
                prompt: "a person walks forward".into(),
            },
        ];
    }
    req.regenerate = Some(Regenerate {
        locked: vec![],
        frames: 100..140,
        latent: prev.clone(),
    });
    let (_, next) = done(w.start(req).wait(|_| {}));
    let p = prev.squeeze(0).unwrap().to_vec2::<f32>().unwrap();
    let n = next.squeeze(0).unwrap().to_vec2::<f32>().unwrap();
    for k in 0..60 {
        if !(25..35).contains(&k) {
            assert_eq!(
                p[k], n[k],
                "token {k} outside the range must be kept exactly"
            );
        }
    }
    let changed = (25..35).filter(|&k| p[k] != n[k]).count();
    assert!(changed > 0, "the edited range must change");

    // Decoded features far from the range (beyond the VAE's reach) match too.
    let model = w.model();
    let fp = model.decode(&prev, frames, 512).unwrap();
    let fnx = model.decode(&next, frames, 512).unwrap();
    let far = (0..60).chain(180..240);
    for f in far {
        for (a, b) in fp.row(f).iter().zip(fnx.row(f)) {
            assert!((a - b).abs() < 1e-4, "frame {f}: {a} vs {b}");
        }
    }
}

#[test]
fn keep_mask_widens_to_whole_tokens() {
    assert_eq!(
        keep_mask(6, &(5..9), 4),
        vec![true, false, false, true, true, true]
    );
    assert_eq!(keep_mask(3, &(0..12), 4), vec![false; 3]);
}

#[test]
fn windowed_inpainting_matches_the_full_pass() {
    // A sequence much longer than the regenerated range plus its halo (layers × window tokens).
    let model = Model::random(&ModelConfig::tiny(), 5, &Device::Cpu).unwrap();
    let frames = 800;
    let mut cond = model.conditions(frames);
    let tokens = cond.tokens;
    let text: Vec<f32> = (0..model.config.text_dim)
        .map(|i| (i as f32 * 0.1).sin())
        .collect();
    cond.set_text(0..tokens, &text);
    let mut opts = flexmogen::inference::SampleOptions::default();
    opts.ddim.steps = 4;
    let prev = model
        .sample_inpaint(&cond, &opts, None, &mut |_| {}, &|| false)
        .unwrap();
    let keep: Vec<bool> = (0..tokens).map(|k| !(90..100).contains(&k)).collect();
    let ip = flexmogen::inference::Inpaint {
        latent: &prev,
        keep: &keep,
    };
    opts.ddim.seed = 9;
    let windowed = model
        .sample_inpaint(&cond, &opts, Some(&ip), &mut |_| {}, &|| false)
        .unwrap();
    opts.inpaint_window = false;
    let full = model
        .sample_inpaint(&cond, &opts, Some(&ip), &mut |_| {}, &|| false)
        .unwrap();
    let max_diff = |a: &candle_core::Tensor, b: &candle_core::Tensor| {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    let d = max_diff(&windowed, &full);
    assert!(d < 1e-4, "windowed and full inpainting differ by {d}");
    assert!(max_diff(&full, &prev) > 1e-3, "the range was regenerated");
}
