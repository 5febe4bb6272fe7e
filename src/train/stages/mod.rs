//! The training stages of the paper, in order: `vae` → `style` → `t2m` → `sam`, plus `classifiers`.
//! Every stage builds all networks in one `VarMap` (so parameter names match the shipped model), starts
//! from the previous stage's checkpoint, trains only its own parameters and checkpoints everything.
//! `sam` finishes by writing the model directory (config.json + model.safetensors) the app loads.

use super::batch::{caption_table, Rng, Sampler, SamplerConfig, Window, TOKEN_FRAMES};
use super::classifier::{self, Target};
use super::data_build::FeatureStore;
use super::runner::{self, RunOptions, RunSummary, CHECKPOINT};
use crate::inference::{Model, NoiseSchedule};
use crate::model::style::{StyleSlot, ERASER_PREFIX, TRAJECTORY_COLUMNS};
use crate::model::text::TextEncoder;
use crate::model::{ModelConfig, Networks, WeightsSource, NORM_MEAN, NORM_STD};
use crate::motion::features::FEATURE_DIM;
use anyhow::Context;
use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::{VarBuilder, VarMap};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum Stage {
    Vae,
    Style,
    T2m,
    Sam,
    Classifiers,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Vae => "vae",
            Stage::Style => "style",
            Stage::T2m => "t2m",
            Stage::Sam => "sam",
            Stage::Classifiers => "classifiers",
        }
    }

    fn previous(self) -> Option<Stage> {
        match self {
            Stage::Vae | Stage::Classifiers => None,
            Stage::Style => Some(Stage::Vae),
            Stage::T2m => Some(Stage::Style),
            Stage::Sam => Some(Stage::T2m),
        }
    }

    /// Parameter-name prefixes this stage trains.
    pub fn trains(self, name: &str) -> bool {
        match self {
            Stage::Vae => name.starts_with("vae."),
            Stage::Style => {
                (name.starts_with("style_encoder.") || name.starts_with("style_decoder."))
                    && !name.starts_with(ERASER_PREFIX)
            }
            Stage::T2m => name.starts_with("denoiser.") && !name.starts_with("denoiser.sam."),
            Stage::Sam => name.starts_with("denoiser.sam."),
            Stage::Classifiers => false,
        }
    }
}

/// A `(rows, tokens)` keep-mask: each row dropped whole with probability `p` (one draw per row).
fn dropout_mask(
    rng: &mut Rng,
    rows: usize,
    tokens: usize,
    p: f32,
    dev: &Device,
) -> candle_core::Result<Tensor> {
    let keep: Vec<f32> = (0..rows)
        .flat_map(|_| std::iter::repeat_n(if rng.uniform() < p { 0.0 } else { 1.0 }, tokens))
        .collect();
    Tensor::from_vec(keep, (rows, tokens), dev)
}

/// Shortest style reference SAM trains against: the app's references are whole clips.
const REFERENCE_MIN_FRAMES: usize = 64;

/// Loss weights and probabilities of the recipe (DESIGN.md and the paper).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Recipe {
    pub vae_kl: f64,
    /// VAE: weight of the foot velocity and contact terms (`train::foot_loss`).
    pub vae_foot: f64,
    pub style_kl: f64,
    pub part_noise_prob: f32,
    pub text_dropout: f32,
    pub style_dropout: f32,
    pub style_loss_weight: f64,
    pub pair_prob: f32,
    /// Share of joined pairs whose two clips perform the same content ([`SamplerConfig`]).
    pub pair_same_content: f32,
    /// SAM: share of segments whose style code comes from another clip of the same style performing
    /// another content (dataset 2's labels allow it), so the action cannot ride in on the style code.
    pub cross_reference_prob: f32,
    /// SAM: fit the style code's content eraser (`train::erase`) before training.
    pub erase_content: bool,
}

impl Default for Recipe {
    fn default() -> Self {
        Recipe {
            vae_kl: 1e-4,
            vae_foot: 0.1,
            style_kl: 1e-4,
            part_noise_prob: 0.3,
            text_dropout: 0.1,
            style_dropout: 0.1,
            style_loss_weight: 0.01,
            pair_prob: 0.3,
            pair_same_content: 0.0,
            cross_reference_prob: 0.75,
            erase_content: true,
        }
    }
}

