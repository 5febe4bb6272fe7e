//! VAE and style encoder shapes, chunked decoding, style slots.

use candle_core::Device;
use flexmogen::inference::Model;
use flexmogen::model::{ModelConfig, SeededRng, StyleSlot};
use flexmogen::motion::features::{Features, FEATURE_DIM};
use flexmogen::motion::rig::BodyPart;

#[test]
fn vae_maps_n_frames_to_n_over_4_tokens_and_back() {
    let cfg = ModelConfig::tiny();
    let model = Model::random(&cfg, 1, &Device::Cpu).unwrap();
    let dev = Device::Cpu;
    for frames in [4, 8, 36, 200] {
        let x = SeededRng::new(frames as u64)
            .randn(&[2, frames, FEATURE_DIM], &dev)
            .unwrap();
        let (mean, logvar) = model.nets.vae.encode(&x).unwrap();
        assert_eq!(mean.dims(), &[2, frames / 4, cfg.vae.latent_dim]);
        assert_eq!(logvar.dims(), mean.dims());
        let y = model.nets.vae.decode(&mean).unwrap();
        assert_eq!(y.dims(), &[2, frames, FEATURE_DIM]);
    }
    assert!(model
        .nets
        .vae
        .encode(&SeededRng::new(0).randn(&[1, 6, FEATURE_DIM], &dev).unwrap())
        .is_err());
    // Clips of any length go through encode_motion (padded) and decode trims.
    let clip = Features {
        data: SeededRng::new(3).normals(37 * FEATURE_DIM),
        frames: 37,
    };
    let z = model.encode_motion(&clip).unwrap();
    assert_eq!(z.dims(), &[1, 10, cfg.vae.latent_dim]);
    let out = model.decode(&z, 37, 512).unwrap();
    assert_eq!(out.frames, 37);
    assert_eq!(out.data.len(), 37 * FEATURE_DIM);
}

#[test]
fn chunked_decode_equals_full_decode() {
    for cfg in [ModelConfig::tiny(), ModelConfig::default_cpu()] {
        let model = Model::random(&cfg, 2, &Device::Cpu).unwrap();
        let z = SeededRng::new(4)
            .randn(&[1, 150, cfg.vae.latent_dim], &Device::Cpu)
            .unwrap();
        let full = model.nets.vae.decode(&z).unwrap();
        let chunked = model.nets.vae.decode_chunked(&z, 16).unwrap();
        let d = flexmogen::inference::max_abs_diff(&full, &chunked).unwrap();
        assert!(d <= 1e-4, "chunked decode differs by {d}");
    }
}

#[test]
fn style_slots_cover_the_features_once_and_code_is_384() {
    let mut seen = vec![0; FEATURE_DIM];
    for s in StyleSlot::ALL {
        for c in s.feature_columns() {
            seen[c] += 1;
        }
    }
    assert!(seen.iter().all(|&c| c == 1));
    assert_eq!(
        StyleSlot::for_part(BodyPart::Legs),
        &[StyleSlot::LeftLeg, StyleSlot::RightLeg]
    );
    for p in BodyPart::ALL {
        assert!(!StyleSlot::for_part(p).is_empty());
    }

    let cfg = ModelConfig::default_cpu();
    assert_eq!(cfg.style_dim(), 384);
    let model = Model::random(&cfg, 1, &Device::Cpu).unwrap();
    let clip = Features {
        data: SeededRng::new(5).normals(45 * FEATURE_DIM),
        frames: 45,
    };
    let code = model.encode_style(&clip).unwrap();
    assert_eq!(code.len(), 384);
    assert!(code.iter().all(|v| v.is_finite()));

    // The style decoder (training) rebuilds full frames from trajectory + code + text.
    let dev = Device::Cpu;
    let traj = SeededRng::new(6).randn(&[2, 20, 6], &dev).unwrap();
    let code = SeededRng::new(7).randn(&[2, 384], &dev).unwrap();
    let text = SeededRng::new(8).randn(&[2, 384], &dev).unwrap();
    let y = model
        .nets
        .style_decoder
        .forward(&traj, &code, &text)
        .unwrap();
    assert_eq!(y.dims(), &[2, 20, FEATURE_DIM]);
}

#[test]
fn limb_slots_only_see_themselves_and_the_root() {
    // Changing the left-arm features must not change the right-arm code (mask: self + root).
    let cfg = ModelConfig::tiny();
    let model = Model::random(&cfg, 9, &Device::Cpu).unwrap();
    let mut clip = Features {
        data: SeededRng::new(1).normals(24 * FEATURE_DIM),
        frames: 24,
    };
    let a = model.encode_style(&clip).unwrap();
    for f in 0..24 {
        for c in StyleSlot::LeftArm.feature_columns() {
            clip.data[f * FEATURE_DIM + c] += 1.0;
        }
    }
    let b = model.encode_style(&clip).unwrap();
    let w = cfg.style.part_width;
    let slot = |v: &[f32], s: StyleSlot| v[s.index() * w..(s.index() + 1) * w].to_vec();
    assert_eq!(slot(&a, StyleSlot::RightArm), slot(&b, StyleSlot::RightArm));
    assert_eq!(slot(&a, StyleSlot::Root), slot(&b, StyleSlot::Root));
    assert_ne!(slot(&a, StyleSlot::LeftArm), slot(&b, StyleSlot::LeftArm));
}
