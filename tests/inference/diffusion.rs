//! DDIM with an oracle x̂0 predictor, schedule sanity, RNG determinism.

use candle_core::{Device, Tensor};
use flexmogen::inference::{
    ddim_sample, ddim_timesteps, DdimOptions, InferenceError, NoiseSchedule, X0Predictor,
};
use flexmogen::model::{ModelConfig, SeededRng};

struct Oracle(Tensor);

impl X0Predictor for Oracle {
    fn predict_x0(&self, z: &Tensor, _t: usize) -> Result<Tensor, InferenceError> {
        assert_eq!(z.dims(), self.0.dims());
        Ok(self.0.clone())
    }
}

#[test]
fn ddim_with_oracle_recovers_the_clean_latent_at_every_step_count() {
    let cfg = ModelConfig::default_cpu();
    let sched = NoiseSchedule::new(&cfg.diffusion);
    let dev = Device::Cpu;
    let z0 = SeededRng::new(77).randn(&[1, 13, 32], &dev).unwrap();
    for steps in [1, 2, 10, 50, 100, 1000] {
        for eta in [0.0, 1.0] {
            let mut worst_preview = 0f32;
            let out = ddim_sample(
                &Oracle(z0.clone()),
                &sched,
                &[1, 13, 32],
                &DdimOptions {
                    steps,
                    eta,
                    seed: 5,
                },
                &dev,
                &mut |s| {
                    let d = (s.x0 - &z0).unwrap().abs().unwrap().flatten_all().unwrap();
                    worst_preview = worst_preview.max(d.max(0).unwrap().to_scalar().unwrap());
                },
                &|| false,
            )
            .unwrap();
            let d = flexmogen::inference::max_abs_diff(&out, &z0).unwrap();
            assert!(d <= 1e-5, "steps {steps} eta {eta}: {d}");
            assert_eq!(worst_preview, 0.0);
        }
    }
}

#[test]
fn timesteps_start_at_pure_noise_and_descend() {
    for steps in [1, 2, 10, 50, 100, 1000] {
        let ts = ddim_timesteps(1000, steps);
        assert_eq!(ts.len(), steps);
        assert_eq!(ts[0], 999);
        assert!(ts.windows(2).all(|w| w[0] > w[1]));
    }
    assert_eq!(ddim_timesteps(1000, 1000).last(), Some(&0));
    let s = NoiseSchedule::new(&ModelConfig::default_cpu().diffusion);
    assert_eq!(s.train_steps(), 1000);
    assert!(s.alpha_bar(0) > 0.999 && s.alpha_bar(999) < 1e-3);
    assert!((1..1000).all(|t| s.alpha_bar(t) < s.alpha_bar(t - 1)));
}

#[test]
fn seeded_rng_is_reproducible_and_roughly_standard_normal() {
    let a = SeededRng::new(1).normals(20_000);
    let b = SeededRng::new(1).normals(20_000);
    assert_eq!(a, b);
    assert_ne!(a, SeededRng::new(2).normals(20_000));
    let mean = a.iter().map(|&x| x as f64).sum::<f64>() / a.len() as f64;
    let var = a.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / a.len() as f64;
    assert!(
        mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
        "mean {mean} var {var}"
    );
}