pub struct StageOptions {
    pub data: PathBuf,
    /// The run folder: each stage writes `run/<stage>/`.
    pub run: PathBuf,
    pub config: ModelConfig,
    pub batch: usize,
    pub max_frames: usize,
    pub text_dir: PathBuf,
    pub recipe: Recipe,
    pub run_opts: RunOptions,
    /// A fresh (not resumed) run takes this stage's trained parameters (and SAM's eraser) from this
    /// checkpoint of another run, e.g. SAM trained on an earlier backbone, while everything else comes
    /// from the previous stage as usual.
    pub warm_start: Option<PathBuf>,
}

fn kl(mean: &Tensor, logvar: &Tensor) -> candle_core::Result<Tensor> {
    // ½ mean(μ² + σ² − log σ² − 1)
    ((mean.sqr()? + logvar.exp()? - logvar)? - 1.0)?.mean_all()? * 0.5
}

fn windows_tensor(ws: &[Window], dev: &Device) -> candle_core::Result<Tensor> {
    let frames = ws[0].frames;
    let flat: Vec<f32> = ws.iter().flat_map(|w| w.x.iter().copied()).collect();
    Tensor::from_vec(flat, (ws.len(), frames, FEATURE_DIM), dev)
}

/// Every caption's embedding, `(captions, 384)`, computed once per run with the shipped text encoder.
pub(crate) fn caption_embeddings(text_dir: &Path, dev: &Device) -> anyhow::Result<Tensor> {
    let mut enc = TextEncoder::load(text_dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    let table = caption_table();
    let prompts: Vec<&str> = table.iter().map(|(_, s)| *s).collect();
    let embs = enc.encode(&prompts).map_err(|e| anyhow::anyhow!("{e}"))?;
    let flat: Vec<f32> = embs.iter().flat_map(|e| e.iter().copied()).collect();
    Ok(Tensor::from_vec(flat, (prompts.len(), embs[0].len()), dev)?)
}

/// Per-token caption indices `(B, N)` (the caption in force at each token's centre frame).
fn token_captions(ws: &[Window]) -> Vec<u32> {
    ws.iter()
        .flat_map(|w| {
            (0..w.frames / TOKEN_FRAMES)
                .map(move |k| w.caption[(k * TOKEN_FRAMES + 2).min(w.frames - 1)] as u32)
        })
        .collect()
}

pub(crate) struct Built {
    pub(crate) varmap: VarMap,
    pub(crate) nets: Networks,
}

/// All networks in a fresh VarMap, normalization from the data set, weights from `from` if given.
pub(crate) fn build_nets(
    cfg: &ModelConfig,
    store: &FeatureStore,
    from: Option<&Path>,
    dev: &Device,
) -> anyhow::Result<Built> {
    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, dev);
    let nets = Networks::new(cfg, vb)?;
    if let Some(p) = from {
        // Checkpoints from before the eraser existed lack it; it then stays zero (the identity).
        runner::overlay(&varmap, p, |_| true)
            .with_context(|| format!("{}: cannot load the previous stage", p.display()))?;
    }
    varmap.set_one(
        NORM_MEAN,
        Tensor::from_slice(&store.mean, FEATURE_DIM, dev)?,
    )?;
    varmap.set_one(NORM_STD, Tensor::from_slice(&store.std, FEATURE_DIM, dev)?)?;
    Ok(Built { varmap, nets })
}

/// The networks as stage `stage` trains them: its own parameters are the VarMap's variables, every
/// other parameter a constant view of the same storage (`detach`, so loads and `Var::set` still reach
/// it). candle's backward computes the gradient of every variable the loss reaches, so with frozen
/// parameters as variables SAM's step paid for the weight and bias gradients of the whole denoiser (both
/// passes), the VAE decoder and the style encoder, which the optimizer then ignored.
pub fn stage_networks(
    varmap: &VarMap,
    cfg: &ModelConfig,
    stage: Stage,
    dev: &Device,
) -> candle_core::Result<Networks> {
    let tensors: HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .expect("varmap lock")
        .iter()
        .map(|(name, var)| {
            let t = if stage.trains(name) {
                var.as_tensor().clone()
            } else {
                var.as_tensor().detach()
            };
            (name.clone(), t)
        })
        .collect();
    Networks::new(cfg, VarBuilder::from_tensors(tensors, DType::F32, dev))
}

