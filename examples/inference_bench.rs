//! Inference benchmark with the default config and random weights (cost does not depend on values):
//! `cargo run --release --example inference_bench [-- --quick]` (env `MLP_RATIO=2` for the cheaper MLP).

use candle_core::Device;
use flexmogen::inference::bench::{self, BenchOptions};
use flexmogen::inference::{Model, ModelConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut cfg = ModelConfig::default_cpu();
    // `MLP_RATIO=2` measures the cheaper denoiser MLP (the MLP is most of a step's matrix work).
    if let Ok(r) = std::env::var("MLP_RATIO") {
        cfg.denoiser.mlp_ratio = r.parse()?;
    }
    let model = Model::random(&cfg, 0, &Device::Cpu)?;
    let mut opts = BenchOptions::default();
    if std::env::args().any(|a| a == "--quick") {
        opts.repeats = 1;
    }
    let report = bench::run(&model, &opts)?;
    print!("{report}");
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
