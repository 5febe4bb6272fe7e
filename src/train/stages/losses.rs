//! The loss of one training batch per stage, shared by `train_stage` and the training benchmark.

use super::{Recipe, Stage};
use crate::inference::NoiseSchedule;
use crate::model::style::{StyleSlot, TRAJECTORY_COLUMNS};
use crate::model::Networks;
use crate::model::FRAMES_PER_TOKEN;
use crate::motion::features::FEATURE_DIM;
use crate::train::augment::Manner;
use crate::train::batch::{Rng, Sampler, Window};
use anyhow::Context;
use candle_core::{DType, Device, Tensor, D};
use std::collections::HashMap;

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

fn kl(mean: &Tensor, logvar: &Tensor) -> candle_core::Result<Tensor> {
    // ½ mean(μ² + σ² − log σ² − 1)
    ((mean.sqr()? + logvar.exp()? - logvar)? - 1.0)?.mean_all()? * 0.5
}

pub(super) fn windows_tensor(ws: &[Window], dev: &Device) -> candle_core::Result<Tensor> {
    let frames = ws[0].frames;
    let flat: Vec<f32> = ws.iter().flat_map(|w| w.x.iter().copied()).collect();
    Tensor::from_vec(flat, (ws.len(), frames, FEATURE_DIM), dev)
}

/// Per-token caption indices `(B, N)` (the caption in force at each token's centre frame).
fn token_captions(ws: &[Window]) -> Vec<u32> {
    ws.iter()
        .flat_map(|w| {
            (0..w.frames / FRAMES_PER_TOKEN)
                .map(move |k| w.caption[(k * FRAMES_PER_TOKEN + 2).min(w.frames - 1)] as u32)
        })
        .collect()
}

/// What the loss of one batch needs besides the batch: the networks, the sampler (SAM draws style
/// references and other clips from it), the caption embeddings (all stages but `vae`), the recipe and
/// the noise schedule. [`train_stage`](super::train_stage) and the training benchmark (`train::bench`) share it, so the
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
    let augmented;
    let mut manners = Vec::new();
    let ws = if matches!(ctx.stage, Stage::Style | Stage::Sam) && ctx.recipe.manner_aug > 0.0 {
        let store = ctx.sampler.store;
        (augmented, manners) = crate::train::augment::augment_windows_with_manners(
            ws,
            &store.mean,
            &store.std,
            ctx.recipe.manner_aug,
            rng,
        )?;
        &augmented[..]
    } else {
        ws
    };
    let x = windows_tensor(ws, ctx.dev)?;
    put(rec, "x", &x);
    match ctx.stage {
        Stage::Vae => vae_loss(ctx, rec, &x),
        Stage::Style => style_loss(ctx, ws, &manners, rng, rec, &x),
        Stage::T2m | Stage::Sam => diffusion_loss(ctx, ws, &manners, rng, rec, &x),
        Stage::Classifiers => anyhow::bail!("the classifiers have their own loss"),
    }
}

fn captions<'a>(ctx: &LossContext<'a>) -> anyhow::Result<&'a Tensor> {
    ctx.captions
        .context("this stage needs the caption embeddings")
}

/// Reconstruction + KL, and the foot and whole-body kinematic terms when the recipe weights them.
fn vae_loss(ctx: &LossContext, rec: &mut Record, x: &Tensor) -> anyhow::Result<Tensor> {
    let (nets, recipe, dev) = (ctx.nets, ctx.recipe, ctx.dev);
    let (mu, logvar) = nets.vae.encode(x)?;
    let z = reparam(&mu, &logvar, rec, "eps")?;
    let rec_x = nets.vae.decode(&z)?;
    let mut loss = (candle_nn::loss::mse(&rec_x, x)? + (kl(&mu, &logvar)? * recipe.vae_kl)?)?;
    if recipe.vae_foot > 0.0 || recipe.vae_kinematic.any() {
        let store = ctx.sampler.store;
        let mean = Tensor::from_slice(&store.mean, FEATURE_DIM, dev)?;
        let std = Tensor::from_slice(&store.std, FEATURE_DIM, dev)?;
        if recipe.vae_foot > 0.0 {
            let foot = crate::train::foot_loss::foot_loss(&rec_x, x, &mean, &std)?;
            loss = (loss + (foot * recipe.vae_foot)?)?;
        }
        if recipe.vae_kinematic.any() {
            let kin = crate::train::foot_loss::kinematic_loss(
                &rec_x,
                x,
                &mean,
                &std,
                recipe.vae_kinematic,
            )?;
            loss = (loss + kin)?;
        }
    }
    Ok(loss)
}