/// Unless the style encoder already has one, fits the style code's content eraser on the mean codes of
/// the training clips (every second one) and stores it in the style encoder's `eraser.*` variables.
pub(crate) fn ensure_eraser(
    b: &mut Built,
    store: &FeatureStore,
    dev: &Device,
) -> anyhow::Result<()> {
    if b.nets.style_encoder.has_eraser()? {
        return Ok(());
    }
    let clips = &store.index.clips;
    let ids: Vec<usize> = (0..clips.len())
        .filter(|&i| clips[i].split == crate::io::dataset::Split::Train && clips[i].frames >= 32)
        .step_by(2)
        .collect();
    let enc = &b.nets.style_encoder;
    let mut codes = Vec::with_capacity(ids.len());
    for &i in &ids {
        let n = clips[i].frames;
        let x = Tensor::from_slice(store.clip(i), (1, n, FEATURE_DIM), dev)?;
        let (mu, _) = enc.encode(&b.nets.normalize(&x)?)?;
        codes.push(mu.flatten_all()?.to_vec1::<f32>()?);
    }
    let labels: Vec<usize> = ids.iter().map(|&i| clips[i].content).collect();
    let w = enc.eraser_center.dim(1)?;
    let slots = enc.eraser_center.dim(0)?;
    let e = super::erase::fit(
        &codes,
        &labels,
        crate::io::dataset::CONTENTS.len(),
        slots,
        w,
    );
    b.varmap.set_one(
        format!("{ERASER_PREFIX}proj"),
        Tensor::from_vec(e.proj, (slots, w, w), dev)?,
    )?;
    b.varmap.set_one(
        format!("{ERASER_PREFIX}center"),
        Tensor::from_vec(e.center, (slots, w), dev)?,
    )?;
    Ok(())
}

fn stage_vars(varmap: &VarMap, stage: Stage) -> Vec<Var> {
    stage_named_vars(varmap, stage)
        .into_iter()
        .map(|(_, v)| v)
        .collect()
}

/// The stage's trained variables with their names, sorted by name (the optimizer's order).
pub(crate) fn stage_named_vars(varmap: &VarMap, stage: Stage) -> Vec<(String, Var)> {
    let data = varmap.data().lock().expect("varmap lock");
    let mut named: Vec<(String, Var)> = data
        .iter()
        .filter(|(n, _)| stage.trains(n))
        .map(|(n, v)| (n.clone(), v.clone()))
        .collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    named
}

