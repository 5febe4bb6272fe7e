//! The vocabulary of a trained model (`model::vocabulary`) from the data it was trained on: the
//! contents and styles of the training split, each content with its captions, and the outside
//! threshold calibrated on the captions of the contents it did not see.

use std::path::Path;

use super::captions::CAPTIONS;
use super::data_build::Index;
use crate::io::dataset::Split;
use crate::model::text::TextEncoder;
use crate::model::vocabulary::{calibrate, KnownAction, Vocabulary};

/// Content and style labels with training clips, of the given Bandai datasets (all when empty).
pub fn trained_labels(index: &Index, datasets: &[u8]) -> (Vec<usize>, Vec<usize>) {
    let mut contents = vec![false; index.contents.len()];
    let mut styles = vec![false; index.styles.len()];
    for c in &index.clips {
        if c.split == Split::Train && (datasets.is_empty() || datasets.contains(&c.dataset)) {
            contents[c.content] = true;
            styles[c.style] = true;
        }
    }
    let on = |v: Vec<bool>| {
        v.iter()
            .enumerate()
            .filter(|(_, b)| **b)
            .map(|(i, _)| i)
            .collect()
    };
    (on(contents), on(styles))
}

pub fn build(index: &Index, datasets: &[u8], enc: &mut TextEncoder) -> anyhow::Result<Vocabulary> {
    let (contents, styles) = trained_labels(index, datasets);
    anyhow::ensure!(
        !contents.is_empty(),
        "no training clips of datasets {datasets:?}"
    );
    let mut trained = Vec::new();
    let mut untrained = Vec::new();
    for (c, caps) in CAPTIONS.iter().enumerate() {
        let embs = enc.encode(caps).map_err(|e| anyhow::anyhow!("{e}"))?;
        if contents.contains(&c) {
            trained.extend(embs.into_iter().map(|e| (c, e)));
        } else {
            untrained.extend(embs);
        }
    }
    let (outside_below, calibration) = calibrate(&trained, &untrained);
    Ok(Vocabulary {
        actions: contents
            .iter()
            .map(|&c| KnownAction {
                name: index.contents[c].clone(),
                captions: CAPTIONS[c].iter().map(|s| s.to_string()).collect(),
            })
            .collect(),
        manners: styles.iter().map(|&s| index.styles[s].clone()).collect(),
        outside_below,
        calibration,
    })
}

/// Builds the vocabulary of `data` and writes it into the model folder `model`.
pub fn write(
    data: &Path,
    datasets: &[u8],
    text_dir: &Path,
    model: &Path,
) -> anyhow::Result<Vocabulary> {
    let store = super::data_build::FeatureStore::open(data)?;
    let mut enc = TextEncoder::load(text_dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    let v = build(&store.index, datasets, &mut enc)?;
    crate::model::vocabulary::save(model, &v).map_err(anyhow::Error::msg)?;
    Ok(v)
}
