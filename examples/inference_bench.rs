//! Inference benchmark with the default config and random weights (cost does not depend on values):
//! `cargo run --release --example inference_bench [-- --quick]`.

use candle_core::Device;
use flexmogen::inference::bench::{self, BenchOptions};
use flexmogen::inference::{Model, ModelConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = Model::random(&ModelConfig::default_cpu(), 0, &Device::Cpu)?;
    let mut opts = BenchOptions::default();
    if std::env::args().any(|a| a == "--quick") {
        opts.repeats = 1;
    }
    let report = bench::run(&model, &opts)?;
    print!("{report}");
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