/// Standardize the VAE latent space in place (per channel), so diffusion sees unit-scale latents:
/// the encoder's mean head is rescaled and the decoder's input layer absorbs the inverse. The VAE's
/// function is unchanged; only its coordinates move.
fn standardize_latents(
    b: &Built,
    sampler: &Sampler,
    cfg: &ModelConfig,
    dev: &Device,
) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    let c = cfg.latent_dim();
    let mut rng = Rng(12345);
    let mut zs = Vec::new();
    for _ in 0..16 {
        let ws: Vec<Window> = (0..16).map(|_| sampler.window(128, &mut rng)).collect();
        let (mu, _) = b.nets.vae.encode(&windows_tensor(&ws, dev)?)?;
        zs.push(mu.reshape(((), c))?);
    }
    let z = Tensor::cat(&zs, 0)?;
    let mean = z.mean(0)?;
    let std = z
        .broadcast_sub(&mean)?
        .sqr()?
        .mean(0)?
        .sqrt()?
        .clamp(1e-4, f32::MAX)?;
    let data = b.varmap.data().lock().expect("varmap lock");
    let get = |n: &str| data.get(n).with_context(|| format!("no parameter {n}"));
    // Encoder head: rows 0..c of to_stats produce the mean.
    let (w, bias) = (
        get("vae.enc.to_stats.weight")?,
        get("vae.enc.to_stats.bias")?,
    );
    let inv = std.recip()?;
    let w_mean = w
        .as_tensor()
        .narrow(0, 0, c)?
        .broadcast_mul(&inv.unsqueeze(1)?)?;
    let w_rest = w.as_tensor().narrow(0, c, c)?;
    w.set(&Tensor::cat(&[&w_mean, &w_rest], 0)?)?;
    let b_mean = bias.as_tensor().narrow(0, 0, c)?.sub(&mean)?.mul(&inv)?;
    let b_rest = bias.as_tensor().narrow(0, c, c)?;
    bias.set(&Tensor::cat(&[&b_mean, &b_rest], 0)?)?;
    // Log-variance head: var' = var / std² → logvar' = logvar − 2 log std.
    let b_all = bias.as_tensor().clone();
    let lv = b_all.narrow(0, c, c)?.sub(&(std.log()? * 2.0)?)?;
    bias.set(&Tensor::cat(&[&b_all.narrow(0, 0, c)?, &lv], 0)?)?;
    // Decoder input: W z + b with z = z'·std + mean → (W·diag(std)) z' + (W mean + b).
    let (dw, db) = (get("vae.dec.in_proj.weight")?, get("vae.dec.in_proj.bias")?);
    let new_b = (db.as_tensor() + dw.as_tensor().matmul(&mean.unsqueeze(1)?)?.squeeze(1)?)?;
    dw.set(&dw.as_tensor().broadcast_mul(&std.unsqueeze(0)?)?)?;
    db.set(&new_b)?;
    Ok((mean.to_vec1()?, std.to_vec1()?))
}

/// What the loss of one batch needs besides the batch: the networks, the sampler (SAM draws style
/// references and other clips from it), the caption embeddings (all stages but `vae`), the recipe and
/// the noise schedule. [`train_stage`] and the training benchmark (`train::bench`) share it, so the
/// benchmark times the real training step.
pub struct LossContext<'a> {
    pub stage: Stage,
    pub nets: &'a Networks,
    pub sampler: &'a Sampler<'a>,
    pub captions: Option<&'a Tensor>,
    pub recipe: &'a Recipe,
    pub schedule: &'a NoiseSchedule,
    pub dev: &'a Device,
}

/// Named tensors of one step (inputs, random draws, detached intermediates), collected when asked for:
/// the training benchmark dumps them so the PyTorch reference can recompute the same loss.
pub type Record = Option<HashMap<String, Tensor>>;

fn put(rec: &mut Record, name: impl Into<String>, t: &Tensor) {
    if let Some(m) = rec {
        m.insert(name.into(), t.clone());
    }
}

/// `mu + exp(logvar / 2) · eps`, the VAE reparameterization; `eps` is recorded as `name`.
fn reparam(
    mu: &Tensor,
    logvar: &Tensor,
    rec: &mut Record,
    name: &str,
) -> candle_core::Result<Tensor> {
    let eps = mu.randn_like(0.0, 1.0)?;
    put(rec, name, &eps);
    mu + (logvar * 0.5)?.exp()?.mul(&eps)?
}

