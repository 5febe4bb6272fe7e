//! The classifiers that judge motion, and the motion they are shown: real clips fitted to a length and
//! generations as the app exports them.

use crate::motion::features::{self, Features, FEATURE_DIM};
use crate::motion::foot_lock;
use crate::train::classifier::{self, Classifier, Target};
use crate::train::data_build::FeatureStore;
use crate::train::metrics::foot_skating_ratio;
use crate::train::motion_quality::{self, MotionQuality};
use anyhow::Context as _;
use candle_core::{Device, Tensor, D};
use std::path::Path;

pub(super) struct Judges {
    pub(super) style: Classifier,
    pub(super) content: Classifier,
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl Judges {
    /// The style and content classifiers of one file, fed features standardized as the data set's.
    pub(super) fn load(path: &Path, store: &FeatureStore) -> anyhow::Result<Judges> {
        Ok(Judges {
            style: classifier::load(path, Target::Style)?,
            content: classifier::load(path, Target::Content)?,
            mean: store.mean.clone(),
            std: store.std.clone(),
        })
    }

    fn tensor(&self, f: &Features) -> anyhow::Result<Tensor> {
        let x: Vec<f32> = f
            .data
            .chunks(FEATURE_DIM)
            .flat_map(|r| {
                r.iter()
                    .zip(&self.mean)
                    .zip(&self.std)
                    .map(|((v, m), s)| (v - m) / s)
            })
            .collect();
        Ok(Tensor::from_vec(
            x,
            (1, f.frames, FEATURE_DIM),
            &Device::Cpu,
        )?)
    }

    pub(super) fn probs(&self, clf: &Classifier, f: &Features) -> anyhow::Result<Vec<f32>> {
        let logits = clf.forward(&self.tensor(f)?)?;
        Ok(candle_nn::ops::softmax(&logits, D::Minus1)?
            .flatten_all()?
            .to_vec1()?)
    }

    pub(super) fn embed(&self, f: &Features) -> anyhow::Result<Vec<f32>> {
        let a = self
            .style
            .embed(&self.tensor(f)?)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let b = self
            .content
            .embed(&self.tensor(f)?)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(a.into_iter().chain(b).collect())
    }
}

/// A clip's raw features, looped (by repeating the clip) or cut to `frames`.
pub(super) fn fit_length(store: &FeatureStore, clip: usize, frames: usize) -> Features {
    let rows = store.clip(clip);
    let n = rows.len() / FEATURE_DIM;
    let data = (0..frames)
        .flat_map(|f| {
            rows[(f % n) * FEATURE_DIM..(f % n + 1) * FEATURE_DIM]
                .iter()
                .copied()
        })
        .collect();
    Features { data, frames }
}

/// What a generation exports, for the judges: its features (foot contacts cleaned up when asked), the
/// skating ratio and motion-quality measures before and after the cleanup.
pub(super) struct Exported {
    pub features: Features,
    pub raw_skate: f32,
    pub skate: f32,
    pub raw_quality: MotionQuality,
    pub quality: MotionQuality,
}

/// The motion a generation exports (foot contacts cleaned up when `lock`), as features for the judges,
/// with its skating ratio before and after the cleanup.
pub(super) fn exported(f: &Features, lock: bool) -> anyhow::Result<(Features, f32, f32)> {
    let e = exported_with_quality(f, lock)?;
    Ok((e.features, e.raw_skate, e.skate))
}

/// [`exported`] with the motion-quality measures of the motion before and after the cleanup.
pub(super) fn exported_with_quality(f: &Features, lock: bool) -> anyhow::Result<Exported> {
    let mut motion =
        features::decode(f, crate::motion::FPS as f32, Default::default()).context("decode")?;
    let raw = foot_skating_ratio(&motion);
    let raw_quality = motion_quality::measure(&motion);
    if !lock {
        return Ok(Exported {
            features: f.clone(),
            raw_skate: raw,
            skate: raw,
            raw_quality,
            quality: raw_quality,
        });
    }
    let before = motion.clone();
    let report = foot_lock::clean_up(&mut motion, f);
    // Only what the cleanup changed is added to the model's features: re-encoding everything would also
    // re-orthonormalize the model's 6D rotations, which moves low-variance channels by many standard
    // deviations and says nothing about the motion.
    let mut locked = f.clone();
    // The root's corrected steps, in each frame's own heading (as decode integrates them).
    let mut yaw = 0f32;
    for k in 0..f.frames.saturating_sub(1) {
        let step = report.root_offset[k + 1] - report.root_offset[k];
        let local = glam::Quat::from_rotation_y(yaw).inverse() * step;
        let row = locked.row_mut(k);
        row[features::ROOT_LIN_VEL] += local.x;
        row[features::ROOT_LIN_VEL + 1] += local.z;
        yaw += f.row(k)[features::ROOT_ANG_VEL];
    }
    for k in 0..f.frames {
        for j in 0..motion.num_joints() {
            let (q0, q1) = (before.rotations(k)[j], motion.rotations(k)[j]);
            if q0.dot(q1).abs() < 1.0 - 1e-7 {
                // The cleanup's change on top of the model's own (not quite orthonormal) 6D values.
                let at = features::ROTATIONS + 6 * j;
                let (d0, d1) = (features::rot_to_6d(q0), features::rot_to_6d(q1));
                for (i, v) in locked.row_mut(k)[at..at + 6].iter_mut().enumerate() {
                    *v += d1[i] - d0[i];
                }
            }
        }
    }
    Ok(Exported {
        features: locked,
        raw_skate: raw,
        skate: foot_skating_ratio(&motion),
        raw_quality,
        quality: motion_quality::measure(&motion),
    })
}

pub(super) fn argmax(p: &[f32]) -> usize {
    (0..p.len())
        .max_by(|&a, &b| p[a].total_cmp(&p[b]))
        .unwrap_or(0)
}
