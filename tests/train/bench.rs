//! The training benchmark runs every stage's real loss (stages::batch_loss) on a tiny config over the
//! fixture clips, times the three parts of a step, and its dump is consistent: every trained parameter
//! has a gradient, the recorded draws rebuild the recorded inputs, the loss is the recorded one.

use candle_core::Tensor;
use flexmogen::model::ModelConfig;
use flexmogen::train::bench::{run, StageShape, TrainBenchOptions};
use flexmogen::train::data_build::build;
use flexmogen::train::stages::Stage;

fn load(p: std::path::PathBuf) -> std::collections::HashMap<String, Tensor> {
    candle_core::safetensors::load(p, &candle_core::Device::Cpu).unwrap()
}

fn max_abs(a: &Tensor, b: &Tensor) -> f32 {
    flexmogen::inference::max_abs_diff(a, b).unwrap()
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

/// `stages::stage_networks` makes every parameter the stage does not train a constant: the trained
/// parameters' gradients stay what they were with every parameter a variable (up to summation order),
/// and the frozen ones get none (that work was wasted).
#[test]
fn frozen_parameters_as_constants_keep_the_trained_gradients() {
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};
    use flexmogen::model::Networks;
    use flexmogen::train::batch::Rng;
    use flexmogen::train::stages::stage_networks;
    let dev = Device::Cpu;
    let cfg = ModelConfig::tiny();
    let varmap = VarMap::new();
    let all_vars = Networks::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &dev)).unwrap();
    let mut rng = Rng(11);
    let mut rand = |shape: &[usize], scale: f32| {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.normal() * scale).collect();
        Tensor::from_vec(v, shape, &dev).unwrap()
    };
    let named: Vec<(String, candle_core::Var)> = {
        let d = varmap.data().lock().unwrap();
        let mut v: Vec<_> = d.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    for (_, v) in &named {
        v.set(&rand(v.dims(), 0.1)).unwrap();
    }
    let (b, n) = (2, 12);
    let z_t = rand(&[b, n, cfg.latent_dim()], 1.0);
    let z0 = rand(&[b, n, cfg.latent_dim()], 1.0);
    let text = rand(&[b, n, cfg.text_dim], 0.1);
    let style = rand(&[b, n, cfg.style_dim()], 1.0);
    let target = rand(&[b, cfg.style_dim()], 1.0);
    let t = Tensor::new(&[100f32, 700.0], &dev).unwrap();
    let mask = Tensor::ones((b, n), DType::F32, &dev).unwrap();
    // SAM's loss shape: the denoiser with style, then decode and re-encode the style (L_sty).
    let loss_of = |nets: &Networks| {
        let pred = nets
            .denoiser
            .forward(&z_t, &t, &text, &mask, Some((&style, &mask)), None)
            .unwrap();
        let (s, _) = nets
            .style_encoder
            .encode(&nets.vae.decode(&pred).unwrap())
            .unwrap();
        (candle_nn::loss::mse(&pred, &z0).unwrap() + candle_nn::loss::mse(&s, &target).unwrap())
            .unwrap()
    };
    let frozen = stage_networks(&varmap, &cfg, Stage::Sam, &dev).unwrap();
    let (la, lf) = (loss_of(&all_vars), loss_of(&frozen));
    assert_eq!(
        la.to_scalar::<f32>().unwrap().to_bits(),
        lf.to_scalar::<f32>().unwrap().to_bits()
    );
    let (ga, gf) = (la.backward().unwrap(), lf.backward().unwrap());
    // Largest trained gradient, the floor of the comparison (some gradients are exactly zero in
    // exact arithmetic, e.g. the key gate's bias under an all-ones style mask, and only rounding noise).
    let global = named
        .iter()
        .filter(|(n, _)| Stage::Sam.trains(n))
        .map(|(_, v)| {
            let g = ga.get(v.as_tensor()).unwrap();
            g.abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        })
        .fold(0f32, f32::max);
    assert!(global > 0.0);
    let mut trained = 0;
    for (name, v) in &named {
        let (a, f) = (ga.get(v.as_tensor()), gf.get(v.as_tensor()));
        if Stage::Sam.trains(name) {
            let (a, f) = (a.unwrap(), f.unwrap());
            let va: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
            let vf: Vec<f32> = f.flatten_all().unwrap().to_vec1().unwrap();
            // Equal up to float summation order (candle accumulates a node's gradient in graph
            // order, which the constants change).
            let scale = va
                .iter()
                .fold(0f32, |m, x| m.max(x.abs()))
                .max(1e-3 * global);
            let diff = va
                .iter()
                .zip(&vf)
                .fold(0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(
                diff <= 1e-5 * scale,
                "{name}: gradients differ by {diff} (max {scale})"
            );
            trained += 1;
        } else {
            assert!(f.is_none(), "{name}: frozen but has a gradient");
            if name.starts_with("denoiser.layers.") {
                assert!(
                    a.is_some(),
                    "{name}: no gradient with every parameter a variable"
                );
            }
        }
    }
    assert!(trained >= 16, "{trained}");
}