/// The scalar training loss of stage `ctx.stage` on the batch `ws` (all windows of one length). Draws
/// its randomness from `rng` (masks, dropout, diffusion steps, references) and candle's generator
/// (Gaussian noise). Not for [`Stage::Classifiers`].
pub fn batch_loss(
    ctx: &LossContext,
    ws: &[Window],
    rng: &mut Rng,
    rec: &mut Record,
) -> anyhow::Result<Tensor> {
    let (nets, recipe, dev) = (ctx.nets, ctx.recipe, ctx.dev);
    let x = windows_tensor(ws, dev)?;
    put(rec, "x", &x);
    let (bsz, frames) = (ws.len(), ws[0].frames);
    let captions = || {
        ctx.captions
            .context("this stage needs the caption embeddings")
    };
    match ctx.stage {
        Stage::Vae => {
            let (mu, logvar) = nets.vae.encode(&x)?;
            let z = reparam(&mu, &logvar, rec, "eps")?;
            let rec_x = nets.vae.decode(&z)?;
            let mut loss =
                (candle_nn::loss::mse(&rec_x, &x)? + (kl(&mu, &logvar)? * recipe.vae_kl)?)?;
            if recipe.vae_foot > 0.0 {
                let store = ctx.sampler.store;
                let mean = Tensor::from_slice(&store.mean, FEATURE_DIM, dev)?;
                let std = Tensor::from_slice(&store.std, FEATURE_DIM, dev)?;
                let foot = super::foot_loss::foot_loss(&rec_x, &x, &mean, &std)?;
                loss = (loss + (foot * recipe.vae_foot)?)?;
            }
            Ok(loss)
        }
        Stage::Style => {
            // Noise whole body parts (p = 0.3 each) in the encoder's input.
            let mut mask = vec![0f32; bsz * FEATURE_DIM];
            for r in 0..bsz {
                for s in StyleSlot::ALL {
                    if rng.uniform() < recipe.part_noise_prob {
                        for c in s.feature_columns() {
                            mask[r * FEATURE_DIM + c] = 1.0;
                        }
                    }
                }
            }
            let m = Tensor::from_vec(mask, (bsz, 1, FEATURE_DIM), dev)?;
            let noise = x.randn_like(0.0, 1.0)?;
            put(rec, "part_mask", &m);
            put(rec, "part_noise", &noise);
            let noisy = (x.broadcast_mul(&(1.0 - &m)?)? + noise.broadcast_mul(&m)?)?;
            let (mu, logvar) = nets.style_encoder.encode(&noisy)?;
            let code = reparam(&mu, &logvar, rec, "eps")?;
            let cap: Vec<u32> = ws.iter().map(|w| w.caption[0] as u32).collect();
            let text = captions()?.index_select(&Tensor::from_vec(cap, bsz, dev)?, 0)?;
            put(rec, "text", &text);
            let traj = x.narrow(2, TRAJECTORY_COLUMNS.start, TRAJECTORY_COLUMNS.len())?;
            let rec_x = nets.style_decoder.forward(&traj, &code, &text)?;
            Ok((candle_nn::loss::mse(&rec_x, &x)? + (kl(&mu, &logvar)? * recipe.style_kl)?)?)
        }
        Stage::T2m | Stage::Sam => {
            let n = frames / TOKEN_FRAMES;
            let (z0, _) = nets.vae.encode(&x)?;
            let z0 = z0.detach();
            put(rec, "z0", &z0);
            let caps = token_captions(ws);
            let text = captions()?
                .index_select(&Tensor::from_vec(caps, bsz * n, dev)?, 0)?
                .reshape((bsz, n, ()))?;
            let text_mask = dropout_mask(rng, bsz, n, recipe.text_dropout, dev)?;
            let ts: Vec<usize> = (0..bsz)
                .map(|_| rng.below(ctx.schedule.train_steps()))
                .collect();
            let a: Vec<f32> = ts
                .iter()
                .map(|&t| ctx.schedule.alpha_bar(t).sqrt() as f32)
                .collect();
            let s: Vec<f32> = ts
                .iter()
                .map(|&t| (1.0 - ctx.schedule.alpha_bar(t)).sqrt() as f32)
                .collect();
            let eps = z0.randn_like(0.0, 1.0)?;
            let (a, s) = (
                Tensor::from_vec(a, (bsz, 1, 1), dev)?,
                Tensor::from_vec(s, (bsz, 1, 1), dev)?,
            );
            let z_t = (z0.broadcast_mul(&a)? + eps.broadcast_mul(&s)?)?;
            let t = Tensor::from_vec(ts.iter().map(|&t| t as f32).collect::<Vec<_>>(), bsz, dev)?;
            for (k, v) in [
                ("text", &text),
                ("text_mask", &text_mask),
                ("t", &t),
                ("signal_scale", &a),
                ("noise_scale", &s),
                ("noise", &eps),
                ("z_t", &z_t),
            ] {
                put(rec, k, v);
            }
            if ctx.stage == Stage::T2m {
                let pred = nets
                    .denoiser
                    .forward(&z_t, &t, &text, &text_mask, None, None)?;
                return Ok(candle_nn::loss::mse(&pred, &z0)?);
            }
            sam_loss(ctx, ws, rng, rec, &x, &z0, &z_t, &t, &text, &text_mask)
        }
        Stage::Classifiers => anyhow::bail!("the classifiers have their own loss"),
    }
}

