//! What one sampling run is given: the per-token conditions the timeline's Score compiles to, and
//! the sampler's options.

use super::{manner, DdimOptions, Guidance, InferenceError};
use crate::model::{ModelConfig, StyleSlot, STYLE_SLOTS};
use std::ops::Range;

/// Per-latent-token conditions for one sequence (what the timeline's Score compiles to).
#[derive(Clone, Debug, PartialEq)]
pub struct Conditions {
    pub tokens: usize,
    pub text_dim: usize,
    pub style_dim: usize,
    /// `tokens × text_dim`, row-major.
    pub text: Vec<f32>,
    pub has_text: Vec<bool>,
    /// `tokens × style_dim`, row-major, slots in [`StyleSlot`] order.
    pub style: Vec<f32>,
    pub has_style: Vec<bool>,
    /// Posture statistics of the references, for the training-free manner term
    /// ([`manner`]; used when [`SampleOptions::manner_weight`] is not 0).
    pub manner: manner::MannerTargets,
}

impl Conditions {
    /// No text and no style on any token.
    pub fn empty(tokens: usize, text_dim: usize, style_dim: usize) -> Self {
        Conditions {
            tokens,
            text_dim,
            style_dim,
            text: vec![0.0; tokens * text_dim],
            has_text: vec![false; tokens],
            style: vec![0.0; tokens * style_dim],
            has_style: vec![false; tokens],
            manner: manner::MannerTargets::new(tokens),
        }
    }

    /// Sets the text embedding of `tokens` (clipped to the sequence).
    pub fn set_text(&mut self, tokens: Range<usize>, embedding: &[f32]) {
        assert_eq!(embedding.len(), self.text_dim, "text embedding width");
        for t in tokens.start..tokens.end.min(self.tokens) {
            self.text[t * self.text_dim..(t + 1) * self.text_dim].copy_from_slice(embedding);
            self.has_text[t] = true;
        }
    }

    /// Sets the whole style code of `tokens`.
    pub fn set_style(&mut self, tokens: Range<usize>, code: &[f32]) {
        assert_eq!(code.len(), self.style_dim, "style code width");
        for t in tokens.start..tokens.end.min(self.tokens) {
            self.style[t * self.style_dim..(t + 1) * self.style_dim].copy_from_slice(code);
            self.has_style[t] = true;
        }
    }

    /// Copies the given slots of a full style `code` into `tokens` (body-part mixing).
    pub fn set_style_slots(&mut self, tokens: Range<usize>, slots: &[StyleSlot], code: &[f32]) {
        assert_eq!(code.len(), self.style_dim, "style code width");
        let w = self.style_dim / STYLE_SLOTS;
        for t in tokens.start..tokens.end.min(self.tokens) {
            for s in slots {
                let r = s.index() * w..(s.index() + 1) * w;
                let o = t * self.style_dim;
                self.style[o + r.start..o + r.end].copy_from_slice(&code[r]);
            }
            self.has_style[t] = true;
        }
    }

    pub(super) fn check(&self, cfg: &ModelConfig) -> Result<(), InferenceError> {
        let bad = |m: String| Err(InferenceError::BadInput(m));
        if self.tokens == 0 {
            return bad("the sequence has no tokens".into());
        }
        if self.text_dim != cfg.text_dim || self.style_dim != cfg.style_dim() {
            return bad(format!(
                "conditions are {}-d text / {}-d style, the model wants {} / {}",
                self.text_dim,
                self.style_dim,
                cfg.text_dim,
                cfg.style_dim()
            ));
        }
        if self.text.len() != self.tokens * self.text_dim
            || self.style.len() != self.tokens * self.style_dim
            || self.has_text.len() != self.tokens
            || self.has_style.len() != self.tokens
        {
            return bad("condition arrays do not match the token count".into());
        }
        if self.text.iter().chain(&self.style).any(|v| !v.is_finite())
            || !self
                .manner
                .targets
                .iter()
                .all(manner::MannerStats::is_finite)
        {
            return bad("conditions contain a non-finite value".into());
        }
        if self.manner.tokens() != self.tokens {
            return bad("manner targets do not match the token count".into());
        }
        Ok(())
    }
}

/// Sampling settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampleOptions {
    pub ddim: DdimOptions,
    pub guidance: Guidance,
    /// Denoiser chunk core in tokens (`None` = always one pass). Halo = layers × K each side.
    pub chunk_tokens: Option<usize>,
    /// VAE decode chunk in tokens.
    pub decode_chunk_tokens: usize,
    /// Weight of the training-free manner term ([`manner`]): 0 = off, 1 = the predicted motion's
    /// posture statistics moved all the way to the reference's after every step.
    pub manner_weight: f32,
    /// Inpainting evaluates the denoiser only over the regenerated tokens and their halo (the
    /// result is the same up to float rounding); `false` runs every token (the reference path).
    pub inpaint_window: bool,
}

impl Default for SampleOptions {
    fn default() -> Self {
        SampleOptions {
            ddim: DdimOptions::default(),
            guidance: Guidance::default(),
            chunk_tokens: Some(1024),
            decode_chunk_tokens: 512,
            manner_weight: 0.0,
            inpaint_window: true,
        }
    }
}
