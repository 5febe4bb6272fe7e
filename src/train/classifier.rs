//! The evaluators: a style classifier and a content classifier on normalized motion features. Their
//! class count is read from the weights: judges trained on dataset 2 alone know its 7 styles and 10
//! contents (the first labels of `io::dataset`), judges trained on both data sets know all of them.
//! A small temporal conv net with mean pooling, so it takes any length from 32 frames; its 128-d
//! penultimate layer is what FID is measured on. Trained on everything but the held-out takes
//! (they judge; they do not generate).

use super::batch::{Rng, Sampler, SamplerConfig};
use super::data_build::FeatureStore;
use super::runner::{self, RunOptions, RunSummary};
use crate::io::dataset::{Split, CONTENTS, STYLES};
use crate::motion::features::FEATURE_DIM;
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{conv1d, linear, Conv1d, Conv1dConfig, Linear, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const EMBED_DIM: usize = 128;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    Style,
    Content,
}

impl Target {
    /// Every label of this kind (what a newly trained judge learns).
    pub fn classes(self) -> usize {
        match self {
            Target::Style => STYLES.len(),
            Target::Content => CONTENTS.len(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Target::Style => "style",
            Target::Content => "content",
        }
    }
}

#[derive(Clone, Debug)]
pub struct Classifier {
    convs: Vec<Conv1d>,
    embed: Linear,
    out: Linear,
    pub target: Target,
    /// Labels `0..classes` of the target's list.
    pub classes: usize,
}

impl Classifier {
    pub fn new(target: Target, classes: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let c = |stride| Conv1dConfig {
            padding: 2,
            stride,
            ..Default::default()
        };
        let convs = vec![
            conv1d(FEATURE_DIM, 128, 5, c(1), vb.pp("conv0"))?,
            conv1d(128, 128, 5, c(2), vb.pp("conv1"))?,
            conv1d(128, 128, 5, c(2), vb.pp("conv2"))?,
        ];
        Ok(Classifier {
            convs,
            embed: linear(128, EMBED_DIM, vb.pp("embed"))?,
            out: linear(EMBED_DIM, classes, vb.pp("out"))?,
            target,
            classes,
        })
    }

    /// Penultimate features `(B, 128)` of normalized motion `(B, N, 134)`.
    pub fn embed(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.transpose(1, 2)?.contiguous()?;
        for c in &self.convs {
            h = c.forward(&h)?.gelu()?;
        }
        self.embed.forward(&h.mean(D::Minus1)?)?.gelu()
    }

    /// Class logits `(B, classes)`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.out.forward(&self.embed(x)?)
    }
}

/// Stack windows' normalized features into `(B, N, 134)`.
pub fn batch_tensor(x: &[&[f32]], frames: usize, dev: &Device) -> candle_core::Result<Tensor> {
    let flat: Vec<f32> = x.iter().flat_map(|w| w.iter().copied()).collect();
    Tensor::from_vec(flat, (x.len(), frames, FEATURE_DIM), dev)
}

/// The windows the evaluators learn from: 40–160 frames of single clips, held-out takes excluded.
fn judge_sampler(store: &FeatureStore) -> Sampler<'_> {
    let cfg = SamplerConfig {
        min_frames: 40,
        max_frames: 160,
        pair_prob: 0.0,
        blend_frames: 0,
        same_content_prob: 0.0,
    };
    Sampler::with_splits(
        store,
        cfg,
        &[Split::Train, Split::HeldOutPair, Split::WithheldStyle],
    )
}

/// Each window's label for `target` (single-clip windows: the first frame's).
fn window_labels(windows: &[super::batch::Window], target: Target) -> Vec<u32> {
    windows
        .iter()
        .map(|w| match target {
            Target::Style => w.style[0] as u32,
            Target::Content => w.content[0] as u32,
        })
        .collect()
}

pub struct Trained {
    pub varmap: VarMap,
    pub classifier: Classifier,
    pub summary: RunSummary,
}

