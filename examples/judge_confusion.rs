//! Confusion matrix of an evaluation classifier on whole held-out-take clips.
//!
//! `cargo run --release --example judge_confusion -- DATA_DIR CLASSIFIERS.safetensors [style|content]`

use candle_core::{Device, Tensor, D};
use flexmogen::io::dataset::{Split, CONTENTS, STYLES};
use flexmogen::motion::features::FEATURE_DIM;
use flexmogen::train::classifier::{self, Target};
use flexmogen::train::data_build::FeatureStore;
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(a.len() >= 2, "usage: judge_confusion DATA CLASSIFIERS [style|content]");
    let store = FeatureStore::open(&PathBuf::from(&a[0]))?;
    let target = match a.get(2).map(String::as_str) {
        Some("style") => Target::Style,
        _ => Target::Content,
    };
    let clf = classifier::load(&PathBuf::from(&a[1]), target)?;
    let names: Vec<&str> = match target {
        Target::Style => STYLES.to_vec(),
        Target::Content => CONTENTS.to_vec(),
    };
    let split = if std::env::var("SPLIT").is_ok() { Split::Train } else { Split::HeldOutTake };
    let k = names.len();
    let mut m = vec![vec![0usize; k]; k];
    for (i, e) in store.index.clips.iter().enumerate() {
        if e.split != split || e.frames < 32 {
            continue;
        }
        let x: Vec<f32> = store
            .clip(i)
            .chunks(FEATURE_DIM)
            .flat_map(|r| {
                r.iter()
                    .zip(&store.mean)
                    .zip(&store.std)
                    .map(|((v, m), s)| (v - m) / s)
            })
            .collect();
        let t = Tensor::from_vec(x, (1, e.frames, FEATURE_DIM), &Device::Cpu)?;
        let p = clf.forward(&t)?.argmax(D::Minus1)?.to_vec1::<u32>()?[0] as usize;
        let l = match target {
            Target::Style => e.style,
            Target::Content => e.content,
        };
        m[l][p] += 1;
    }
    let total: usize = m.iter().flatten().sum();
    let hits: usize = (0..k).map(|i| m[i][i]).sum();
    println!("accuracy {:.3} ({hits}/{total})", hits as f32 / total.max(1) as f32);
    for (i, row) in m.iter().enumerate() {
        println!("{:>22} {:?}", names[i], row);
    }
    Ok(())
}
