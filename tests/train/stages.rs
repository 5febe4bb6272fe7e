//! Every training stage runs on a tiny config over the fixture clips, lowers its loss, resumes from its
//! checkpoint, and the last stage writes a model directory that inference loads.

use flexmogen::inference::Model;
use flexmogen::model::ModelConfig;
use flexmogen::train::data_build::build;
use flexmogen::train::runner::{RunOptions, LOSS_LOG};
use flexmogen::train::stages::{train_stage, Recipe, Stage, StageOptions};

fn losses(dir: &std::path::Path) -> Vec<f32> {
    std::fs::read_to_string(dir.join(LOSS_LOG))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn each_stage_lowers_its_loss_and_the_chain_exports_a_model() {
    let data = tempfile::tempdir().unwrap();
    build(std::path::Path::new("tests/fixtures/bandai"), data.path()).unwrap();
    let run = tempfile::tempdir().unwrap();
    let opts = |steps: usize, resume: bool| StageOptions {
        data: data.path().to_path_buf(),
        run: run.path().to_path_buf(),
        config: ModelConfig::tiny(),
        batch: 4,
        max_frames: 64,
        text_dir: flexmogen::model::text::TextEncoder::default_dir(),
        recipe: Recipe::default(),
        warm_start: None,
        run_opts: RunOptions {
            max_steps: steps,
            lr: 3e-3,
            warmup: 5,
            log_every: 1,
            quiet: true,
            resume,
            ..Default::default()
        },
    };
    for stage in [Stage::Vae, Stage::Style, Stage::T2m, Stage::Sam] {
        let mut o = opts(120, false);
        if stage == Stage::Style {
            // The style encoder learns manners with the contrastive term, on made manners too.
            o.recipe.style_contrastive = 0.5;
            o.recipe.manner_aug = 0.5;
        }
        let s = train_stage(stage, &o).unwrap();
        assert_eq!(s.steps, 120);
        if stage == Stage::Sam {
            // SAM starts as an exact no-op (zero gates), so a short run moves its loss too little to
            // compare; what must hold is that its gates left zero (checked on the exported model below).
            continue;
        }
        let l = losses(&run.path().join(stage.name()));
        let head: f32 = l[..30].iter().sum::<f32>() / 30.0;
        let tail: f32 = l[l.len() - 30..].iter().sum::<f32>() / 30.0;
        assert!(tail < head, "{}: loss {head} → {tail}", stage.name());
    }
    // Resuming continues from the checkpoint's step count; these steps put every row, target and
    // references alike, in a made manner.
    let mut more = opts(130, true);
    more.recipe.manner_aug = 1.0;
    let s = train_stage(Stage::Sam, &more).unwrap();
    assert_eq!(s.steps, 130);
    let model = Model::load(&run.path().join("model")).unwrap();
    assert!(!model.is_random_init());
    // The first gate by name (the map's own order differs between loads).
    let (gate_name, gate) = model
        .tensors()
        .iter()
        .filter(|(k, _)| k.starts_with("denoiser.sam.") && k.contains("k_gate"))
        .min_by_key(|(k, _)| k.as_str())
        .unwrap();
    let moved = max_abs(gate);
    assert!(moved > 0.0, "SAM gates are still zero after training");
    // SAM fitted the style code's content eraser, kept it through the resume, and the model applies it.
    let enc = &model.nets.style_encoder;
    assert!(max_abs(&enc.eraser_proj) > 0.0, "eraser not fitted");
    let clip = flexmogen::motion::features::Features {
        data: (0..64 * flexmogen::motion::features::FEATURE_DIM)
            .map(|i| ((i % 97) as f32 * 0.37).sin())
            .collect(),
        frames: 64,
    };
    let (raw, erased) = (
        model.raw_style_code(&clip).unwrap(),
        model.encode_style(&clip).unwrap(),
    );
    assert!(raw.iter().zip(&erased).any(|(a, b)| (a - b).abs() > 1e-6));

    // A fresh SAM run in another folder, warm-started from this one's SAM checkpoint, begins with its
    // gates and eraser (one step at a learning rate too small to move them visibly).
    let run2 = tempfile::tempdir().unwrap();
    for stage in [Stage::Vae, Stage::Style, Stage::T2m] {
        let (from, to) = (
            run.path().join(stage.name()),
            run2.path().join(stage.name()),
        );
        std::fs::create_dir_all(&to).unwrap();
        for f in std::fs::read_dir(&from).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
        }
    }
    let mut warm = opts(1, false);
    warm.run = run2.path().to_path_buf();
    warm.run_opts.lr = 1e-12;
    warm.warm_start = Some(run.path().join("sam").join("checkpoint.safetensors"));
    train_stage(Stage::Sam, &warm).unwrap();
    let model2 = Model::load(&run2.path().join("model")).unwrap();
    let gate2 = &model2.tensors()[gate_name];
    let diff = max_abs(&(gate2 - gate).unwrap());
    assert!(
        diff < 1e-6 * moved.max(1.0),
        "warm start lost the gates ({diff})"
    );
    let e2 = max_abs(&(&model2.nets.style_encoder.eraser_proj - &enc.eraser_proj).unwrap());
    assert!(e2 < 1e-6, "warm start refitted the eraser ({e2})");

    // With another style encoder in the run, the warm start's eraser does not fit it: it is fitted
    // again on this encoder's codes.
    let style_ckpt = run2.path().join("style").join("checkpoint.safetensors");
    let mut tensors =
        candle_core::safetensors::load(&style_ckpt, &candle_core::Device::Cpu).unwrap();
    for (k, t) in tensors.iter_mut() {
        // Not a uniform scale: LEACE is equivariant under linear maps of the codes, so a scaled
        // encoder would get the same eraser back.
        if k == "style_encoder.head.weight" {
            let n = t.elem_count();
            let bump: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin() * 0.5).collect();
            let bump = candle_core::Tensor::from_vec(bump, t.shape(), t.device()).unwrap();
            *t = (&*t + bump).unwrap();
        }
    }
    candle_core::safetensors::save(&tensors, &style_ckpt).unwrap();
    std::fs::remove_dir_all(run2.path().join("sam")).unwrap();
    train_stage(Stage::Sam, &warm).unwrap();
    let model3 = Model::load(&run2.path().join("model")).unwrap();
    let e3 = &model3.nets.style_encoder.eraser_proj;
    assert!(max_abs(e3) > 0.0, "eraser not fitted for the new encoder");
    assert!(
        max_abs(&(e3 - &enc.eraser_proj).unwrap()) > 1e-4,
        "the warm start's eraser was kept for another encoder"
    );
}

fn max_abs(t: &candle_core::Tensor) -> f32 {
    t.abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}
