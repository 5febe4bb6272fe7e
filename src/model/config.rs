//! Sizes of every network and the diffusion schedule. Saved as `config.json` beside the weights so a
//! model directory is self-describing; loading checks the weights against it tensor by tensor.

use crate::motion::features::FEATURE_DIM;
use serde::{Deserialize, Serialize};

/// Text embedding width (all-MiniLM-L6-v2, mean-pooled).
pub const TEXT_DIM: usize = 384;
/// Frames per latent token: the VAE's two stride-2 stages. The one home of the number; a config
/// that says otherwise is refused (`ModelConfig::validate`).
pub const FRAMES_PER_TOKEN: usize = 4;
/// Number of style-code slots: five body parts and the root (see `style::StyleSlot`).
pub const STYLE_SLOTS: usize = 6;

/// Everything needed to build the networks. Field defaults = [`ModelConfig::default_cpu`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Per-frame feature width; must equal `motion::features::FEATURE_DIM` (134).
    pub feature_dim: usize,
    /// Frames per latent token (the VAE's two stride-2 stages give 4).
    pub frames_per_token: usize,
    /// Width of the per-token text embedding.
    pub text_dim: usize,
    pub vae: VaeConfig,
    pub style: StyleConfig,
    pub denoiser: DenoiserConfig,
    pub diffusion: DiffusionConfig,
}

/// Motion VAE: [block → stride-2 conv] × 2 down, [×2 up → block] × 2 up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VaeConfig {
    pub width: usize,
    /// Latent channels per token.
    pub latent_dim: usize,
    pub heads: usize,
    /// Attention half-window at each stage's own rate (frames, then half-tokens…).
    pub window: usize,
    /// Width of the relative position vectors p_{j−i}.
    pub pos_dim: usize,
    pub mlp_ratio: usize,
    /// How the decoder doubles its rate. Absent in configs written before the choice existed, which
    /// were all sub-pixel.
    #[serde(default)]
    pub upsample: Upsample,
}

/// The decoder's ×2 up-sampling.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Upsample {
    /// Each input position emits two outputs through two different weight sets (kernel 3). Even and
    /// odd frames come from different weights, so a briefly trained decoder alternates frame to frame
    /// (jitter at 15 Hz).
    #[default]
    SubPixel,
    /// Linear interpolation to the doubled rate, then one kernel-3 convolution at that rate: every
    /// output frame is made by the same weights, so no period-2 pattern is built in.
    Linear,
}

/// Per-part style VAE and the style decoder used to train it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StyleConfig {
    /// Width of each part's token (also the per-part code width: 6 × 64 = 384).
    pub part_width: usize,
    pub layers: usize,
    pub heads: usize,
    /// Temporal attention half-window (frames).
    pub window: usize,
    pub pos_dim: usize,
    pub mlp_ratio: usize,
    pub decoder_width: usize,
    pub decoder_layers: usize,
}

/// Latent denoiser (predicts the clean latent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DenoiserConfig {
    pub width: usize,
    pub layers: usize,
    pub heads: usize,
    /// K: attention half-window in tokens; the receptive field is `layers × window` tokens.
    pub window: usize,
    pub pos_dim: usize,
    pub mlp_ratio: usize,
    /// Length scale of the global position signal in tokens: 1 at either end, raised-cosine to 0 at
    /// this distance from the nearest end (see [`super::attention::gpe`]).
    pub gpe_length: f32,
}

/// Noise schedule of the forward process.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Schedule {
    /// Nichol & Dhariwal's cosine schedule: ᾱ(t) = f(t)/f(0), f(t) = cos²((t/T + s)/(1 + s)·π/2),
    /// β clipped at 0.999. ᾱ at the last step is ≈ 0, so sampling from pure noise matches training.
    Cosine { s: f64 },
    /// Stable Diffusion / MLD "scaled linear": √β linear from √beta_start to √beta_end.
    ScaledLinear { beta_start: f64, beta_end: f64 },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiffusionConfig {
    pub train_steps: usize,
    pub schedule: Schedule,
}

