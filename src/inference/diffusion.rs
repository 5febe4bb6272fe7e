//! Noise schedule, seeded Gaussian noise, classifier-free guidance and the DDIM sampler for a model
//! that predicts the clean latent x̂0 (paper §CFG, App. "Pseudo code").

use super::InferenceError;
use crate::model::config::{DiffusionConfig, Schedule};
use crate::model::SeededRng;
use candle_core::{Device, Result, Tensor};

/// ᾱ_t for the training steps t = 0 … T−1 (step t has had t+1 noising steps applied).
#[derive(Clone, Debug)]
pub struct NoiseSchedule {
    alpha_bar: Vec<f64>,
}

impl NoiseSchedule {
    pub fn new(cfg: &DiffusionConfig) -> Self {
        let t_max = cfg.train_steps;
        let betas: Vec<f64> = match cfg.schedule {
            Schedule::Cosine { s } => {
                let f = |t: f64| {
                    ((t / t_max as f64 + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2)
                        .cos()
                        .powi(2)
                };
                (0..t_max)
                    .map(|i| (1.0 - f(i as f64 + 1.0) / f(i as f64)).clamp(0.0, 0.999))
                    .collect()
            }
            Schedule::ScaledLinear {
                beta_start,
                beta_end,
            } => (0..t_max)
                .map(|i| {
                    let a = i as f64 / (t_max - 1) as f64;
                    (beta_start.sqrt() + a * (beta_end.sqrt() - beta_start.sqrt())).powi(2)
                })
                .collect(),
        };
        let mut acc = 1.0;
        let alpha_bar = betas
            .iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect();
        NoiseSchedule { alpha_bar }
    }

    pub fn train_steps(&self) -> usize {
        self.alpha_bar.len()
    }

    pub fn alpha_bar(&self, t: usize) -> f64 {
        self.alpha_bar[t]
    }

    /// Forward process: `z_t = √ᾱ_t z_0 + √(1−ᾱ_t) ε` (for training).
    pub fn q_sample(&self, z0: &Tensor, eps: &Tensor, t: usize) -> Result<Tensor> {
        let a = self.alpha_bar[t];
        (z0 * a.sqrt())? + (eps * (1.0 - a).sqrt())?
    }
}

/// The `steps` training steps DDIM visits, descending, evenly spaced and ending at the "trailing"
/// end (the first is always T−1, so sampling starts from ᾱ ≈ 0, i.e. pure noise).
pub fn ddim_timesteps(train_steps: usize, steps: usize) -> Vec<usize> {
    let steps = steps.clamp(1, train_steps);
    (0..steps)
        .map(|i| {
            let t = (train_steps as f64 * (1.0 - i as f64 / steps as f64)).round() as usize;
            t.saturating_sub(1)
        })
        .collect()
}

/// CFG weights: `G = G(∅,∅) + w_c (G(c,∅) − G(∅,∅)) + w_s (G(∅,s) − G(∅,∅))` (the paper's), or with
/// `style_given_text` the style direction taken with the prompt present, `w_s (G(c,s) − G(c,∅))`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Guidance {
    pub w_content: f32,
    pub w_style: f32,
    /// Take the style term as `G(c,s) − G(c,∅)` where the sequence has a prompt and w_c ≠ 0 (else
    /// there is no G(c,∅) pass and the paper's term is used). The same three passes; the style row
    /// then keeps the text.
    #[serde(default)]
    pub style_given_text: bool,
}

impl Guidance {
    /// The defaults of new projects, the CLI and the evaluation, chosen for the shipped model on
    /// training-split cases (`flexmogen eval --tune`, docs/TUNING.md): the style term given the
    /// prompt at w_s = 1.75 gave the best SRA + content and FID there. The paper's form and w_s = 1 were
    /// tuned for a model trained far longer than ours.
    pub const RECOMMENDED: Guidance = Guidance {
        w_content: 2.0,
        w_style: 1.75,
        style_given_text: true,
    };

    /// Combines the rows `[G(∅,∅), G(c,∅)?, G(∅,s)? or G(c,s)?]` (rows present as flagged, the
    /// style row with the text when `style_given_text` and `has_content`) of `(R, N, C)`.
    pub fn combine(&self, rows: &Tensor, has_content: bool, has_style: bool) -> Result<Tensor> {
        let g0 = rows.narrow(0, 0, 1)?;
        let mut out = g0.clone();
        let mut r = 1;
        if has_content {
            let gc = rows.narrow(0, r, 1)?;
            out = (out + ((gc - &g0)? * self.w_content as f64)?)?;
            r += 1;
        }
        if has_style {
            let gs = rows.narrow(0, r, 1)?;
            let base = if self.style_given_text && has_content {
                rows.narrow(0, 1, 1)?
            } else {
                g0
            };
            out = (out + ((gs - base)? * self.w_style as f64)?)?;
        }
        Ok(out)
    }
}

impl Default for Guidance {
    fn default() -> Self {
        Guidance::RECOMMENDED
    }
}

/// Anything that predicts the clean latent from `z_t` at training step `t` (the guided denoiser, or an
/// oracle in tests). `z_t` and the result are `(1, N, C)`.
pub trait X0Predictor {
    fn predict_x0(&self, z_t: &Tensor, t: usize) -> std::result::Result<Tensor, InferenceError>;
}

/// What the per-step callback sees.
pub struct StepPreview<'a> {
    /// 0-based index of the step just done.
    pub step: usize,
    /// Number of sampling steps.
    pub steps: usize,
    /// The training step t it evaluated.
    pub t: usize,
    /// The current clean-latent estimate x̂0, `(1, N, C)`: decode it for a preview.
    pub x0: &'a Tensor,
}

