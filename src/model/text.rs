//! The frozen text encoder (DESIGN.md "Networks"): all-MiniLM-L6-v2 through candle-transformers' BERT
//! and the `tokenizers` crate, mean-pooled over the attention mask and L2-normalized, 384-d — the same
//! recipe as sentence-transformers' `Pooling(mean) + Normalize`, so embeddings match the reference model.
//!
//! The weights ship in `assets/text_encoder/` as f16 (half the size) and are cast to f32 on load: the
//! forward pass runs in f32, so the only loss is the rounding of the weights (cosine to the f32
//! original 0.999999, see the folder's README). Nothing is downloaded at run time.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::bert::{BertModel, Config};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tokenizers::{PaddingParams, PaddingStrategy, Tokenizer, TruncationParams};

pub use super::config::TEXT_DIM;

/// One L2-normalized sentence embedding.
pub type TextEmbedding = [f32; TEXT_DIM];

/// Files of the text-encoder asset folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
pub const TOKENIZER_FILE: &str = "tokenizer.json";
pub const CONFIG_FILE: &str = "config.json";

#[derive(Debug, thiserror::Error)]
pub enum TextEncoderError {
    #[error("{path}: file missing (the text-encoder assets are made by scripts/convert_minilm.py; see assets/text_encoder/README.md)")]
    Missing { path: PathBuf },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("tokenizing {prompt:?}: {message}")]
    Tokenize { prompt: String, message: String },
    #[error("text encoder forward pass: {0}")]
    Forward(#[from] candle_core::Error),
}

fn invalid(path: &Path, message: impl std::fmt::Display) -> TextEncoderError {
    TextEncoderError::Invalid {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

fn read(path: &Path) -> Result<Vec<u8>, TextEncoderError> {
    std::fs::read(path).map_err(|source| match source.kind() {
        std::io::ErrorKind::NotFound => TextEncoderError::Missing {
            path: path.to_path_buf(),
        },
        _ => TextEncoderError::Io {
            path: path.to_path_buf(),
            source,
        },
    })
}

/// Least-recently-used cache of embeddings keyed by prompt: prompts repeat across the timeline and
/// across recompiles of the score, and one encode costs milliseconds, a lookup nanoseconds.
#[derive(Debug, Clone)]
struct EmbeddingCache {
    capacity: usize,
    clock: u64,
    entries: HashMap<String, (TextEmbedding, u64)>,
}

impl EmbeddingCache {
    fn new(capacity: usize) -> Self {
        Self {
            capacity,
            clock: 0,
            entries: HashMap::new(),
        }
    }

    fn get(&mut self, prompt: &str) -> Option<TextEmbedding> {
        self.clock += 1;
        let clock = self.clock;
        self.entries.get_mut(prompt).map(|e| {
            e.1 = clock;
            e.0
        })
    }

    fn insert(&mut self, prompt: String, embedding: TextEmbedding) {
        if self.capacity == 0 {
            return;
        }
        // Eviction scans the map; at a few hundred entries that is far below one encode.
        while self.entries.len() >= self.capacity && !self.entries.contains_key(&prompt) {
            let oldest = self
                .entries
                .iter()
                .min_by_key(|(_, e)| e.1)
                .map(|(k, _)| k.clone());
            match oldest {
                Some(k) => self.entries.remove(&k),
                None => break,
            };
        }
        self.clock += 1;
        self.entries.insert(prompt, (embedding, self.clock));
    }
}

/// all-MiniLM-L6-v2 sentence encoder with a prompt cache.
pub struct TextEncoder {
    model: BertModel,
    tokenizer: Tokenizer,
    device: Device,
    cache: EmbeddingCache,
}

impl std::fmt::Debug for TextEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TextEncoder")
            .field("device", &self.device)
            .field("cached", &self.cache.entries.len())
            .finish_non_exhaustive()
    }
}

impl TextEncoder {
    /// Longest input in word pieces; longer prompts are cut (the model was trained at 128, its
    /// sentence-transformers config allows 256). A timeline prompt is a sentence, far below either.
    pub const MAX_TOKENS: usize = 256;
    /// Default number of cached prompts.
    pub const CACHE_CAPACITY: usize = 1024;

    /// The shipped text encoder: `text_encoder/` in [`super::assets_dir`].
    pub fn default_dir() -> PathBuf {
        super::assets_dir().join("text_encoder")
    }

