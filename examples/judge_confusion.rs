//! Confusion matrix of an evaluation classifier on whole clips (rows: label, columns: prediction).
//!
//! `cargo run --release --example judge_confusion -- DATA_DIR CLASSIFIERS.safetensors [style|content] [train]`
//! (held-out takes by default; `train` for the training clips). A judge that reads well on training
//! clips and poorly on held-out ones (as with a wrong conv1d gradient) shows here first.

use flexmogen::io::dataset::{Split, CONTENTS, STYLES};
use flexmogen::train::classifier::{self, Target};
use flexmogen::train::data_build::FeatureStore;
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(
        a.len() >= 2,
        "usage: judge_confusion DATA CLASSIFIERS [style|content] [train]"
    );
    let store = FeatureStore::open(&PathBuf::from(&a[0]))?;
    let (target, names) = match a.get(2).map(String::as_str) {
        Some("style") => (Target::Style, STYLES.to_vec()),
        _ => (Target::Content, CONTENTS.to_vec()),
    };
    let split = match a.get(3).map(String::as_str) {
        Some("train") => Split::Train,
        _ => Split::HeldOutTake,
    };
    let clf = classifier::load(&PathBuf::from(&a[1]), target)?;
    let k = names.len();
    let mut m = vec![vec![0usize; k]; k];
    for (label, pred) in classifier::clip_predictions(&store, &clf, split)? {
        m[label][pred] += 1;
    }
    let total: usize = m.iter().flatten().sum();
    let hits: usize = (0..k).map(|i| m[i][i]).sum();
    println!(
        "{split:?}: accuracy {:.3} ({hits}/{total})",
        hits as f32 / total.max(1) as f32
    );
    for (name, row) in names.iter().zip(&m) {
        println!("{name:>22} {row:?}");
    }
    Ok(())
}