impl ModelConfig {
    /// DESIGN.md's starting sizes, picked to train on 2 CPU cores.
    pub fn default_cpu() -> Self {
        ModelConfig {
            feature_dim: FEATURE_DIM,
            frames_per_token: FRAMES_PER_TOKEN,
            text_dim: TEXT_DIM,
            vae: VaeConfig {
                width: 128,
                latent_dim: 32,
                heads: 4,
                window: 8,
                pos_dim: 32,
                mlp_ratio: 4,
                upsample: Upsample::Linear,
            },
            style: StyleConfig {
                part_width: 64,
                layers: 4,
                heads: 4,
                window: 8,
                pos_dim: 16,
                mlp_ratio: 2,
                decoder_width: 128,
                decoder_layers: 2,
            },
            denoiser: DenoiserConfig {
                width: 256,
                layers: 4,
                heads: 4,
                window: 8,
                pos_dim: 64,
                mlp_ratio: 4,
                gpe_length: 8.0,
            },
            diffusion: DiffusionConfig {
                train_steps: 1000,
                schedule: Schedule::Cosine { s: 0.008 },
            },
        }
    }

    /// Very small networks for fast tests (same structure, feature and text widths unchanged).
    pub fn tiny() -> Self {
        ModelConfig {
            feature_dim: FEATURE_DIM,
            frames_per_token: FRAMES_PER_TOKEN,
            text_dim: TEXT_DIM,
            vae: VaeConfig {
                width: 16,
                latent_dim: 4,
                heads: 2,
                window: 2,
                pos_dim: 4,
                mlp_ratio: 2,
                upsample: Upsample::Linear,
            },
            style: StyleConfig {
                part_width: 8,
                layers: 2,
                heads: 2,
                window: 2,
                pos_dim: 4,
                mlp_ratio: 2,
                decoder_width: 16,
                decoder_layers: 1,
            },
            denoiser: DenoiserConfig {
                width: 16,
                layers: 2,
                heads: 2,
                window: 2,
                pos_dim: 4,
                mlp_ratio: 2,
                gpe_length: 3.0,
            },
            diffusion: DiffusionConfig {
                train_steps: 1000,
                schedule: Schedule::Cosine { s: 0.008 },
            },
        }
    }

    /// Width of the whole style code (6 slots × part width; 384 by default).
    pub fn style_dim(&self) -> usize {
        STYLE_SLOTS * self.style.part_width
    }

    pub fn latent_dim(&self) -> usize {
        self.vae.latent_dim
    }

    /// Denoiser receptive field in tokens, i.e. the halo chunked inference needs on each side.
    pub fn denoiser_halo(&self) -> usize {
        self.denoiser.layers * self.denoiser.window
    }

    /// Structural checks that would otherwise surface as obscure shape errors.
    pub fn validate(&self) -> Result<(), String> {
        let mut errs = Vec::new();
        if self.feature_dim != FEATURE_DIM {
            errs.push(format!(
                "feature_dim is {} but this build's feature vector has {FEATURE_DIM} values",
                self.feature_dim
            ));
        }
        if self.frames_per_token != FRAMES_PER_TOKEN {
            errs.push(format!(
                "frames_per_token is {}; the VAE has two stride-2 stages, so it must be \
                 {FRAMES_PER_TOKEN}",
                self.frames_per_token
            ));
        }
        for (name, w, h) in [
            ("vae", self.vae.width, self.vae.heads),
            ("style", self.style.part_width, self.style.heads),
            ("denoiser", self.denoiser.width, self.denoiser.heads),
        ] {
            if h == 0 || w % h != 0 {
                errs.push(format!("{name}: width {w} is not divisible by {h} heads"));
            }
        }
        if self.diffusion.train_steps < 2 {
            errs.push("diffusion.train_steps must be at least 2".into());
        }
        if self.denoiser.gpe_length.is_nan() || self.denoiser.gpe_length <= 0.0 {
            errs.push("denoiser.gpe_length must be positive".into());
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs.join("; "))
        }
    }
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self::default_cpu()
    }
}