/// SAM's part of [`batch_loss`], after the diffusion inputs are drawn.
#[allow(clippy::too_many_arguments)]
fn sam_loss(
    ctx: &LossContext,
    ws: &[Window],
    rng: &mut Rng,
    rec: &mut Record,
    x: &Tensor,
    z0: &Tensor,
    z_t: &Tensor,
    t: &Tensor,
    text: &Tensor,
    text_mask: &Tensor,
) -> anyhow::Result<Tensor> {
    let (nets, recipe, dev, sampler) = (ctx.nets, ctx.recipe, ctx.dev, ctx.sampler);
    let (bsz, frames) = (ws.len(), ws[0].frames);
    let n = frames / TOKEN_FRAMES;
    // SAM: per-token style codes of each segment's style, 10 % dropped. Most segments take theirs
    // from a reference clip of the same style and another content (as the app and the evaluation
    // use it), the rest from their own clip. Segment k's encoder input and code noise are recorded
    // as `segment.k.x` / `segment.k.eps`; row r's layout as `segments[r] = [a, b, tokens of a]`.
    let mut segments = 0u32;
    let mut segment_code = |own: Tensor,
                            w: &Window,
                            at: usize,
                            rng: &mut Rng,
                            rec: &mut Record|
     -> candle_core::Result<(Tensor, u32)> {
        let mut input = own;
        if rng.uniform() < recipe.cross_reference_prob {
            let len = input.dim(1)?.max(REFERENCE_MIN_FRAMES);
            if let Some((_, r)) = sampler.reference(w.style[at], w.content[at], len, rng) {
                input = Tensor::from_vec(r, (1, len, FEATURE_DIM), dev)?;
            }
        }
        let k = segments;
        segments += 1;
        put(rec, format!("segment.{k}.x"), &input);
        let enc = &nets.style_encoder;
        let (mu, logvar) = enc.encode(&input)?;
        let code = reparam(&mu, &logvar, rec, &format!("segment.{k}.eps"))?;
        Ok((enc.erase(&code)?.detach(), k))
    };
    let mut codes = Vec::with_capacity(bsz);
    let mut layout = Vec::with_capacity(bsz * 3);
    for (r, w) in ws.iter().enumerate() {
        let xr = x.narrow(0, r, 1)?;
        let split = (1..frames)
            .find(|&f| w.clip[f] != w.clip[f - 1])
            .unwrap_or(frames);
        let (ca, ia) = segment_code(xr.narrow(1, 0, split)?, w, 0, rng, rec)?;
        let per_token = if split < frames {
            let (cb, ib) = segment_code(xr.narrow(1, split, frames - split)?, w, split, rng, rec)?;
            let ka = split / TOKEN_FRAMES;
            layout.extend([ia, ib, ka as u32]);
            Tensor::cat(
                &[
                    ca.broadcast_as((ka, ca.dim(1)?))?,
                    cb.broadcast_as((n - ka, cb.dim(1)?))?,
                ],
                0,
            )?
        } else {
            layout.extend([ia, ia, n as u32]);
            ca.broadcast_as((n, ca.dim(1)?))?.contiguous()?
        };
        codes.push(per_token);
    }
    let style = Tensor::stack(&codes, 0)?;
    let style_mask = dropout_mask(rng, bsz, n, recipe.style_dropout, dev)?;
    put(
        rec,
        "segments",
        &Tensor::from_vec(layout, (bsz, 3), dev)?.to_dtype(DType::F32)?,
    );
    put(rec, "style", &style);
    put(rec, "style_mask", &style_mask);
    let pred = nets
        .denoiser
        .forward(z_t, t, text, text_mask, Some((&style, &style_mask)), None)?;
    let recon = candle_nn::loss::mse(&pred, z0)?;
    // Style preservation: with another clip's style s_x, the decoded result's style code should
    // match s_x (the paper's L_sty, λ = 0.01).
    let other: Vec<Window> = (0..bsz).map(|_| sampler.window(frames, rng)).collect();
    let xo = windows_tensor(&other, dev)?;
    put(rec, "other_x", &xo);
    // Compared after the eraser: the other clip's action is not part of its style.
    let enc = &nets.style_encoder;
    let sx = enc.erase(&enc.encode(&xo)?.0)?.detach();
    put(rec, "other_code", &sx);
    let sx_tok = sx
        .unsqueeze(1)?
        .broadcast_as((bsz, n, sx.dim(1)?))?
        .contiguous()?;
    let ones = Tensor::ones((bsz, n), DType::F32, dev)?;
    let pred_x = nets
        .denoiser
        .forward(z_t, t, text, text_mask, Some((&sx_tok, &ones)), None)?;
    let s_gen = enc.erase(&enc.encode(&nets.vae.decode(&pred_x)?)?.0)?;
    let l_sty = (s_gen - sx)?.sqr()?.sum(D::Minus1)?.sqrt()?.mean_all()?;
    put(rec, "recon_loss", &recon);
    put(rec, "style_loss", &l_sty);
    Ok((recon + (l_sty * recipe.style_loss_weight)?)?)
}

