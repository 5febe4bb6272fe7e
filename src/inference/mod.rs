//! Inference: sampling with the networks of [`crate::model`]: DDIM with classifier-free guidance,
//! chunked and sharded long-sequence evaluation, the Score compiler and the generation worker thread.
//! candle, CPU by default (`cuda` feature for GPU). No UI or timeline types; the app and CLI are built
//! on this API.
//!
//! # Using it
//!
//! ```no_run
//! use flexmogen::inference::{Conditions, Model, SampleOptions};
//! use flexmogen::model::ModelConfig;
//! # fn main() -> Result<(), flexmogen::inference::InferenceError> {
//! let model = Model::load_or_random("assets/model".as_ref(), &ModelConfig::default_cpu(), 0)?;
//! if model.is_random_init() { eprintln!("no trained weights: output is noise-shaped motion"); }
//! let frames = 200;
//! let mut cond = model.conditions(frames); // per latent token: nothing set = unconditional
//! let prompt = vec![0.0f32; 384];          // the text encoder's 384-d embedding
//! cond.set_text(0..cond.tokens, &prompt);
//! // style: model.encode_style(&reference_features)? → 384-d code, then cond.set_style(..)
//! // or per part: cond.set_style_slots(range, StyleSlot::for_part(part), &code)
//! let opts = SampleOptions::default(); // DEFAULT_STEPS (20), Guidance::RECOMMENDED, seed 0
//! let motion = model.generate(&cond, frames, &opts,
//!     &mut |s| { let _preview = model.decode_preview(s.x0); }, // x̂0 after each step
//!     &|| false)?;                                            // cancel check, every step
//! # let _ = motion; Ok(()) }
//! ```
//!
//! * Lengths: one latent token = 4 frames (30 fps); [`Model::tokens_for`] rounds up and the decoded
//!   motion is trimmed back to the requested frames.
//! * Conditions are per token ([`Conditions`]): a text embedding + "has text" flag, and a 384-d style
//!   code (6 slots × 64, [`StyleSlot`] order) + "has style" flag. A slot that has no style while others
//!   do should hold zeros (the style prior's mean); a token with no style at all has SAM switched off.
//! * Guidance: `G = G(∅,∅) + w_c (G(c,∅) − G(∅,∅)) + w_s (G(∅,s) − G(∅,∅))`, the passes in one batch.
//! * Determinism: all noise comes from [`SeededRng`]; the same seed gives bit-identical output.
//! * Long sequences run in chunks with a halo of `layers × K` tokens (exact); decoding likewise.
//!
//! # Design choices
//!
//! * Text enters the token stream (`h⁰ += W_c c̃`), so it drives the queries; style enters only as SAM
//!   key/value biases ([`denoiser`]).
//! * Null conditions: "no text" = a learned null embedding (zero-init) in place of the token's text;
//!   "no style" = the token's SAM biases are zero, i.e. exactly the text-to-motion backbone.
//! * GPE: 1 at both ends, raised cosine to exactly 0 at `gpe_length` = 8 tokens (≈ 1 s) from the
//!   nearest end ([`attention::gpe`]).
//! * Schedule: cosine (s = 0.008), 1000 training steps, DDIM with trailing timesteps, x̂0 prediction.

pub mod bench;
pub mod chunked;
pub mod code_cache;
pub mod conditions;
pub mod diffusion;
pub mod manner;
pub mod reference;
pub mod score;
pub mod settings;
pub mod sharded;
pub mod worker;

pub use chunked::{forward_chunked, prepare_rows, GuidedDenoiser, Row};
pub use conditions::{Conditions, SampleOptions};
pub use diffusion::{
    ddim_sample, ddim_sample_inpaint, ddim_timesteps, DdimOptions, Guidance, Inpaint,
    NoiseSchedule, StepPreview, X0Predictor,
};
pub use settings::{SamplerSettings, DEFAULT_STEPS, MAX_STEPS};

use crate::model::weights::{self, WeightsError, WeightsSource};
use crate::model::{vae, ModelConfig, Networks, NORM_MEAN, NORM_STD, STYLE_SLOTS};
use crate::motion::features::{Features, FEATURE_DIM};
use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use std::collections::HashMap;
use std::path::Path;

