//! `flexmogen data check`: read and feature-encode every clip of the data set, decode it again and
//! measure how far the decoded joints land from the originals (root drift included), with timings.

use crate::io::dataset::{self, ClipInfo};
use crate::motion::features;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

#[derive(Clone, Debug, Serialize)]
pub struct ClipError {
    pub clip: String,
    pub frames: usize,
    pub mean_cm: f32,
    pub max_cm: f32,
}

#[derive(Clone, Debug, Serialize)]
pub struct DataCheckReport {
    pub clips: usize,
    pub frames: usize,
    pub bytes: u64,
    /// Reading and feature-encoding every clip (the part training pays for).
    pub read_encode_seconds: f64,
    pub threads: usize,
    pub worst_mean: ClipError,
    pub worst_max: ClipError,
    pub mean_of_means_cm: f32,
}

pub fn check(dir: &Path) -> anyhow::Result<DataCheckReport> {
    let clips: Vec<ClipInfo> = dataset::list_clips(dir)?;
    anyhow::ensure!(!clips.is_empty(), "{}: no clips", dir.display());
    let start = Instant::now();
    let encoded: Vec<_> = clips
        .par_iter()
        .map(|c| -> anyhow::Result<_> {
            let m = dataset::load_clip(&c.path)?;
            let f =
                features::encode(&m).map_err(|e| anyhow::anyhow!("{}: {e}", c.path.display()))?;
            Ok((m, f))
        })
        .collect::<anyhow::Result<_>>()?;
    let read_encode_seconds = start.elapsed().as_secs_f64();
    let errors: Vec<ClipError> = clips
        .par_iter()
        .zip(encoded.par_iter())
        .map(|(c, (m, f))| {
            let back = features::decode(f, m.fps, features::root_start(m, 0))
                .expect("encoded features decode");
            let (a, b) = (m.world_positions(), back.world_positions());
            let errs: Vec<f32> = a.iter().zip(&b).map(|(x, y)| (*x - *y).length()).collect();
            ClipError {
                clip: c
                    .path
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned(),
                frames: m.num_frames(),
                mean_cm: errs.iter().sum::<f32>() / errs.len().max(1) as f32,
                max_cm: errs.iter().cloned().fold(0.0, f32::max),
            }
        })
        .collect();
    let bytes = clips
        .iter()
        .filter_map(|c| std::fs::metadata(&c.path).ok())
        .map(|m| m.len())
        .sum();
    let pick = |key: fn(&ClipError) -> f32| {
        errors
            .iter()
            .max_by(|a, b| key(a).total_cmp(&key(b)))
            .cloned()
            .expect("at least one clip")
    };
    Ok(DataCheckReport {
        clips: clips.len(),
        frames: errors.iter().map(|e| e.frames).sum(),
        bytes,
        read_encode_seconds,
        threads: rayon::current_num_threads(),
        worst_mean: pick(|e| e.mean_cm),
        worst_max: pick(|e| e.max_cm),
        mean_of_means_cm: errors.iter().map(|e| e.mean_cm).sum::<f32>() / errors.len() as f32,
    })
}
