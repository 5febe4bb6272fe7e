//! The shipped text encoder (assets/text_encoder): semantic sanity, unit norm, batching, cache, errors.

use flexmogen::model::text::{TextEncoder, TextEncoderError, TEXT_DIM};
use std::time::Instant;

fn encoder() -> TextEncoder {
    TextEncoder::load(TextEncoder::default_dir()).expect("shipped text encoder loads")
}

fn cos(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[test]
fn similar_prompts_are_closer() {
    let mut enc = encoder();
    let e = enc
        .encode(&["walk forward", "a person walks ahead", "jump in place"])
        .unwrap();
    let (near, far) = (cos(&e[0], &e[1]), cos(&e[0], &e[2]));
    assert!(
        near > far,
        "cos(walk, walks ahead) {near} <= cos(walk, jump) {far}"
    );
}

#[test]
fn embeddings_are_unit_norm() {
    let mut enc = encoder();
    let prompts = [
        "a person walks forward",
        "a person waves with the right hand",
        "",
        "RUN!!! 🏃 über schnell, then stop — and turn left twice",
    ];
    for (p, e) in prompts.iter().zip(enc.encode(&prompts).unwrap()) {
        let n = cos(&e, &e).sqrt();
        assert!((n - 1.0).abs() < 1e-5, "{p:?}: norm {n}");
        assert!(e.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn batch_equals_single() {
    let enc = encoder();
    let prompts = [
        "walk",
        "a person raises both hands above the head and waves them slowly",
        "",
        "jump in place",
    ];
    let batch = enc.encode_uncached(&prompts).unwrap();
    for (p, b) in prompts.iter().zip(&batch) {
        let single = enc.encode_uncached(&[p]).unwrap();
        let max = single[0]
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(max < 1e-5, "{p:?}: batch vs single differ by {max}");
    }
}

#[test]
fn empty_string_and_long_prompt_work() {
    let mut enc = encoder();
    let long = "walk forward and then turn around ".repeat(100); // > 256 word pieces: truncated
    let e = enc.encode(&["", &long]).unwrap();
    assert_eq!(e.len(), 2);
    assert_eq!(e[0].len(), TEXT_DIM);
    assert!(enc.encode(&[]).unwrap().is_empty());
}

#[test]
fn cache_returns_the_same_embeddings() {
    let mut enc = encoder();
    let a = enc.encode(&["walk", "run", "walk"]).unwrap();
    assert_eq!(enc.cached(), 2);
    assert_eq!(a[0], a[2]);
    let b = enc.encode(&["run", "walk", "jump"]).unwrap();
    assert_eq!(b[0], a[1]);
    assert_eq!(b[1], a[0]);
    assert_eq!(enc.cached(), 3);
    assert_eq!(b[2], enc.encode_uncached(&["jump"]).unwrap()[0]);

    enc.set_cache_capacity(1);
    assert_eq!(enc.cached(), 1);
    let c = enc.encode(&["walk", "run", "jump", "walk"]).unwrap();
    assert_eq!((c[0], c[1], c[2], c[3]), (a[0], a[1], b[2], a[0]));
    enc.set_cache_capacity(0);
    assert_eq!(enc.encode(&["walk"]).unwrap()[0], a[0]);
    assert_eq!(enc.cached(), 0);
}

#[test]
fn missing_and_corrupt_files_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let e = TextEncoder::load(dir.path()).unwrap_err();
    assert!(matches!(e, TextEncoderError::Missing { .. }), "{e}");
    assert!(e.to_string().contains("config.json"), "{e}");

    let src = TextEncoder::default_dir();
    for f in ["config.json", "tokenizer.json"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    let e = TextEncoder::load(dir.path()).unwrap_err();
    assert!(e.to_string().contains("model.safetensors"), "{e}");

    std::fs::write(dir.path().join("model.safetensors"), b"not weights").unwrap();
    let e = TextEncoder::load(dir.path()).unwrap_err();
    assert!(matches!(e, TextEncoderError::Invalid { .. }), "{e}");
    assert!(e.to_string().contains("model.safetensors"), "{e}");

    std::fs::write(dir.path().join("tokenizer.json"), b"{").unwrap();
    let e = TextEncoder::load(dir.path()).unwrap_err();
    assert!(e.to_string().contains("tokenizer.json"), "{e}");
}

#[test]
fn default_dir_is_the_shipped_folder() {
    // FLEXMOGEN_ASSETS is checked by a unit test: setting it here would race the other tests.
    if std::env::var_os("FLEXMOGEN_ASSETS").is_none() {
        let dir = TextEncoder::default_dir();
        assert!(dir.ends_with("assets/text_encoder"), "{}", dir.display());
    }
    assert!(TextEncoder::default_dir()
        .join("model.safetensors")
        .is_file());
}

/// Timing, printed not asserted (machines differ): `cargo test --release --test text_encoder -- --ignored --nocapture`.
#[test]
#[ignore]
fn time_one_prompt() {
    let enc = encoder();
    let prompt = ["a person walks forward and waves with the right hand"];
    enc.encode_uncached(&prompt).unwrap(); // warm up
    let n = 50;
    let t = Instant::now();
    for _ in 0..n {
        enc.encode_uncached(&prompt).unwrap();
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    println!("text encoder: {ms:.2} ms per prompt (uncached, mean of {n})");
}