/// Sampling steps unless a project or `--steps` says otherwise: the fewest steps whose eval stays
/// within the confidence intervals of 100 on every measure (docs/EVAL.md "Sampling steps"; 10 steps
/// loses manner retrieval).
pub const DEFAULT_STEPS: u32 = 20;

/// DDIM parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DdimOptions {
    pub steps: usize,
    /// 0 = deterministic DDIM, 1 = DDPM-like ancestral noise.
    pub eta: f32,
    pub seed: u64,
}

impl Default for DdimOptions {
    fn default() -> Self {
        DdimOptions {
            steps: DEFAULT_STEPS as usize,
            eta: 0.0,
            seed: 0,
        }
    }
}

/// Latent inpainting for sub-range regeneration: tokens with `keep[k]` are pinned to `latent`.
pub struct Inpaint<'a> {
    /// The previous result's clean latent, same shape as the one sampled.
    pub latent: &'a Tensor,
    /// Per token: keep the previous latent (`true`) or regenerate (`false`).
    pub keep: &'a [bool],
}

/// DDIM (Song et al.) for an x̂0 predictor, from `z_T ~ N(0, I)` of `shape` drawn from `seed`. Calls
/// `on_step` after every step and checks `cancel` before every step (→ [`InferenceError::Cancelled`]).
/// Returns the last x̂0 (ᾱ_prev = 1 at the last step, so it equals z_0).
pub fn ddim_sample(
    model: &dyn X0Predictor,
    sched: &NoiseSchedule,
    shape: &[usize],
    opts: &DdimOptions,
    dev: &Device,
    on_step: &mut dyn FnMut(&StepPreview),
    cancel: &dyn Fn() -> bool,
) -> std::result::Result<Tensor, InferenceError> {
    ddim_sample_inpaint(model, sched, shape, opts, None, dev, on_step, cancel)
}

/// [`ddim_sample`] with optional inpainting (RePaint-style, without resampling): before every step the
/// kept tokens of `z_t` are replaced by the previous latent re-noised to that step with the seed's
/// initial noise, `√ᾱ_t z_prev + √(1−ᾱ_t) ε_T`, so the edited tokens are denoised in the context of
/// the old motion; x̂0 (previews and the result) carries the previous latent exactly on kept tokens.
/// Using the same ε as the first sample means an unedited re-run reproduces the old trajectory.
#[allow(clippy::too_many_arguments)]
pub fn ddim_sample_inpaint(
    model: &dyn X0Predictor,
    sched: &NoiseSchedule,
    shape: &[usize],
    opts: &DdimOptions,
    inpaint: Option<&Inpaint>,
    dev: &Device,
    on_step: &mut dyn FnMut(&StepPreview),
    cancel: &dyn Fn() -> bool,
) -> std::result::Result<Tensor, InferenceError> {
    if opts.steps == 0 {
        return Err(InferenceError::BadInput(
            "sampling needs at least 1 step".into(),
        ));
    }
    let ts = ddim_timesteps(sched.train_steps(), opts.steps);
    let mut rng = SeededRng::new(opts.seed);
    let mut z = rng.randn(shape, dev)?;
    // (1, N, 1) masks: 1 where the previous latent is kept.
    let pin = match inpaint {
        Some(ip) => {
            if ip.latent.dims() != shape {
                return Err(InferenceError::BadInput(format!(
                    "inpainting latent is {:?}, the sequence is {:?}",
                    ip.latent.dims(),
                    shape
                )));
            }
            if shape.len() != 3 || ip.keep.len() != shape[1] {
                return Err(InferenceError::BadInput(format!(
                    "inpainting mask has {} tokens, the sequence {:?}",
                    ip.keep.len(),
                    shape
                )));
            }
            let m: Vec<f32> = ip.keep.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();
            let keep = Tensor::from_vec(m, (1, shape[1], 1), dev)?;
            let free = (1.0 - &keep)?;
            Some((ip.latent.clone(), z.clone(), keep, free))
        }
        None => None,
    };
    let pin_x0 = |x0: Tensor| -> std::result::Result<Tensor, InferenceError> {
        Ok(match &pin {
            Some((prev, _, keep, free)) => (x0.broadcast_mul(free)? + prev.broadcast_mul(keep)?)?,
            None => x0,
        })
    };
    let n = ts.len();
    let mut x0 = z.clone();
    for (i, &t) in ts.iter().enumerate() {
        if cancel() {
            return Err(InferenceError::Cancelled);
        }
        let a_t = sched.alpha_bar(t);
        if let Some((prev, eps0, keep, free)) = &pin {
            let known = sched.q_sample(prev, eps0, t)?;
            z = (z.broadcast_mul(free)? + known.broadcast_mul(keep)?)?;
        }
        x0 = pin_x0(model.predict_x0(&z, t)?)?;
        let a_prev = if i + 1 < n {
            sched.alpha_bar(ts[i + 1])
        } else {
            1.0
        };
        if i + 1 < n {
            // ε̂ = (z_t − √ᾱ_t x̂0) / √(1 − ᾱ_t)
            let eps = ((&z - (&x0 * a_t.sqrt())?)? / (1.0 - a_t).sqrt())?;
            let sigma = opts.eta as f64
                * ((1.0 - a_prev) / (1.0 - a_t)).sqrt()
                * (1.0 - a_t / a_prev).max(0.0).sqrt();
            let dir = (1.0 - a_prev - sigma * sigma).max(0.0).sqrt();
            z = ((&x0 * a_prev.sqrt())? + (eps * dir)?)?;
            if sigma > 0.0 {
                z = (z + (rng.randn(shape, dev)? * sigma)?)?;
            }
        }
        on_step(&StepPreview {
            step: i,
            steps: n,
            t,
            x0: &x0,
        });
    }
    Ok(x0)
}