/// Train one classifier on windows of 40–160 frames.
pub fn train(
    store: &FeatureStore,
    target: Target,
    batch: usize,
    o: &RunOptions,
) -> anyhow::Result<Trained> {
    let dev = Device::Cpu;
    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let classifier = Classifier::new(target, target.classes(), vb.pp(target.name()))?;
    let sampler = judge_sampler(store);
    anyhow::ensure!(
        !sampler.clips.is_empty(),
        "no clips to train the {} classifier on",
        target.name()
    );
    let vars = varmap.all_vars();
    let clf = classifier.clone();
    let summary = runner::run(
        &format!("{} classifier", target.name()),
        o,
        &mut varmap,
        vars,
        |rng: &mut Rng, _| {
            let windows = sampler.batch(batch, rng);
            let frames = windows[0].frames;
            let xs: Vec<&[f32]> = windows.iter().map(|w| w.x.as_slice()).collect();
            let x = batch_tensor(&xs, frames, &dev)?;
            let labels = window_labels(&windows, target);
            let y = Tensor::from_vec(labels, batch, &dev)?;
            Ok(candle_nn::loss::cross_entropy(&clf.forward(&x)?, &y)?)
        },
    )?;
    Ok(Trained {
        varmap,
        classifier,
        summary,
    })
}

/// Load a classifier saved with `VarMap::save` under the prefix `style.` or `content.`.
pub fn load(path: &Path, target: Target) -> anyhow::Result<Classifier> {
    let dev = Device::Cpu;
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: corrupt: {e}", path.display()))?;
    let out = format!("{}.out.weight", target.name());
    let classes = st
        .tensor(&out)
        .map_err(|_| anyhow::anyhow!("{}: no tensor {out}", path.display()))?
        .shape()[0];
    anyhow::ensure!(
        (1..=target.classes()).contains(&classes),
        "{}: {out} has {classes} classes; the {} labels number {}",
        path.display(),
        target.name(),
        target.classes()
    );
    drop(st);
    // The bytes already read serve the weights too: one read of the file.
    let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, &dev)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Classifier::new(target, classes, vb.pp(target.name()))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// `(label, prediction)` of every whole clip of the given split (each clip classified as one
/// sequence; clips shorter than 32 frames are skipped).
pub fn clip_predictions(
    store: &FeatureStore,
    clf: &Classifier,
    split: Split,
) -> anyhow::Result<Vec<(usize, usize)>> {
    let dev = Device::Cpu;
    let mut out = Vec::new();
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
        let t = Tensor::from_vec(x, (1, e.frames, FEATURE_DIM), &dev)?;
        let pred = clf.forward(&t)?.argmax(D::Minus1)?.to_vec1::<u32>()?[0] as usize;
        let label = match clf.target {
            Target::Style => e.style,
            Target::Content => e.content,
        };
        out.push((label, pred));
    }
    Ok(out)
}

/// Top-1 accuracy on whole clips of the given split.
pub fn clip_accuracy(store: &FeatureStore, clf: &Classifier, split: Split) -> anyhow::Result<f32> {
    let p = clip_predictions(store, clf, split)?;
    let hits = p.iter().filter(|(l, q)| l == q).count();
    Ok(hits as f32 / p.len().max(1) as f32)
}

/// Random windows of a fixed seed, for tests: loss of the current weights on `count` batches.
pub fn eval_loss(
    store: &FeatureStore,
    clf: &Classifier,
    batch: usize,
    seed: u64,
) -> anyhow::Result<f32> {
    let dev = Device::Cpu;
    let sampler = judge_sampler(store);
    let mut rng = Rng(seed);
    let mut total = 0.0;
    for _ in 0..4 {
        let windows = sampler.batch(batch, &mut rng);
        let xs: Vec<&[f32]> = windows.iter().map(|w| w.x.as_slice()).collect();
        let x = batch_tensor(&xs, windows[0].frames, &dev)?;
        let labels = window_labels(&windows, clf.target);
        let y = Tensor::from_vec(labels, batch, &dev)?;
        total += candle_nn::loss::cross_entropy(&clf.forward(&x)?, &y)?.to_scalar::<f32>()?;
    }
    Ok(total / 4.0)
}
