//! Fits the manner term's eraser of action directions (`inference::manner::MannerEraser`): per body
//! part, LEACE (`train::erase`) on the training clips' posture statistics with their content labels,
//! so that a reference of another action gives the generated motion its manner and not its action.

use crate::inference::manner::{MannerEraser, MannerStats, MANNER_SLOTS, SLOT_STATS};
use crate::inference::Model;
use crate::io::dataset::{Split, CONTENTS};
use crate::motion::features::Features;
use crate::train::data_build::FeatureStore;

/// One clip's statistics as the eraser reads them: per slot of [`MANNER_SLOTS`], means then spreads.
pub fn stats_vector(s: &MannerStats) -> Vec<f32> {
    MANNER_SLOTS
        .iter()
        .flat_map(|sl| {
            s.mean[sl.index()]
                .iter()
                .chain(&s.std[sl.index()])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The eraser fitted on every training clip of at least 32 frames (statistics in `model`'s
/// normalization). Returns it with the number of clips it saw.
pub fn fit(store: &FeatureStore, model: &Model) -> anyhow::Result<(MannerEraser, usize)> {
    let clips = &store.index.clips;
    let mut vecs = Vec::new();
    let mut labels = Vec::new();
    for (i, c) in clips.iter().enumerate() {
        if c.split != Split::Train || c.frames < 32 {
            continue;
        }
        let f = Features {
            data: store.clip(i).to_vec(),
            frames: c.frames,
        };
        let s = model
            .manner_of(&f)
            .map_err(|e| anyhow::anyhow!("clip {}: {e}", c.name))?;
        vecs.push(stats_vector(&s));
        labels.push(c.content);
    }
    anyhow::ensure!(!vecs.is_empty(), "no training clips to fit the eraser on");
    let e = super::erase::fit(
        &vecs,
        &labels,
        CONTENTS.len(),
        MANNER_SLOTS.len(),
        SLOT_STATS,
    );
    Ok((MannerEraser { proj: e.proj }, vecs.len()))
}