/// Threads a denoiser step spreads its work over: `FLEXMOGEN_THREADS`, else every core this process
/// may run on. See [`chunked::forward_chunked`] and [`crate::configure_inference_threads`].
pub fn compute_threads() -> usize {
    std::env::var("FLEXMOGEN_THREADS")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

#[derive(Debug, thiserror::Error)]
pub enum InferenceError {
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("tensor computation failed: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("invalid input: {0}")]
    BadInput(String),
    #[error("cancelled")]
    Cancelled,
}

/// The same parameters with every linear weight `(out, in)` stored transposed: `(in, out)` in row-major
/// order, seen as the `(out, in)` view linear layers expect. A linear layer multiplies by `weightᵀ`,
/// and gemm packs a transposed right-hand side one scalar at a time: that copy was 23 % of a sampling
/// step (perf, `generate` 200 frames × 100 steps, one thread). Values are unchanged; only sampling
/// networks get this (training builds its own from its `VarMap`).
fn row_major_linear_weights(
    tensors: &HashMap<String, Tensor>,
) -> candle_core::Result<HashMap<String, Tensor>> {
    tensors
        .iter()
        .map(|(k, v)| {
            let v = if k.ends_with(".weight") && v.rank() == 2 {
                v.t()?.contiguous()?.t()?
            } else {
                v.clone()
            };
            Ok((k.clone(), v))
        })
        .collect()
}

/// Largest absolute difference between two tensors of one shape (equality checks of the chunked,
/// sharded and fused paths against their references).
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> candle_core::Result<f32> {
    (a - b)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()
}

/// Shown when no trained weights were found: the output then only has the shape of motion.
pub const RANDOM_WEIGHTS: &str = "random weights: output is not trained motion";

/// Loads the model (or a seeded random one of [`ModelConfig::default_cpu`] when the folder is
/// missing) and the text encoder. The app and the CLI both load here, so both say the same thing about weights.
pub fn load_model(dir: &Path) -> Result<(Model, String), String> {
    let model = Model::load_or_random(dir, &ModelConfig::default_cpu(), 0)
        .map_err(|e| format!("cannot load the model from {}: {e}", dir.display()))?;
    let line = if model.is_random_init() {
        if dir.exists() {
            format!(
                "{RANDOM_WEIGHTS} ({} holds untrained weights)",
                dir.display()
            )
        } else {
            format!("{RANDOM_WEIGHTS} (no model at {})", dir.display())
        }
    } else {
        format!("model {}", dir.display())
    };
    Ok((model, line))
}

/// A loaded (or randomly initialized) model: config, networks, schedule and where the weights came from.
#[derive(Clone)]
pub struct Model {
    pub config: ModelConfig,
    pub nets: Networks,
    pub schedule: NoiseSchedule,
    pub source: WeightsSource,
    pub device: Device,
    tensors: HashMap<String, Tensor>,
    /// The denoiser's per-thread shards, kept across generations.
    shards: chunked::ShardCache,
    /// Which parts of a reference the manner term may pass to a prompt's action (`manner_gate.json`
    /// beside the weights; without it every part).
    pub manner_gate: Option<manner::MannerGate>,
    /// What the model was trained on (`vocabulary.json`), to name a prompt's action for the gate.
    pub vocabulary: Option<crate::model::vocabulary::Vocabulary>,
}

impl Model {
    /// Builds from a complete parameter map (names as in [`weights::expected_tensors`]).
    pub fn from_tensors(
        config: ModelConfig,
        tensors: HashMap<String, Tensor>,
        source: WeightsSource,
        device: &Device,
    ) -> Result<Self, InferenceError> {
        config.validate().map_err(InferenceError::BadInput)?;
        let vb = VarBuilder::from_tensors(
            row_major_linear_weights(&tensors)?,
            candle_core::DType::F32,
            device,
        );
        let mut nets = Networks::new(&config, vb)?;
        nets.denoiser
            .prepare_for_sampling(crate::model::amx::default_precision())?;
        Ok(Model {
            schedule: NoiseSchedule::new(&config.diffusion),
            config,
            nets,
            source,
            device: device.clone(),
            tensors,
            shards: Default::default(),
            manner_gate: None,
            vocabulary: None,
        })
    }

    /// Seeded random initialization (SAM gates zero). [`Self::is_random_init`] is then true.
    pub fn random(
        config: &ModelConfig,
        seed: u64,
        device: &Device,
    ) -> Result<Self, InferenceError> {
        let t = weights::random_tensors(config, seed, device)?;
        Self::from_tensors(config.clone(), t, WeightsSource::Random { seed }, device)
    }

    /// Loads `dir/config.json` + `dir/model.safetensors` (CPU), checking every tensor.
    pub fn load(dir: &Path) -> Result<Self, InferenceError> {
        Self::load_on(dir, None, &Device::Cpu)
    }

    /// Like [`Self::load`], optionally requiring the directory's config to equal `expect`.
    pub fn load_on(
        dir: &Path,
        expect: Option<&ModelConfig>,
        device: &Device,
    ) -> Result<Self, InferenceError> {
        let w = weights::load_dir(dir, expect, device)?;
        let mut m = Self::from_tensors(w.config, w.tensors, w.source, device)?;
        m.manner_gate = manner::MannerGate::load(dir).map_err(InferenceError::BadInput)?;
        m.vocabulary = crate::model::vocabulary::load(dir).map_err(InferenceError::BadInput)?;
        Ok(m)
    }

    /// Loads `dir` if it exists, else a seeded random model of `config` (check `is_random_init`).
    /// A directory that exists but is broken is an error, never silently replaced.
    pub fn load_or_random(
        dir: &Path,
        config: &ModelConfig,
        seed: u64,
    ) -> Result<Self, InferenceError> {
        if dir.exists() {
            Self::load(dir)
        } else {
            Self::random(config, seed, &Device::Cpu)
        }
    }

    /// Writes the model directory (`config.json`, `model.safetensors` with the normalization).
    pub fn save(&self, dir: &Path) -> Result<(), InferenceError> {
        let seed = match &self.source {
            WeightsSource::Random { seed } => Some(*seed),
            WeightsSource::Files { random_seed, .. } => *random_seed,
        };
        Ok(weights::save_dir(dir, &self.config, &self.tensors, seed)?)
    }

    /// The denoiser's linear-layer precision ([`crate::model::amx`]; f32 on CPUs without AMX).
    pub fn set_precision(&mut self, p: crate::model::amx::Precision) {
        self.nets.denoiser.set_precision(p);
        // Shards are copies of the layers, made at the old precision.
        self.shards = Default::default();
    }

    pub fn precision(&self) -> crate::model::amx::Precision {
        self.nets.denoiser.precision()
    }

    pub fn is_random_init(&self) -> bool {
        self.source.is_random_init()
    }

    /// The parameter map (e.g. to save after editing or to seed training).
    pub fn tensors(&self) -> &HashMap<String, Tensor> {
        &self.tensors
    }

    /// Sets the normalization statistics (134 values each; std must be positive).
    pub fn set_normalization(&mut self, mean: &[f32], std: &[f32]) -> Result<(), InferenceError> {
        if mean.len() != FEATURE_DIM || std.len() != FEATURE_DIM {
            return Err(InferenceError::BadInput(format!(
                "normalization needs {FEATURE_DIM} means and stds"
            )));
        }
        if std.iter().any(|s| s.is_nan() || *s <= 0.0) || mean.iter().any(|m| !m.is_finite()) {
            return Err(InferenceError::BadInput(
                "normalization std must be positive and mean finite".into(),
            ));
        }
        let m = Tensor::from_slice(mean, FEATURE_DIM, &self.device)?;
        let s = Tensor::from_slice(std, FEATURE_DIM, &self.device)?;
        self.tensors.insert(NORM_MEAN.into(), m.clone());
        self.tensors.insert(NORM_STD.into(), s.clone());
        self.nets.norm_mean = m;
        self.nets.norm_std = s;
        Ok(())
    }

    /// Latent tokens for `frames` frames (rounded up to whole tokens).
    pub fn tokens_for(&self, frames: usize) -> usize {
        frames.div_ceil(self.config.frames_per_token)
    }

    /// Empty conditions for a sequence of `frames` frames.
    pub fn conditions(&self, frames: usize) -> Conditions {
        Conditions::empty(
            self.tokens_for(frames),
            self.config.text_dim,
            self.config.style_dim(),
        )
    }

    fn features_tensor(&self, clip: &Features) -> Result<Tensor, InferenceError> {
        if clip.frames == 0 || clip.data.len() != clip.frames * FEATURE_DIM {
            return Err(InferenceError::BadInput(format!(
                "feature matrix has {} values for {} frames",
                clip.data.len(),
                clip.frames
            )));
        }
        let x = Tensor::from_slice(&clip.data, (1, clip.frames, FEATURE_DIM), &self.device)?;
        Ok(self.nets.normalize(&x)?)
    }

    /// Mean style code (384 values, [`StyleSlot`] order, the action erased) of a reference clip (raw
    /// features).
    pub fn encode_style(&self, clip: &Features) -> Result<Vec<f32>, InferenceError> {
        let mean = self.style_mean(clip)?;
        Ok(self
            .nets
            .style_encoder
            .erase(&mean)?
            .flatten_all()?
            .to_vec1()?)
    }

    /// Posture statistics of a reference clip (raw features) for the manner term.
    pub fn manner_of(&self, clip: &Features) -> Result<manner::MannerStats, InferenceError> {
        let x = self
            .features_tensor(clip)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(manner::MannerStats::of(&x, clip.frames))
    }

    /// The share of the manner term each slot of a reference with statistics `stats` takes under a
    /// prompt of `action` (`None`: no prompt, or one outside the model's actions): the model's
    /// [`manner::MannerGate`], or every slot whole without one.
    pub fn manner_weights(
        &self,
        action: Option<&str>,
        stats: &manner::MannerStats,
    ) -> [f32; STYLE_SLOTS] {
        match &self.manner_gate {
            Some(g) => g.weights(action, stats),
            None => [1.0; STYLE_SLOTS],
        }
    }

    /// The style encoder's mean code before the eraser (for the evaluation's probes).
    pub fn raw_style_code(&self, clip: &Features) -> Result<Vec<f32>, InferenceError> {
        Ok(self.style_mean(clip)?.flatten_all()?.to_vec1()?)
    }

    /// `(1, 384)` mean code of a clip, before the eraser.
    fn style_mean(&self, clip: &Features) -> Result<Tensor, InferenceError> {
        let x = self.features_tensor(clip)?;
        Ok(self.nets.style_encoder.encode(&x)?.0)
    }

    /// VAE mean latent `(1, ceil(F/4), C)` of a clip (the last frame repeated to a multiple of 4).
    pub fn encode_motion(&self, clip: &Features) -> Result<Tensor, InferenceError> {
        let (x, _) = vae::pad_frames(&self.features_tensor(clip)?)?;
        Ok(self.nets.vae.encode(&x)?.0)
    }

    /// Runs DDIM with CFG; returns the clean latent `(1, N, C)`. `on_step` sees x̂0 after every step,
    /// `cancel` is checked before every step.
    pub fn sample(
        &self,
        cond: &Conditions,
        opts: &SampleOptions,
        on_step: &mut dyn FnMut(&StepPreview),
        cancel: &dyn Fn() -> bool,
    ) -> Result<Tensor, InferenceError> {
        self.sample_inpaint(cond, opts, None, on_step, cancel)
    }

    /// [`Self::sample`] keeping the tokens `inpaint.keep` of a previous latent (sub-range
    /// regeneration, see [`ddim_sample_inpaint`]).
    pub fn sample_inpaint(
        &self,
        cond: &Conditions,
        opts: &SampleOptions,
        inpaint: Option<&Inpaint>,
        on_step: &mut dyn FnMut(&StepPreview),
        cancel: &dyn Fn() -> bool,
    ) -> Result<Tensor, InferenceError> {
        cond.check(&self.config)?;
        let mut g = GuidedDenoiser::new(
            &self.nets.denoiser,
            cond,
            opts.guidance,
            opts.chunk_tokens,
            &self.device,
        )?
        .with_shard_cache(self.shards.clone());
        if let Some(ip) = inpaint.filter(|_| opts.inpaint_window) {
            let first = ip.keep.iter().position(|&k| !k);
            let last = ip.keep.iter().rposition(|&k| !k);
            if let (Some(f), Some(l)) = (first, last) {
                g = g.with_active(f..l + 1, ip.latent.clone());
            }
        }
        let m = manner::MannerGuided {
            inner: &g,
            vae: &self.nets.vae,
            targets: &cond.manner,
            weight: opts.manner_weight,
            frames_per_token: self.config.frames_per_token,
        };
        ddim_sample_inpaint(
            &m,
            &self.schedule,
            &[1, cond.tokens, self.config.latent_dim()],
            &opts.ddim,
            inpaint,
            &self.device,
            on_step,
            cancel,
        )
    }

    /// Decodes a latent `(1, N, C)` to raw features, trimmed to `frames` (≤ 4N).
    pub fn decode(
        &self,
        latent: &Tensor,
        frames: usize,
        chunk: usize,
    ) -> Result<Features, InferenceError> {
        let y = self.nets.vae.decode_chunked(latent, chunk.max(1))?;
        let y = self.nets.denormalize(&y)?;
        let total = y.dim(1)?;
        let frames = frames.min(total);
        let data = y.narrow(1, 0, frames)?.flatten_all()?.to_vec1::<f32>()?;
        Ok(Features { data, frames })
    }

    /// Decodes a preview latent (all its frames).
    pub fn decode_preview(&self, latent: &Tensor) -> Result<Features, InferenceError> {
        let n = latent.dim(1)?;
        self.decode(latent, n * self.config.frames_per_token, 512)
    }

    /// [`Self::sample`] then [`Self::decode`]: `frames` frames of raw features.
    pub fn generate(
        &self,
        cond: &Conditions,
        frames: usize,
        opts: &SampleOptions,
        on_step: &mut dyn FnMut(&StepPreview),
        cancel: &dyn Fn() -> bool,
    ) -> Result<Features, InferenceError> {
        if cond.tokens != self.tokens_for(frames) {
            return Err(InferenceError::BadInput(format!(
                "{frames} frames need {} tokens of conditions, got {}",
                self.tokens_for(frames),
                cond.tokens
            )));
        }
        let z = self.sample(cond, opts, on_step, cancel)?;
        self.decode_guided(&z, frames, cond, opts)
    }

    /// [`Self::decode`] with the manner term's last projection ([`manner`]) at `opts.manner_weight`:
    /// what a finished generation returns (previews decode without it).
    pub fn decode_guided(
        &self,
        latent: &Tensor,
        frames: usize,
        cond: &Conditions,
        opts: &SampleOptions,
    ) -> Result<Features, InferenceError> {
        let mut f = self.decode(latent, frames, opts.decode_chunk_tokens)?;
        if opts.manner_weight != 0.0 && !cond.manner.is_empty() {
            let x = Tensor::from_slice(&f.data, (1, f.frames, FEATURE_DIM), &self.device)?;
            let mut y = self.nets.normalize(&x)?.flatten_all()?.to_vec1::<f32>()?;
            cond.manner.project(
                &mut y,
                f.frames,
                self.config.frames_per_token,
                opts.manner_weight,
            );
            let y = Tensor::from_vec(y, (1, f.frames, FEATURE_DIM), &self.device)?;
            let before = std::mem::replace(
                &mut f.data,
                self.nets.denormalize(&y)?.flatten_all()?.to_vec1()?,
            );
            ground_like(&mut f, &before)?;
        }
        Ok(f)
    }
}

/// Raises or lowers the hips of `f` so its feet reach as low as those of the features `before` did: a
/// new leg posture must not put the feet through the floor or in the air.
fn ground_like(f: &mut Features, before: &[f32]) -> Result<(), InferenceError> {
    use crate::motion::features::{self, HIP_POS};
    use crate::motion::foot_lock::lowest_foot;
    let fps = crate::motion::FPS as f32;
    let low = |data: &[f32]| -> Result<f32, InferenceError> {
        let g = Features {
            data: data.to_vec(),
            frames: f.frames,
        };
        let m = features::decode(&g, fps, Default::default())
            .map_err(|e| InferenceError::BadInput(format!("decoding the result: {e}")))?;
        Ok(lowest_foot(&m))
    };
    let lift = low(before)? - low(&f.data)?;
    if lift.is_finite() {
        for r in 0..f.frames {
            f.data[r * FEATURE_DIM + HIP_POS + 1] += lift;
        }
    }
    Ok(())
}