/// The style autoencoder: rebuild the motion from its trajectory, caption and style code.
fn style_loss(
    ctx: &LossContext,
    ws: &[Window],
    manners: &[Option<Manner>],
    rng: &mut Rng,
    rec: &mut Record,
    x: &Tensor,
) -> anyhow::Result<Tensor> {
    let (nets, recipe, dev) = (ctx.nets, ctx.recipe, ctx.dev);
    let bsz = ws.len();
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
    let text = captions(ctx)?.index_select(&Tensor::from_vec(cap, bsz, dev)?, 0)?;
    put(rec, "text", &text);
    let traj = x.narrow(2, TRAJECTORY_COLUMNS.start, TRAJECTORY_COLUMNS.len())?;
    let rec_x = nets.style_decoder.forward(&traj, &code, &text)?;
    let loss = (candle_nn::loss::mse(&rec_x, x)? + (kl(&mu, &logvar)? * recipe.style_kl)?)?;
    if recipe.style_contrastive <= 0.0 {
        return Ok(loss);
    }
    let contrast = manner_contrast(ctx, ws, manners, rng, &mu)?;
    put(rec, "manner_contrast", &contrast);
    Ok((loss + (contrast * recipe.style_contrastive)?)?)
}

/// Temperature of [`manner_contrast`]'s cosine similarities.
const CONTRAST_TEMPERATURE: f64 = 0.1;

/// The style encoder's contrastive term (InfoNCE over cosine similarity of mean codes). Row r's
/// anchor is its window's code; its positive the code of a clip of the same manner performing another
/// action (in the row's made manner too, when it has one); the candidates are every row's positive and
/// a hard negative per row (another manner performing the row's action). Candidates of the anchor's
/// own manner other than its positive are left out, so the term never pushes a manner from itself.
/// Only the labels say which clips share a manner: a made manner is its row's alone.
fn manner_contrast(
    ctx: &LossContext,
    ws: &[Window],
    manners: &[Option<Manner>],
    rng: &mut Rng,
    anchor: &Tensor,
) -> anyhow::Result<Tensor> {
    let (nets, dev, sampler) = (ctx.nets, ctx.dev, ctx.sampler);
    let store = sampler.store;
    let (bsz, frames) = (ws.len(), ws[0].frames);
    // A manner's key: its label, or a key of its own for a made manner.
    let made = |r: usize| manners.get(r).and_then(Option::as_ref);
    let key = |r: usize| made(r).map_or(ws[r].style[0], |_| usize::MAX - r);
    let mut pos = Vec::with_capacity(bsz * frames * FEATURE_DIM);
    let mut neg = Vec::with_capacity(bsz * frames * FEATURE_DIM);
    let mut neg_key = Vec::with_capacity(bsz);
    for (r, w) in ws.iter().enumerate() {
        let (style, content) = (w.style[0], w.content[0]);
        match sampler.reference(style, content, frames, rng) {
            Some((_, p)) => match made(r) {
                Some(m) => pos.extend(m.apply_normalized(&p, frames, &store.mean, &store.std)?),
                None => pos.extend(p),
            },
            // No other action in this manner: the window itself, clean.
            None => pos.extend_from_slice(&w.x),
        }
        match sampler.other_manner(style, content, frames, rng) {
            Some((s, n)) => {
                neg.extend(n);
                neg_key.push(s);
            }
            None => {
                let o = sampler.window(frames, rng);
                neg.extend_from_slice(&o.x);
                neg_key.push(o.style[0]);
            }
        }
    }
    let enc = &nets.style_encoder;
    let unit = |t: &Tensor| -> candle_core::Result<Tensor> {
        t.broadcast_div(&(t.sqr()?.sum_keepdim(1)?.sqrt()? + 1e-6)?)
    };
    let p = Tensor::from_vec(pos, (bsz, frames, FEATURE_DIM), dev)?;
    let n = Tensor::from_vec(neg, (bsz, frames, FEATURE_DIM), dev)?;
    let cand = unit(&enc.encode(&Tensor::cat(&[&p, &n], 0)?)?.0)?;
    let sim = (unit(anchor)?.matmul(&cand.t()?)? / CONTRAST_TEMPERATURE)?;
    let mut mask = vec![0f32; bsz * 2 * bsz];
    for i in 0..bsz {
        for j in 0..2 * bsz {
            let kj = if j < bsz { key(j) } else { neg_key[j - bsz] };
            if j != i && kj == key(i) {
                mask[i * 2 * bsz + j] = -1e9;
            }
        }
    }
    let logits = (sim + Tensor::from_vec(mask, (bsz, 2 * bsz), dev)?)?;
    let target = Tensor::from_vec((0..bsz as u32).collect::<Vec<_>>(), bsz, dev)?;
    Ok(candle_nn::loss::cross_entropy(&logits, &target)?)
}

