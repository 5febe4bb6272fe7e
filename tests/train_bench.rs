//! The training benchmark runs every stage's real loss (stages::batch_loss) on a tiny config over the
//! fixture clips, times the three parts of a step, and its dump is consistent: every trained parameter
//! has a gradient, the recorded draws rebuild the recorded inputs, the loss is the recorded one.

use candle_core::Tensor;
use flexmogen::inference::ModelConfig;
use flexmogen::train::bench::{run, StageShape, TrainBenchOptions};
use flexmogen::train::data_build::build;
use flexmogen::train::stages::Stage;

fn load(p: std::path::PathBuf) -> std::collections::HashMap<String, Tensor> {
    candle_core::safetensors::load(p, &candle_core::Device::Cpu).unwrap()
}

fn max_abs(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar()
        .unwrap()
}

#[test]
fn every_stage_is_timed_and_dumped_consistently() {
    let data = tempfile::tempdir().unwrap();
    build(std::path::Path::new("tests/fixtures/bandai"), data.path()).unwrap();
    let dump = tempfile::tempdir().unwrap();
    let mut o = TrainBenchOptions::new(data.path().to_path_buf());
    o.config = ModelConfig::tiny();
    o.stages = [Stage::Vae, Stage::Style, Stage::T2m, Stage::Sam]
        .into_iter()
        .map(|s| StageShape {
            batch: 2,
            frames: 48,
            ..StageShape::recipe(s)
        })
        .collect();
    o.warmup = 1;
    o.repeats = 2;
    o.dump = Some(dump.path().to_path_buf());
    let r = run(&o).unwrap();
    assert_eq!(r.stages.len(), 4);
    for s in &r.stages {
        assert!(s.loss.is_finite() && s.parameters > 0, "{}", s.stage);
        assert_eq!(s.step.samples_ms.len(), 2);
        for p in [&s.forward, &s.backward, &s.optimizer] {
            assert!(p.median_ms > 0.0, "{}", s.stage);
        }
        let d = dump.path().join(s.stage);
        let step: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("step.json")).unwrap()).unwrap();
        let trained: Vec<&str> = step["trained"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let grads = load(d.join("grads.safetensors"));
        let after = load(d.join("after.safetensors"));
        let before = load(d.join("weights.safetensors"));
        assert!(!trained.is_empty());
        for n in &trained {
            assert!(grads.contains_key(*n) && after.contains_key(*n), "{n}");
            assert_eq!(grads[*n].dims(), before[*n].dims(), "{n}");
        }
        // The AdamW step moved the trained weights.
        assert!(trained
            .iter()
            .any(|n| max_abs(&after[*n], &before[*n]) > 0.0));
        let b = load(d.join("batch.safetensors"));
        assert!(b.contains_key("x") && b.contains_key("loss"));
        if matches!(s.stage, "t2m" | "sam") {
            // z_t = √ᾱ z0 + √(1−ᾱ) ε from the recorded draws.
            let z_t = (b["z0"].broadcast_mul(&b["signal_scale"]).unwrap()
                + b["noise"].broadcast_mul(&b["noise_scale"]).unwrap())
            .unwrap();
            assert!(max_abs(&z_t, &b["z_t"]) < 1e-6);
        }
        if s.stage == "sam" {
            let l = (&b["recon_loss"] + (&b["style_loss"] * 0.01).unwrap()).unwrap();
            assert!(max_abs(&l, &b["loss"]) < 1e-6);
        }
    }
}
