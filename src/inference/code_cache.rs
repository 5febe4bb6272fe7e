//! Encoded style references kept on disk (`$XDG_CACHE_HOME/flexmogen/references/`), shared by the
//! app and the command line: a reference read once is not read, retargeted and encoded again by
//! the next `flexmogen generate` or app start. An entry is keyed by the clip's path, size and
//! modification time and by the model's weights file, so a re-saved clip or other weights encode
//! afresh. Random weights (tests, a missing model) are never cached. Best effort: a cache that
//! cannot be read or written only costs the encode.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};

use super::manner::MannerStats;
use super::score::{StyleCode, STYLE_DIM};
use super::Model;
use crate::model::weights::WeightsSource;

/// Part of every key: bump it when reading, retargeting or encoding a reference changes, so codes
/// of an older build are not taken for this one's.
const ENCODE_VERSION: u32 = 1;

#[derive(serde::Serialize, serde::Deserialize)]
struct Entry {
    code: Vec<f32>,
    mean: Vec<Vec<f32>>,
    std: Vec<Vec<f32>>,
}

pub struct CodeCache {
    dir: PathBuf,
    model: String,
}

fn stamp(p: &Path) -> Option<String> {
    let m = std::fs::metadata(p).ok()?;
    let t = m
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?;
    Some(format!("{}:{}:{}", p.display(), m.len(), t.as_nanos()))
}

impl CodeCache {
    /// The cache for `model`'s trained weights; `None` for random weights, or with
    /// `FLEXMOGEN_NO_CODE_CACHE` set.
    pub fn for_model(model: &Model) -> Option<Self> {
        if std::env::var_os("FLEXMOGEN_NO_CODE_CACHE").is_some() {
            return None;
        }
        let WeightsSource::Files {
            dir,
            random_seed: None,
        } = &model.source
        else {
            return None;
        };
        let weights = std::fs::canonicalize(dir.join("model.safetensors")).ok()?;
        let env = |k: &str| {
            std::env::var_os(k)
                .filter(|v| !v.is_empty())
                .map(PathBuf::from)
        };
        let base = env("XDG_CACHE_HOME")
            .or_else(|| env("HOME").map(|h| h.join(".cache")))
            .unwrap_or_else(std::env::temp_dir);
        Some(CodeCache {
            dir: base.join("flexmogen").join("references"),
            model: stamp(&weights)?,
        })
    }

    /// A cache in `dir` for the weights identified by `model` (tests).
    pub fn at(dir: PathBuf, model: &str) -> Self {
        CodeCache {
            dir,
            model: model.to_string(),
        }
    }

    fn file(&self, clip: &Path) -> Option<PathBuf> {
        let clip = std::fs::canonicalize(clip).ok()?;
        let mut h = std::collections::hash_map::DefaultHasher::new();
        (ENCODE_VERSION, stamp(&clip)?, &self.model).hash(&mut h);
        Some(self.dir.join(format!("{:016x}.json", h.finish())))
    }

    pub fn get(&self, clip: &Path) -> Option<(StyleCode, MannerStats)> {
        let text = std::fs::read_to_string(self.file(clip)?).ok()?;
        let e: Entry = serde_json::from_str(&text).ok()?;
        let code: [f32; STYLE_DIM] = e.code.try_into().ok()?;
        let finite = |v: &[Vec<f32>]| v.iter().flatten().all(|x| x.is_finite());
        if !code.iter().all(|x| x.is_finite()) || !finite(&e.mean) || !finite(&e.std) {
            return None;
        }
        Some((
            StyleCode(code),
            MannerStats {
                mean: e.mean,
                std: e.std,
            },
        ))
    }

    pub fn put(&self, clip: &Path, code: &StyleCode, manner: &MannerStats) {
        let Some(file) = self.file(clip) else {
            return;
        };
        let e = Entry {
            code: code.0.to_vec(),
            mean: manner.mean.clone(),
            std: manner.std.clone(),
        };
        if std::fs::create_dir_all(&self.dir).is_ok() {
            let text = serde_json::to_string(&e).expect("entry serializes");
            let _ = crate::io::write_atomic(&file, text.as_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_entry_comes_back_and_a_resaved_clip_or_other_weights_miss() {
        let d = tempfile::tempdir().unwrap();
        let clip = d.path().join("ref.bvh");
        std::fs::write(&clip, "HIERARCHY").unwrap();
        let cache = CodeCache::at(d.path().join("cache"), "weights A");
        assert!(cache.get(&clip).is_none());
        let mut code = StyleCode::NULL;
        code.0[5] = 0.25;
        let manner = MannerStats {
            mean: vec![vec![1.0, 2.0]],
            std: vec![vec![0.5, 0.5]],
        };
        cache.put(&clip, &code, &manner);
        let (c, m) = cache.get(&clip).unwrap();
        assert_eq!(c.0, code.0);
        assert_eq!(m, manner);
        assert!(CodeCache::at(d.path().join("cache"), "weights B")
            .get(&clip)
            .is_none());
        std::thread::sleep(std::time::Duration::from_millis(20));
        std::fs::write(&clip, "HIERARCHY again").unwrap();
        assert!(cache.get(&clip).is_none(), "a re-saved clip encodes afresh");
    }
}