/// The diffusion inputs t2m and SAM share: clean latents, their noised version at step `t`, and the
/// per-token captions with their dropout mask.
struct Diffusion {
    z0: Tensor,
    z_t: Tensor,
    t: Tensor,
    text: Tensor,
    text_mask: Tensor,
}

/// t2m's and SAM's loss: draws the diffusion inputs, then predicts the clean latents (t2m) or hands
/// them to [`sam_loss`].
fn diffusion_loss(
    ctx: &LossContext,
    ws: &[Window],
    manners: &[Option<Manner>],
    rng: &mut Rng,
    rec: &mut Record,
    x: &Tensor,
) -> anyhow::Result<Tensor> {
    let (nets, recipe, dev) = (ctx.nets, ctx.recipe, ctx.dev);
    let (bsz, frames) = (ws.len(), ws[0].frames);
    let n = frames / FRAMES_PER_TOKEN;
    let (z0, _) = nets.vae.encode(x)?;
    let z0 = z0.detach();
    put(rec, "z0", &z0);
    let caps = token_captions(ws);
    let text = captions(ctx)?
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
    let d = Diffusion {
        z0,
        z_t,
        t,
        text,
        text_mask,
    };
    sam_loss(ctx, ws, manners, rng, rec, x, &d)
}

/// SAM's part of [`batch_loss`], after the diffusion inputs are drawn. `manners[r]` (when the row
/// was put in a made manner) is applied to row r's style references too.
fn sam_loss(
    ctx: &LossContext,
    ws: &[Window],
    manners: &[Option<Manner>],
    rng: &mut Rng,
    rec: &mut Record,
    x: &Tensor,
    d: &Diffusion,
) -> anyhow::Result<Tensor> {
    let (nets, recipe, dev) = (ctx.nets, ctx.recipe, ctx.dev);
    let (bsz, frames) = (ws.len(), ws[0].frames);
    let n = frames / FRAMES_PER_TOKEN;
    let (style, layout) = sam_style_codes(ctx, ws, manners, rng, rec, x)?;
    let style_mask = dropout_mask(rng, bsz, n, recipe.style_dropout, dev)?;
    put(
        rec,
        "segments",
        &Tensor::from_vec(layout, (bsz, 3), dev)?.to_dtype(DType::F32)?,
    );
    put(rec, "style", &style);
    put(rec, "style_mask", &style_mask);
    let pred = nets.denoiser.forward(
        &d.z_t,
        &d.t,
        &d.text,
        &d.text_mask,
        Some((&style, &style_mask)),
        None,
    )?;
    let recon = candle_nn::loss::mse(&pred, &d.z0)?;
    let l_sty = style_preservation_loss(ctx, ws, rng, rec, d)?;
    put(rec, "recon_loss", &recon);
    put(rec, "style_loss", &l_sty);
    Ok((recon + (l_sty * recipe.style_loss_weight)?)?)
}

