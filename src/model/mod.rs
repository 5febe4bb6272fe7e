//! The networks and their files: motion VAE, per-part style encoder and decoder, denoiser with SAM,
//! sizes (`config.json`), weights (`model.safetensors`), the text encoder, and where the shipped assets
//! are. No sampling here (the inference floor above samples with these), and no training.

pub mod amx;
pub mod attention;
pub mod band_grad;
pub mod config;
pub mod denoiser;
pub mod dense;
pub mod isa;
pub mod kernels;
pub mod rng;
pub mod style;
pub mod text;
pub mod vae;
pub mod vocabulary;
pub mod weights;

pub use config::{ModelConfig, Schedule, FRAMES_PER_TOKEN, STYLE_SLOTS, TEXT_DIM};
pub use denoiser::{Denoiser, Prepared};
pub use rng::SeededRng;
pub use style::{StyleDecoder, StyleEncoder, StyleSlot};
pub use vae::MotionVae;
pub use weights::{WeightsError, WeightsSource};

use candle_core::Tensor;
use candle_nn::{Init, VarBuilder};
use std::path::{Path, PathBuf};

/// The shipped assets (`models/`, `styles/`, `text_encoder/`): `$FLEXMOGEN_ASSETS` when set and not
/// empty; else `assets/` beside the executable when it holds `styles/` (an installed build); else the
/// source tree's `assets/` this binary was built from.
pub fn assets_dir() -> PathBuf {
    assets_dir_from(
        std::env::var_os("FLEXMOGEN_ASSETS"),
        std::env::current_exe().ok().as_deref(),
    )
}

fn assets_dir_from(env: Option<std::ffi::OsString>, exe: Option<&Path>) -> PathBuf {
    if let Some(p) = env.filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    if let Some(dir) = exe
        .and_then(|e| e.parent().map(|d| d.join("assets")))
        .filter(|d| d.join("styles").is_dir())
    {
        return dir;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// Parameter names of the feature normalization (134 values each), stored with the weights.
pub const NORM_MEAN: &str = "norm.mean";
pub const NORM_STD: &str = "norm.std";

/// All networks of a model, built from one `VarBuilder` (so training can pass a `VarMap`'s).
#[derive(Clone, Debug)]
pub struct Networks {
    pub vae: MotionVae,
    pub style_encoder: StyleEncoder,
    pub style_decoder: StyleDecoder,
    pub denoiser: Denoiser,
    /// Feature normalization mean and std, `(134,)` each.
    pub norm_mean: Tensor,
    pub norm_std: Tensor,
}

impl Networks {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            vae: MotionVae::new(cfg, vb.pp("vae"))?,
            style_encoder: StyleEncoder::new(cfg, vb.pp("style_encoder"))?,
            style_decoder: StyleDecoder::new(cfg, vb.pp("style_decoder"))?,
            denoiser: Denoiser::new(cfg, vb.pp("denoiser"))?,
            norm_mean: vb.get_with_hints(cfg.feature_dim, NORM_MEAN, Init::Const(0.0))?,
            norm_std: vb.get_with_hints(cfg.feature_dim, NORM_STD, Init::Const(1.0))?,
        })
    }

    /// Raw features `(B, F, 134)` → normalized.
    pub fn normalize(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.broadcast_sub(&self.norm_mean)?
            .broadcast_div(&self.norm_std)
    }

    pub fn denormalize(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.broadcast_mul(&self.norm_std)?
            .broadcast_add(&self.norm_mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assets_dir_env_override() {
        let default = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
        assert_eq!(
            assets_dir_from(Some("/opt/fm".into()), None),
            PathBuf::from("/opt/fm")
        );
        assert_eq!(assets_dir_from(Some("".into()), None), default);
        assert_eq!(assets_dir_from(None, None), default);
        assert_eq!(
            assets_dir_from(None, Some(Path::new("/nonexistent/bin/fm"))),
            default
        );
    }
}