/// Run one stage; returns its summary (and writes `run/<stage>/`).
pub fn train_stage(stage: Stage, o: &StageOptions) -> anyhow::Result<RunSummary> {
    let dev = Device::Cpu;
    let store = FeatureStore::open(&o.data)?;
    let mut ro = o.run_opts.clone();
    ro.out = o.run.join(stage.name());
    if stage == Stage::Classifiers {
        return train_classifiers(&store, o, ro);
    }
    let resuming = ro.resume && ro.out.join(CHECKPOINT).exists();
    let prev = stage
        .previous()
        .map(|p| o.run.join(p.name()).join(CHECKPOINT));
    if let Some(p) = &prev {
        anyhow::ensure!(
            p.exists() || resuming,
            "{}: run the previous stage first",
            p.display()
        );
    }
    if let (true, Some(p)) = (resuming, &prev) {
        // A resumed checkpoint holds the frozen layers it was trained with; a newer previous stage
        // is not picked up, which is easy to miss after retraining it.
        let mtime = |f: &Path| std::fs::metadata(f).and_then(|m| m.modified()).ok();
        if let (Some(a), Some(b)) = (mtime(p), mtime(&ro.out.join(CHECKPOINT))) {
            if a > b {
                eprintln!(
                    "warning: {} is newer than the {} checkpoint, which keeps the weights it was \
                     trained on; to train on the new ones, start a new run folder with --warm-start",
                    p.display(),
                    stage.name()
                );
            }
        }
    }
    let from = if resuming { None } else { prev.as_deref() };
    let mut b = build_nets(&o.config, &store, from, &dev)?;
    if stage == Stage::Sam && !resuming {
        // The style stage may have been resumed after t2m copied its weights: take the style
        // encoder from its owner, so more style training reaches SAM without retraining t2m.
        let style_ckpt = o.run.join(Stage::Style.name()).join(CHECKPOINT);
        if style_ckpt.exists() {
            runner::overlay(&b.varmap, &style_ckpt, |n| Stage::Style.trains(n))?;
        }
    }
    if let (Some(w), false) = (&o.warm_start, resuming) {
        runner::overlay(&b.varmap, w, |n| {
            stage.trains(n) || n.starts_with(ERASER_PREFIX)
        })
        .with_context(|| format!("{}: cannot warm-start from it", w.display()))?;
    }
    if stage == Stage::Sam && o.recipe.erase_content {
        // Fitted once per SAM run: a resumed checkpoint keeps its eraser, and one from before the
        // eraser existed gets one.
        if resuming {
            runner::overlay(&b.varmap, &ro.out.join(CHECKPOINT), |n| {
                n.starts_with(ERASER_PREFIX)
            })?;
        }
        ensure_eraser(&mut b, &store, &dev)?;
    }
    let scfg = SamplerConfig {
        min_frames: 32,
        max_frames: o.max_frames,
        pair_prob: if matches!(stage, Stage::T2m | Stage::Sam) {
            o.recipe.pair_prob
        } else {
            0.0
        },
        blend_frames: 8,
        same_content_prob: o.recipe.pair_same_content,
    };
    let sampler = Sampler::new(&store, scfg);
    anyhow::ensure!(
        !sampler.clips.is_empty(),
        "no training clips in {}",
        o.data.display()
    );
    std::fs::create_dir_all(&ro.out)?;
    std::fs::write(
        ro.out.join("config.json"),
        serde_json::to_string_pretty(&o.config)?,
    )?;
    if stage == Stage::T2m && !resuming {
        let (m, s) = standardize_latents(&b, &sampler, &o.config, &dev)?;
        std::fs::write(
            ro.out.join("latent_stats.json"),
            serde_json::to_string(&serde_json::json!({"mean": m, "std": s}))?,
        )?;
    }
    let captions = if matches!(stage, Stage::Vae) {
        None
    } else {
        Some(caption_embeddings(&o.text_dir, &dev)?)
    };
    let vars = stage_vars(&b.varmap, stage);
    anyhow::ensure!(!vars.is_empty(), "stage {} has no parameters", stage.name());
    let nets = stage_networks(&b.varmap, &o.config, stage, &dev)?;
    let schedule = NoiseSchedule::new(&o.config.diffusion);
    let batch = o.batch;
    let ctx = LossContext {
        stage,
        nets: &nets,
        sampler: &sampler,
        captions: captions.as_ref(),
        recipe: &o.recipe,
        schedule: &schedule,
        dev: &dev,
    };
    let summary = runner::run(
        stage.name(),
        &ro,
        &mut b.varmap,
        vars,
        |rng: &mut Rng, _| {
            let ws = sampler.batch(batch, rng);
            batch_loss(&ctx, &ws, rng, &mut None)
        },
    )?;
    if stage == Stage::Sam {
        export_model(&b.varmap, &o.config, &o.run.join("model"), &summary)?;
    }
    Ok(summary)
}

