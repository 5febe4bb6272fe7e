//! `flexmogen data build`: the training set on disk. Features of every clip and of its mirror image
//! (left/right content labels swapped), normalization statistics from the training split only, the
//! splits, and the captions. Layout of the output folder:
//!
//! - `features.safetensors`: `features` [frames, 134] f32, every clip back to back; `mean`, `std` [134]
//!   (of dataset 2's training split when it is there).
//! - `index.json`: one entry per clip (name, labels, split, mirrored, first row, frames).
//! - `captions.json`: the paraphrases of each content label.

use super::captions;
use crate::io::dataset::{self, ClipInfo, Split, CONTENTS, STYLES};
use crate::motion::features::{self, FEATURE_DIM};
use crate::motion::mirror::{mirror, MirrorTable};
use anyhow::Context;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Standard deviations below this are raised to it, so nearly constant channels are not blown up.
pub const STD_FLOOR: f32 = 1e-2;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IndexEntry {
    pub name: String,
    /// Which Bandai Namco data set (1 or 2); indexes built before dataset 1 joined lack it.
    #[serde(default = "two")]
    pub dataset: u8,
    pub content: usize,
    pub style: usize,
    pub take: u32,
    pub split: Split,
    pub mirrored: bool,
    /// First row in the feature matrix.
    pub start: usize,
    pub frames: usize,
}

