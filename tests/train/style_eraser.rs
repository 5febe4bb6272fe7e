//! The style code's content eraser as the model applies it: the tensor path (`StyleEncoder::erase`,
//! used by `Model::encode_style` and SAM training) equals the fitted formula (`erase::Eraser::apply`),
//! and a model file from before the eraser existed loads with it at zero, the identity.

use candle_core::{Device, Tensor};
use flexmogen::inference::Model;
use flexmogen::model::weights::{random_tensors, save_dir};
use flexmogen::model::{ModelConfig, WeightsSource};
use flexmogen::motion::features::{Features, FEATURE_DIM};
use flexmogen::train::erase::Eraser;

fn clip() -> Features {
    Features {
        data: (0..48 * FEATURE_DIM)
            .map(|i| ((i % 89) as f32 * 0.41).sin() * 0.3)
            .collect(),
        frames: 48,
    }
}

#[test]
fn the_models_eraser_is_the_fitted_formula() {
    let cfg = ModelConfig::tiny();
    let dev = Device::Cpu;
    let mut t = random_tensors(&cfg, 3, &dev).unwrap();
    let (slots, w) = t["style_encoder.eraser.center"].dims2().unwrap();
    let proj: Vec<f32> = (0..slots * w * w)
        .map(|i| ((i * 7919) % 113) as f32 / 113.0 - 0.5)
        .collect();
    let center: Vec<f32> = (0..slots * w).map(|i| (i as f32 * 0.13).cos()).collect();
    t.insert(
        "style_encoder.eraser.proj".into(),
        Tensor::from_vec(proj.clone(), (slots, w, w), &dev).unwrap(),
    );
    t.insert(
        "style_encoder.eraser.center".into(),
        Tensor::from_vec(center.clone(), (slots, w), &dev).unwrap(),
    );
    let model = Model::from_tensors(cfg, t, WeightsSource::Random { seed: 3 }, &dev).unwrap();
    let raw = model.raw_style_code(&clip()).unwrap();
    let erased = model.encode_style(&clip()).unwrap();
    let expect = Eraser { proj, center }.apply(&raw, slots, w);
    let worst = erased
        .iter()
        .zip(&expect)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(
        worst < 1e-4,
        "tensor eraser differs from the formula by {worst}"
    );
    assert!(raw.iter().zip(&erased).any(|(a, b)| (a - b).abs() > 1e-3));
}

#[test]
fn a_model_file_without_an_eraser_loads_with_the_identity() {
    let cfg = ModelConfig::tiny();
    let dev = Device::Cpu;
    let mut t = random_tensors(&cfg, 4, &dev).unwrap();
    t.retain(|name, _| !name.starts_with("style_encoder.eraser."));
    let dir = tempfile::tempdir().unwrap();
    save_dir(dir.path(), &cfg, &t, None).unwrap();
    let model = Model::load(dir.path()).expect("an older model file still loads");
    assert_eq!(
        model.raw_style_code(&clip()).unwrap(),
        model.encode_style(&clip()).unwrap()
    );
}