/// SAM's per-token style codes `(B, N, style)` with each row's segment layout `[a, b, tokens of a]`.
fn sam_style_codes(
    ctx: &LossContext,
    ws: &[Window],
    manners: &[Option<Manner>],
    rng: &mut Rng,
    rec: &mut Record,
    x: &Tensor,
) -> anyhow::Result<(Tensor, Vec<u32>)> {
    let (nets, recipe, dev, sampler) = (ctx.nets, ctx.recipe, ctx.dev, ctx.sampler);
    let (bsz, frames) = (ws.len(), ws[0].frames);
    let n = frames / FRAMES_PER_TOKEN;
    // SAM: per-token style codes of each segment's style, 10 % dropped. Most segments take theirs
    // from a reference clip of the same style and another content (as the app and the evaluation
    // use it), the rest from their own clip. Segment k's encoder input and code noise are recorded
    // as `segment.k.x` / `segment.k.eps`; row r's layout as `segments[r] = [a, b, tokens of a]`.
    let mut segments = 0u32;
    // The own clip is already in the row's manner; a reference is put in it here.
    let store = sampler.store;
    let mut segment_code = |own: Tensor,
                            w: &Window,
                            manner: Option<&Manner>,
                            at: usize,
                            rng: &mut Rng,
                            rec: &mut Record|
     -> anyhow::Result<(Tensor, u32)> {
        let mut input = own;
        if rng.uniform() < recipe.cross_reference_prob {
            let len = input.dim(1)?.max(REFERENCE_MIN_FRAMES);
            if let Some((_, mut r)) = sampler.reference(w.style[at], w.content[at], len, rng) {
                if let Some(m) = manner {
                    r = m.apply_normalized(&r, len, &store.mean, &store.std)?;
                }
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
        let manner = manners.get(r).and_then(Option::as_ref);
        let xr = x.narrow(0, r, 1)?;
        let split = (1..frames)
            .find(|&f| w.clip[f] != w.clip[f - 1])
            .unwrap_or(frames);
        let (ca, ia) = segment_code(xr.narrow(1, 0, split)?, w, manner, 0, rng, rec)?;
        let per_token = if split < frames {
            let (cb, ib) = segment_code(
                xr.narrow(1, split, frames - split)?,
                w,
                manner,
                split,
                rng,
                rec,
            )?;
            let ka = split / FRAMES_PER_TOKEN;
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
    Ok((Tensor::stack(&codes, 0)?, layout))
}

/// Style preservation: with another clip's style s_x, the decoded result's style code should match
/// s_x (the paper's L_sty, λ = 0.01).
fn style_preservation_loss(
    ctx: &LossContext,
    ws: &[Window],
    rng: &mut Rng,
    rec: &mut Record,
    d: &Diffusion,
) -> anyhow::Result<Tensor> {
    let (nets, dev, sampler) = (ctx.nets, ctx.dev, ctx.sampler);
    let (bsz, frames) = (ws.len(), ws[0].frames);
    let n = frames / FRAMES_PER_TOKEN;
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
    let pred_x = nets.denoiser.forward(
        &d.z_t,
        &d.t,
        &d.text,
        &d.text_mask,
        Some((&sx_tok, &ones)),
        None,
    )?;
    let s_gen = enc.erase(&enc.encode(&nets.vae.decode(&pred_x)?)?.0)?;
    Ok((s_gen - sx)?.sqr()?.sum(D::Minus1)?.sqrt()?.mean_all()?)
}