/// Write the model directory from a full VarMap.
pub fn export_model(
    varmap: &VarMap,
    cfg: &ModelConfig,
    dir: &Path,
    summary: &RunSummary,
) -> anyhow::Result<()> {
    let tensors: HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .expect("varmap lock")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    let source = WeightsSource::Files {
        dir: dir.to_path_buf(),
        random_seed: None,
    };
    let model = Model::from_tensors(cfg.clone(), tensors, source, &Device::Cpu)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    model.save(dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    std::fs::write(
        dir.join("training_summary.json"),
        serde_json::to_string_pretty(summary)?,
    )?;
    Ok(())
}

fn train_classifiers(
    store: &FeatureStore,
    o: &StageOptions,
    ro: RunOptions,
) -> anyhow::Result<RunSummary> {
    let mut last = None;
    let mut maps = Vec::new();
    for target in [Target::Style, Target::Content] {
        let mut r = ro.clone();
        r.out = ro.out.join(target.name());
        let t = classifier::train(store, target, o.batch, &r)?;
        let acc = classifier::clip_accuracy(
            store,
            &t.classifier,
            crate::io::dataset::Split::HeldOutTake,
        )?;
        eprintln!(
            "{} classifier: held-out-take clip accuracy {:.3}",
            target.name(),
            acc
        );
        std::fs::write(
            r.out.join("accuracy.json"),
            serde_json::to_string(&serde_json::json!({"held_out_take_accuracy": acc}))?,
        )?;
        maps.push(t.summary.checkpoint.clone());
        last = Some(t.summary);
    }
    // One file with both (prefixes `style.` and `content.`), as evaluation loads it.
    let mut all: HashMap<String, Tensor> = HashMap::new();
    for p in &maps {
        let st = candle_core::safetensors::load(p, &Device::Cpu)?;
        all.extend(st);
    }
    candle_core::safetensors::save(&all, ro.out.join("classifiers.safetensors"))?;
    last.context("no classifier trained")
}
