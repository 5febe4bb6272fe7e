//! Model files: round trip and every load error, each naming the file and tensor.

use candle_core::{Device, Tensor};
use flexmogen::inference::{InferenceError, Model};
use flexmogen::model::weights::{self, CONFIG_FILE, WEIGHTS_FILE};
use flexmogen::model::{ModelConfig, WeightsError};
use std::collections::HashMap;
use std::path::Path;

fn saved(dir: &Path) -> Model {
    let m = Model::random(&ModelConfig::tiny(), 11, &Device::Cpu).unwrap();
    m.save(dir).unwrap();
    m
}

fn write_config(dir: &Path, cfg: &ModelConfig) {
    std::fs::write(dir.join(CONFIG_FILE), serde_json::to_string(cfg).unwrap()).unwrap();
}

fn load_err(dir: &Path) -> WeightsError {
    match Model::load(dir) {
        Err(InferenceError::Weights(e)) => e,
        Err(e) => panic!("expected a weights error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

/// Rewrites the weights file with `edit` applied to the tensor map.
fn rewrite(dir: &Path, edit: impl FnOnce(&mut HashMap<String, Tensor>)) {
    let m = Model::load(dir).unwrap();
    let mut t = m.tensors().clone();
    edit(&mut t);
    weights::save_dir(dir, &m.config, &t, None).unwrap();
}

#[test]
fn round_trip_keeps_every_tensor_and_the_random_flag() {
    let d = tempfile::tempdir().unwrap();
    let m = saved(d.path());
    assert!(d.path().join(CONFIG_FILE).is_file() && d.path().join(WEIGHTS_FILE).is_file());
    let l = Model::load(d.path()).unwrap();
    assert_eq!(l.config, m.config);
    assert!(l.is_random_init(), "a saved random init stays flagged");
    assert_eq!(
        l.tensors().len(),
        weights::expected_tensors(&m.config).unwrap().len()
    );
    for (k, v) in m.tensors() {
        assert_eq!(
            v.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            l.tensors()[k]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap(),
            "{k}"
        );
    }
    assert!(l.tensors().contains_key("norm.mean") && l.tensors().contains_key("norm.std"));
    // Trained files (no random seed in the metadata) are not flagged.
    weights::save_dir(d.path(), &m.config, m.tensors(), None).unwrap();
    assert!(!Model::load(d.path()).unwrap().is_random_init());
    // Missing directory → random fallback is explicit.
    let r = Model::load_or_random(&d.path().join("nope"), &ModelConfig::tiny(), 3).unwrap();
    assert!(r.is_random_init());
}

#[test]
fn f16_weights_are_accepted_and_converted() {
    let d = tempfile::tempdir().unwrap();
    let m = saved(d.path());
    let t: HashMap<String, Tensor> = m
        .tensors()
        .iter()
        .map(|(k, v)| (k.clone(), v.to_dtype(candle_core::DType::F16).unwrap()))
        .collect();
    candle_core::safetensors::save(&t, d.path().join(WEIGHTS_FILE)).unwrap();
    let l = Model::load(d.path()).unwrap();
    assert_eq!(
        l.tensors()["denoiser.in_proj.weight"].dtype(),
        candle_core::DType::F32
    );
}

#[test]
fn missing_dir_and_files() {
    let d = tempfile::tempdir().unwrap();
    let gone = d.path().join("absent");
    let e = load_err(&gone);
    assert!(
        matches!(e, WeightsError::MissingDir(_)) && e.to_string().contains("absent"),
        "{e}"
    );

    saved(d.path());
    std::fs::remove_file(d.path().join(WEIGHTS_FILE)).unwrap();
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::MissingFile(_)) && e.to_string().contains(WEIGHTS_FILE),
        "{e}"
    );

    std::fs::remove_file(d.path().join(CONFIG_FILE)).unwrap();
    let e = load_err(d.path());
    assert!(e.to_string().contains(CONFIG_FILE), "{e}");
}

#[test]
fn truncated_and_corrupt_files() {
    let d = tempfile::tempdir().unwrap();
    saved(d.path());
    let p = d.path().join(WEIGHTS_FILE);
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::Corrupt { .. }) && e.to_string().contains(WEIGHTS_FILE),
        "{e}"
    );
    std::fs::write(&p, b"definitely not safetensors").unwrap();
    assert!(matches!(load_err(d.path()), WeightsError::Corrupt { .. }));

    std::fs::write(d.path().join(CONFIG_FILE), "{ not json").unwrap();
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::BadConfig { .. }) && e.to_string().contains(CONFIG_FILE),
        "{e}"
    );
}

