//! Fits the manner term's action means (`inference::manner::ActionMeans`): the mean posture
//! statistics of each action over the training clips, so that a reference of another action gives
//! the generated motion its manner (its deviation from its action's mean) and not its action.

use crate::inference::manner::{ActionMeans, STATS_DIM};
use crate::inference::Model;
use crate::io::dataset::{Split, CONTENTS};
use crate::motion::features::Features;
use crate::train::data_build::FeatureStore;

/// What the fit saw and how well the nearest mean tells a clip's action.
pub struct FitReport {
    pub clips: usize,
    pub actions: usize,
    /// Share of the training clips whose nearest action mean is their own action's.
    pub nearest_accuracy: f64,
}

/// The means over every training clip of at least 32 frames (statistics in `model`'s
/// normalization); actions without such a clip are left out.
pub fn fit(store: &FeatureStore, model: &Model) -> anyhow::Result<(ActionMeans, FitReport)> {
    let clips = &store.index.clips;
    let mut sums = vec![vec![0f64; STATS_DIM]; CONTENTS.len()];
    let mut counts = vec![0usize; CONTENTS.len()];
    let mut seen = Vec::new();
    for (i, c) in clips.iter().enumerate() {
        if c.split != Split::Train || c.frames < 32 {
            continue;
        }
        let f = Features {
            data: store.clip(i).to_vec(),
            frames: c.frames,
        };
        let v = model
            .manner_of(&f)
            .map_err(|e| anyhow::anyhow!("clip {}: {e}", c.name))?
            .to_vec();
        for (s, x) in sums[c.content].iter_mut().zip(&v) {
            *s += f64::from(*x);
        }
        counts[c.content] += 1;
        seen.push((v, c.content));
    }
    anyhow::ensure!(
        !seen.is_empty(),
        "no training clips to fit the action means on"
    );
    let present: Vec<usize> = (0..CONTENTS.len()).filter(|&a| counts[a] > 0).collect();
    let means: Vec<f32> = present
        .iter()
        .flat_map(|&a| {
            let n = counts[a] as f64;
            sums[a].iter().map(move |s| (s / n) as f32)
        })
        .collect();
    let m = ActionMeans { means };
    let hits = seen
        .iter()
        .filter(|(v, a)| present[m.nearest(v)] == *a)
        .count();
    let report = FitReport {
        clips: seen.len(),
        actions: present.len(),
        nearest_accuracy: hits as f64 / seen.len() as f64,
    };
    Ok((m, report))
}