    /// Load from a folder holding `model.safetensors` (f16 or f32), `tokenizer.json` and `config.json`,
    /// on the CPU.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, TextEncoderError> {
        Self::load_on(dir, &Device::Cpu)
    }

    /// Load onto `device`. Weights of any float dtype are cast to f32, the dtype the pass runs in.
    pub fn load_on(dir: impl AsRef<Path>, device: &Device) -> Result<Self, TextEncoderError> {
        let dir = dir.as_ref();
        let config_path = dir.join(CONFIG_FILE);
        let tokenizer_path = dir.join(TOKENIZER_FILE);
        let weights_path = dir.join(WEIGHTS_FILE);

        let config: Config = serde_json::from_slice(&read(&config_path)?)
            .map_err(|e| invalid(&config_path, format!("not a BERT config: {e}")))?;
        if config.hidden_size != TEXT_DIM {
            return Err(invalid(
                &config_path,
                format!(
                    "hidden_size is {}, the text encoder must be {TEXT_DIM}-d",
                    config.hidden_size
                ),
            ));
        }

        let mut tokenizer = Tokenizer::from_bytes(read(&tokenizer_path)?)
            .map_err(|e| invalid(&tokenizer_path, format!("not a tokenizer: {e}")))?;
        // The shipped tokenizer pads every input to 128; pad a batch only to its longest member
        // instead (the mask keeps the padding out of the mean), which makes a short prompt ~10× cheaper.
        let pad = tokenizer.get_padding().cloned().unwrap_or_default();
        tokenizer.with_padding(Some(PaddingParams {
            strategy: PaddingStrategy::BatchLongest,
            ..pad
        }));
        tokenizer
            .with_truncation(Some(TruncationParams {
                max_length: Self::MAX_TOKENS.min(config.max_position_embeddings),
                ..Default::default()
            }))
            .map_err(|e| invalid(&tokenizer_path, e))?;

        let bytes = read(&weights_path)?;
        let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, device)
            .map_err(|e| invalid(&weights_path, format!("not a safetensors file: {e}")))?;
        let model = BertModel::load(vb, &config)
            .map_err(|e| invalid(&weights_path, format!("not MiniLM/BERT weights: {e}")))?;

        Ok(Self {
            model,
            tokenizer,
            device: device.clone(),
            cache: EmbeddingCache::new(Self::CACHE_CAPACITY),
        })
    }

    /// Embeddings of `prompts`, in order, through the cache; the prompts not cached yet are encoded
    /// together in one batch.
    pub fn encode(&mut self, prompts: &[&str]) -> Result<Vec<TextEmbedding>, TextEncoderError> {
        let mut out: Vec<Option<TextEmbedding>> =
            prompts.iter().map(|p| self.cache.get(p)).collect();
        let mut missing: Vec<&str> = Vec::new();
        for (p, e) in prompts.iter().zip(&out) {
            if e.is_none() && !missing.contains(p) {
                missing.push(p);
            }
        }
        if !missing.is_empty() {
            let fresh: HashMap<&str, TextEmbedding> = missing
                .iter()
                .copied()
                .zip(self.encode_uncached(&missing)?)
                .collect();
            for (p, slot) in prompts.iter().zip(out.iter_mut()) {
                if slot.is_none() {
                    *slot = fresh.get(p).copied();
                }
            }
            for (p, e) in fresh {
                self.cache.insert(p.to_string(), e);
            }
        }
        Ok(out.into_iter().flatten().collect())
    }

    /// Embeddings of `prompts` as one padded batch, bypassing the cache.
    pub fn encode_uncached(
        &self,
        prompts: &[&str],
    ) -> Result<Vec<TextEmbedding>, TextEncoderError> {
        if prompts.is_empty() {
            return Ok(Vec::new());
        }
        let encodings = self
            .tokenizer
            .encode_batch(prompts.to_vec(), true)
            .map_err(|e| TextEncoderError::Tokenize {
                prompt: prompts.join(" | "),
                message: e.to_string(),
            })?;
        let batch = encodings.len();
        let len = encodings[0].len();
        let mut ids = Vec::with_capacity(batch * len);
        let mut mask = Vec::with_capacity(batch * len);
        for enc in &encodings {
            ids.extend_from_slice(enc.get_ids());
            mask.extend_from_slice(enc.get_attention_mask());
        }
        let ids = Tensor::from_vec(ids, (batch, len), &self.device)?;
        let mask = Tensor::from_vec(mask, (batch, len), &self.device)?;
        let type_ids = ids.zeros_like()?;
        let hidden = self.model.forward(&ids, &type_ids, Some(&mask))?; // (B, T, 384)

        // Mean over the real word pieces only, then unit length (eps as in torch's F.normalize).
        let maskf = mask.to_dtype(DType::F32)?.unsqueeze(2)?; // (B, T, 1)
        let summed = hidden.broadcast_mul(&maskf)?.sum(1)?; // (B, 384)
        let count = maskf.sum(1)?.clamp(1e-9f32, f32::MAX)?; // (B, 1)
        let mean = summed.broadcast_div(&count)?;
        let norm = mean
            .sqr()?
            .sum_keepdim(1)?
            .sqrt()?
            .clamp(1e-12f32, f32::MAX)?;
        let unit = mean.broadcast_div(&norm)?;

        let rows = unit.to_vec2::<f32>()?;
        Ok(rows
            .into_iter()
            .map(|r| {
                let mut e = [0.0; TEXT_DIM];
                e.copy_from_slice(&r);
                e
            })
            .collect())
    }

    /// Number of prompts in the cache.
    pub fn cached(&self) -> usize {
        self.cache.entries.len()
    }

    /// Change how many prompts are kept (0 disables the cache).
    pub fn set_cache_capacity(&mut self, capacity: usize) {
        let entries = std::mem::take(&mut self.cache.entries);
        self.cache = EmbeddingCache::new(capacity);
        let mut sorted: Vec<_> = entries.into_iter().collect();
        sorted.sort_by_key(|(_, e)| e.1);
        for (k, (e, _)) in sorted.into_iter().rev().take(capacity).rev() {
            self.cache.insert(k, e);
        }
    }

    pub fn device(&self) -> &Device {
        &self.device
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lru_evicts_least_recently_used() {
        let mut c = EmbeddingCache::new(2);
        c.insert("a".into(), [1.0; TEXT_DIM]);
        c.insert("b".into(), [2.0; TEXT_DIM]);
        assert!(c.get("a").is_some()); // b is now the oldest
        c.insert("c".into(), [3.0; TEXT_DIM]);
        assert!(c.get("b").is_none());
        assert!(c.get("a").is_some() && c.get("c").is_some());
        assert_eq!(c.entries.len(), 2);
    }
}
