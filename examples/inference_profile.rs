//! Rough per-component timing of one guided denoiser step (200 frames, 3 CFG rows), wall and CPU time.
use candle_core::{Device, Module, Tensor};
use flexmogen::inference::bench::full_conditions;
use flexmogen::inference::chunked::{prepare_rows, Row};
use flexmogen::inference::{Model, ModelConfig, SeededRng};
use std::time::Instant;

use flexmogen::inference::bench::cpu_secs as cpu;

fn time(label: &str, reps: usize, mut f: impl FnMut()) {
    f();
    let (w, c) = (Instant::now(), cpu());
    for _ in 0..reps {
        f();
    }
    let n = reps as f64;
    println!(
        "{label:24} wall {:7.3} ms  cpu {:7.3} ms",
        w.elapsed().as_secs_f64() * 1e3 / n,
        (cpu() - c) * 1e3 / n
    );
}

fn main() {
    let dev = Device::Cpu;
    let mut cfg = ModelConfig::default_cpu();
    if let Ok(r) = std::env::var("MLP_RATIO") {
        cfg.denoiser.mlp_ratio = r.parse().unwrap();
    }
    let model = Model::random(&cfg, 0, &dev).unwrap();
    let den = &model.nets.denoiser;
    let cond = full_conditions(&model, 200);
    let rows = [
        Row {
            text: false,
            style: false,
        },
        Row {
            text: true,
            style: false,
        },
        Row {
            text: false,
            style: true,
        },
    ];
    let prep = prepare_rows(den, &cond, &rows, &dev).unwrap();
    let n = cond.tokens;
    let z = SeededRng::new(0).randn(&[1, n, 32], &dev).unwrap();
    let plan = den.plan(n, None, &dev).unwrap();
    let t = Tensor::new(&[500f32], &dev).unwrap();
    let reps = 50;
    time("denoiser step (3 rows)", reps, || {
        den.forward_prepared(&z, &t, &prep, &plan).unwrap();
    });
    let x = SeededRng::new(1).randn(&[3, n, 256], &dev).unwrap();
    let l = &den.layers[0];
    let sam = prep.sam.as_ref().unwrap();
    time("  attention", reps, || {
        l.attn
            .forward(&x, &plan, Some(&sam[0].0), Some(&sam[0].1))
            .unwrap();
    });
    time("  mlp", reps, || {
        l.mlp.forward(&x).unwrap();
    });
    let hmid = l.mlp.fc1.forward(&x).unwrap();
    time("    fc1", reps, || {
        l.mlp.fc1.forward(&x).unwrap();
    });
    time("    gelu (tanh)", reps, || {
        hmid.gelu().unwrap();
    });
    time("    gelu_erf", reps, || {
        hmid.gelu_erf().unwrap();
    });
    time("    silu", reps, || {
        hmid.silu().unwrap();
    });
    time("    fc2", reps, || {
        l.mlp.fc2.forward(&hmid).unwrap();
    });
    time("  qkv linears", reps, || {
        l.attn.q.forward(&x).unwrap();
        l.attn.k.forward(&x).unwrap();
        l.attn.v.forward(&x).unwrap();
    });
    time("  layernorm", reps, || {
        l.ln1.forward(&x).unwrap();
    });
    time("decode 50 tokens", 10, || {
        model.nets.vae.decode(&z).unwrap();
    });
}