#[test]
fn missing_unexpected_and_misshapen_tensors() {
    let d = tempfile::tempdir().unwrap();
    saved(d.path());
    let name = "denoiser.layers.1.attn.k.weight";
    rewrite(d.path(), |t| {
        t.remove(name);
    });
    let e = load_err(d.path());
    assert!(matches!(e, WeightsError::MissingTensor { .. }), "{e}");
    assert!(
        e.to_string().contains(name) && e.to_string().contains(WEIGHTS_FILE),
        "{e}"
    );

    saved(d.path());
    rewrite(d.path(), |t| {
        t.insert(
            name.into(),
            Tensor::zeros((3, 5), candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
    });
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::WrongShape { .. }) && e.to_string().contains(name),
        "{e}"
    );

    saved(d.path());
    rewrite(d.path(), |t| {
        t.insert(
            "denoiser.extra".into(),
            Tensor::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
    });
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::UnexpectedTensor { .. })
            && e.to_string().contains("denoiser.extra"),
        "{e}"
    );
}

#[test]
fn wrong_dtype_nan_and_bad_normalization() {
    let d = tempfile::tempdir().unwrap();
    let m = saved(d.path());
    let name = "vae.enc.in_proj.bias";
    let mut t = m.tensors().clone();
    t.insert(
        name.into(),
        t[name].to_dtype(candle_core::DType::F64).unwrap(),
    );
    candle_core::safetensors::save(&t, d.path().join(WEIGHTS_FILE)).unwrap();
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::WrongDtype { .. }) && e.to_string().contains(name),
        "{e}"
    );

    let mut t = m.tensors().clone();
    let mut v = t[name].to_vec1::<f32>().unwrap();
    v[3] = f32::NAN;
    t.insert(
        name.into(),
        Tensor::from_vec(v.clone(), v.len(), &Device::Cpu).unwrap(),
    );
    weights::save_dir(d.path(), &m.config, &t, None).unwrap();
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::NotFinite { index: 3, .. }) && e.to_string().contains(name),
        "{e}"
    );

    let mut t = m.tensors().clone();
    t.insert(
        "norm.std".into(),
        Tensor::zeros(134, candle_core::DType::F32, &Device::Cpu).unwrap(),
    );
    weights::save_dir(d.path(), &m.config, &t, None).unwrap();
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::BadNormalization { .. }) && e.to_string().contains("norm.std"),
        "{e}"
    );
}

#[test]
fn config_mismatch() {
    let d = tempfile::tempdir().unwrap();
    saved(d.path());
    // Weights of the tiny config under a config that says something else: caught tensor by tensor.
    let mut cfg = ModelConfig::tiny();
    cfg.denoiser.width = 24;
    write_config(d.path(), &cfg);
    let e = load_err(d.path());
    assert!(matches!(e, WeightsError::WrongShape { .. }), "{e}");
    // A config for another feature vector.
    let mut cfg = ModelConfig::tiny();
    cfg.feature_dim = 135;
    write_config(d.path(), &cfg);
    let e = load_err(d.path());
    assert!(
        matches!(e, WeightsError::ConfigMismatch { .. }) && e.to_string().contains("feature_dim"),
        "{e}"
    );
    // A directory whose config is not the one the caller expects.
    saved(d.path());
    let r = Model::load_on(d.path(), Some(&ModelConfig::default_cpu()), &Device::Cpu);
    assert!(matches!(
        r,
        Err(InferenceError::Weights(WeightsError::ConfigMismatch { .. }))
    ));
}

#[test]
fn a_config_of_absurd_size_is_refused_before_allocating() {
    let d = tempfile::tempdir().unwrap();
    saved(d.path());
    // 10^12 wide: 4 TB for one layer norm, refused at the first tensor that size.
    let mut cfg = ModelConfig::tiny();
    cfg.denoiser.width = 1_000_000_000_000;
    cfg.denoiser.heads = 4;
    write_config(d.path(), &cfg);
    let e = match Model::load(d.path()) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("loaded"),
    };
    assert!(e.contains("more than 1073741824 parameters"), "{e}");
}