fn two() -> u8 {
    2
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Index {
    pub version: u32,
    pub feature_dim: usize,
    pub fps: f32,
    pub contents: Vec<String>,
    pub styles: Vec<String>,
    pub clips: Vec<IndexEntry>,
}

#[derive(Clone, Debug, Serialize)]
pub struct BuildReport {
    pub clips: usize,
    pub frames: usize,
    pub train_clips: usize,
    pub held_out_take_clips: usize,
    pub held_out_pair_clips: usize,
    pub withheld_style_clips: usize,
    pub seconds: f64,
    pub out: PathBuf,
}

/// Per-channel mean and standard deviation over `rows` (row-major, FEATURE_DIM wide), in f64.
pub fn mean_std(rows: impl Iterator<Item = impl AsRef<[f32]>>) -> (Vec<f32>, Vec<f32>) {
    let mut n = 0f64;
    let mut s = vec![0f64; FEATURE_DIM];
    let mut s2 = vec![0f64; FEATURE_DIM];
    for r in rows {
        let r = r.as_ref();
        n += 1.0;
        for k in 0..FEATURE_DIM {
            let v = r[k] as f64;
            s[k] += v;
            s2[k] += v * v;
        }
    }
    let n = n.max(1.0);
    let mean: Vec<f32> = s.iter().map(|v| (v / n) as f32).collect();
    let std: Vec<f32> = s
        .iter()
        .zip(&s2)
        .map(|(a, b)| ((b / n - (a / n).powi(2)).max(0.0).sqrt() as f32).max(STD_FLOOR))
        .collect();
    (mean, std)
}

pub fn build(src: &Path, out: &Path) -> anyhow::Result<BuildReport> {
    build_withholding(src, out, &[])
}

/// [`build`] with the training clips of `withheld` styles (label names) moved to
/// [`Split::WithheldStyle`], so no generator stage trains on them. The normalization still counts them,
/// so both variants of the model and the judges read features the same way.
pub fn build_withholding(
    src: &Path,
    out: &Path,
    withheld: &[String],
) -> anyhow::Result<BuildReport> {
    for w in withheld {
        anyhow::ensure!(
            STYLES.contains(&w.as_str()),
            "--withhold-styles: unknown style '{w}' (one of {})",
            STYLES.join(", ")
        );
    }
    let start = std::time::Instant::now();
    let clips: Vec<ClipInfo> = dataset::list_clips(src)?;
    anyhow::ensure!(!clips.is_empty(), "{}: no clips", src.display());
    let table = MirrorTable::model();
    let encoded: Vec<(ClipInfo, features::Features, features::Features)> = clips
        .into_par_iter()
        .map(|c| -> anyhow::Result<_> {
            let m = dataset::load_clip(&c.path)?;
            let f = features::encode(&m).with_context(|| c.path.display().to_string())?;
            let fm = features::encode(&mirror(&m, &table))
                .with_context(|| c.path.display().to_string())?;
            Ok((c, f, fm))
        })
        .collect::<anyhow::Result<_>>()?;
    let mut data: Vec<f32> = Vec::new();
    let mut entries = Vec::new();
    for (c, f, fm) in &encoded {
        let name = c
            .path
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        for (mirrored, feats) in [(false, f), (true, fm)] {
            let content = if mirrored {
                dataset::mirrored_content(c.content)
            } else {
                c.content
            };
            // The mirror of a clip shares its take, so held-out takes stay held out; the held-out pairs
            // list has both mirror partners, so mirrors of held-out pairs stay held out too.
            let info = ClipInfo {
                path: c.path.clone(),
                dataset: c.dataset,
                content,
                style: c.style,
                take: c.take,
            };
            entries.push(IndexEntry {
                name: if mirrored {
                    format!("{name}_mirror")
                } else {
                    name.clone()
                },
                dataset: c.dataset,
                content,
                style: c.style,
                take: c.take,
                split: match info.split() {
                    Split::Train if withheld.iter().any(|w| w == STYLES[c.style]) => {
                        Split::WithheldStyle
                    }
                    s => s,
                },
                mirrored,
                start: data.len() / FEATURE_DIM,
                frames: feats.frames,
            });
            data.extend_from_slice(&feats.data);
        }
    }
    // Dataset 2's training clips set the normalization when present: the judges and the shipped
    // networks were fitted on it, and dataset 1 adds only 5 % of the frames.
    let has_ds2 = entries.iter().any(|e| e.dataset == 2);
    let train_rows = entries
        .iter()
        .filter(|e| {
            matches!(e.split, Split::Train | Split::WithheldStyle) && (e.dataset == 2 || !has_ds2)
        })
        .flat_map(|e| {
            (e.start..e.start + e.frames).map(|r| &data[r * FEATURE_DIM..(r + 1) * FEATURE_DIM])
        });
    let (mean, std) = mean_std(train_rows);
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    write_features(&out.join("features.safetensors"), &data, &mean, &std)?;
    let index = Index {
        version: 1,
        feature_dim: FEATURE_DIM,
        fps: 30.0,
        contents: CONTENTS.iter().map(|s| s.to_string()).collect(),
        styles: STYLES.iter().map(|s| s.to_string()).collect(),
        clips: entries,
    };
    crate::io::write_atomic(
        &out.join("index.json"),
        serde_json::to_string_pretty(&index)?.as_bytes(),
    )?;
    let caps: serde_json::Map<String, serde_json::Value> = CONTENTS
        .iter()
        .enumerate()
        .map(|(i, c)| (c.to_string(), serde_json::json!(captions::captions(i))))
        .collect();
    crate::io::write_atomic(
        &out.join("captions.json"),
        serde_json::to_string_pretty(&caps)?.as_bytes(),
    )?;
    let count = |s: Split| index.clips.iter().filter(|e| e.split == s).count();
    Ok(BuildReport {
        clips: index.clips.len(),
        frames: data.len() / FEATURE_DIM,
        train_clips: count(Split::Train),
        held_out_take_clips: count(Split::HeldOutTake),
        held_out_pair_clips: count(Split::HeldOutPair),
        withheld_style_clips: count(Split::WithheldStyle),
        seconds: start.elapsed().as_secs_f64(),
        out: out.to_path_buf(),
    })
}

fn write_features(path: &Path, data: &[f32], mean: &[f32], std: &[f32]) -> anyhow::Result<()> {
    use safetensors::tensor::TensorView;
    use safetensors::Dtype;
    let f32_bytes = |v: &[f32]| crate::io::f32s_to_le(v.iter().copied());
    let (d, m, s) = (f32_bytes(data), f32_bytes(mean), f32_bytes(std));
    let rows = data.len() / FEATURE_DIM;
    let views = vec![
        (
            "features",
            TensorView::new(Dtype::F32, vec![rows, FEATURE_DIM], &d)?,
        ),
        ("mean", TensorView::new(Dtype::F32, vec![FEATURE_DIM], &m)?),
        ("std", TensorView::new(Dtype::F32, vec![FEATURE_DIM], &s)?),
    ];
    let bytes = safetensors::serialize(views, None)?;
    crate::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// A built training set, loaded for training and evaluation.
pub struct FeatureStore {
    pub index: Index,
    pub features: Vec<f32>,
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl FeatureStore {
    pub fn open(dir: &Path) -> anyhow::Result<FeatureStore> {
        let ipath = dir.join("index.json");
        let index: Index = serde_json::from_slice(&std::fs::read(&ipath).with_context(|| {
            format!(
                "{}: cannot read (run `flexmogen data build`)",
                ipath.display()
            )
        })?)
        .with_context(|| format!("{}: not a valid index", ipath.display()))?;
        anyhow::ensure!(
            index.feature_dim == FEATURE_DIM,
            "{}: feature_dim {} is not {FEATURE_DIM}",
            ipath.display(),
            index.feature_dim
        );
        let fpath = dir.join("features.safetensors");
        let bytes =
            std::fs::read(&fpath).with_context(|| format!("{}: cannot read", fpath.display()))?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .with_context(|| format!("{}: corrupt", fpath.display()))?;
        let get = |name: &str, len: Option<usize>| -> anyhow::Result<Vec<f32>> {
            let t = st
                .tensor(name)
                .with_context(|| format!("{}: no tensor {name}", fpath.display()))?;
            anyhow::ensure!(
                t.dtype() == safetensors::Dtype::F32,
                "{}: {name} is not f32",
                fpath.display()
            );
            let v = crate::io::f32s_from_le(t.data());
            if let Some(len) = len {
                anyhow::ensure!(
                    v.len() == len,
                    "{}: {name} has {} values, expected {len}",
                    fpath.display(),
                    v.len()
                );
            }
            Ok(v)
        };
        let features = get("features", None)?;
        let rows = features.len() / FEATURE_DIM;
        for e in &index.clips {
            anyhow::ensure!(
                e.start + e.frames <= rows,
                "{}: clip {} runs past the feature matrix",
                ipath.display(),
                e.name
            );
        }
        Ok(FeatureStore {
            features,
            mean: get("mean", Some(FEATURE_DIM))?,
            std: get("std", Some(FEATURE_DIM))?,
            index,
        })
    }

    /// The raw (unnormalized) feature rows of one clip.
    pub fn clip(&self, i: usize) -> &[f32] {
        let e = &self.index.clips[i];
        &self.features[e.start * FEATURE_DIM..(e.start + e.frames) * FEATURE_DIM]
    }
}
