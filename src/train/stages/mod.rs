//! The training stages of the paper, in order: `vae` → `style` → `t2m` → `sam`, plus `classifiers`.
//! Every stage builds all networks in one `VarMap` (so parameter names match the shipped model), starts
//! from the previous stage's checkpoint, trains only its own parameters and checkpoints everything.
//! `sam` finishes by writing the model directory (config.json + model.safetensors) the app loads.

mod losses;

pub use losses::{batch_loss, LossContext, Record};

use super::batch::{caption_table, Rng, Sampler, SamplerConfig, Window};
use super::classifier::{self, Target};
use super::data_build::FeatureStore;
use super::runner::{self, RunOptions, RunSummary, CHECKPOINT};
use crate::inference::{Model, NoiseSchedule};
use crate::model::style::ERASER_PREFIX;
use crate::model::text::TextEncoder;
use crate::model::{ModelConfig, Networks, WeightsSource, NORM_MEAN, NORM_STD};
use crate::motion::features::FEATURE_DIM;
use anyhow::Context;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use losses::windows_tensor;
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

/// Loss weights and probabilities of the recipe (DESIGN.md and the paper).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Recipe {
    pub vae_kl: f64,
    /// VAE: weight of the foot velocity and contact terms (`train::foot_loss`).
    pub vae_foot: f64,
    /// VAE: weights of the whole-body position, velocity and acceleration terms
    /// (`train::foot_loss::kinematic_loss`).
    pub vae_kinematic: crate::train::foot_loss::KinematicWeights,
    pub style_kl: f64,
    /// Style: weight of the contrastive manner term (`losses::manner_contrast`): a window's code
    /// near that of its manner performing another action, away from other manners performing the
    /// same action. 0 leaves the style stage an autoencoder only.
    pub style_contrastive: f64,
    /// Share of windows put in a made manner (`train::augment`, a fresh training-range manner each
    /// time), so style is a continuum, not the labelled manners. Style: before encoding. SAM: the
    /// target, and every style reference of that row in the same manner, so the generator learns
    /// to carry a manner it only sees through the reference.
    pub manner_aug: f32,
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
            vae_kinematic: crate::train::foot_loss::KinematicWeights {
                position: 0.01,
                velocity: 0.1,
                acceleration: 0.5,
            },
            style_kl: 1e-4,
            style_contrastive: 0.0,
            manner_aug: 0.0,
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

/// Every caption's embedding, `(captions, 384)`, computed once per run with the shipped text encoder.
pub(crate) fn caption_embeddings(text_dir: &Path, dev: &Device) -> anyhow::Result<Tensor> {
    let mut enc = TextEncoder::load(text_dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    let table = caption_table();
    let prompts: Vec<&str> = table.iter().map(|(_, s)| *s).collect();
    let embs = enc.encode(&prompts).map_err(|e| anyhow::anyhow!("{e}"))?;
    let flat: Vec<f32> = embs.iter().flat_map(|e| e.iter().copied()).collect();
    Ok(Tensor::from_vec(flat, (prompts.len(), embs[0].len()), dev)?)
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
    let mut b = starting_networks(stage, o, &ro, resuming, &store, &dev)?;
    let sampler = stage_sampler(stage, o, &store)?;
    std::fs::create_dir_all(&ro.out)?;
    crate::io::write_atomic(
        &ro.out.join("config.json"),
        serde_json::to_string_pretty(&o.config)?.as_bytes(),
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
        let dir = o.run.join("model");
        export_model(&b.varmap, &o.config, &dir, &summary)?;
        // What it was trained on, for the app's About box and its unknown-prompt marks.
        super::vocabulary::write(&o.data, &[], &o.text_dir, &dir)?;
        // Which parts of a reference the manner term may pass to a prompt's action.
        let model = crate::inference::Model::load(&dir).map_err(|e| anyhow::anyhow!("{e}"))?;
        super::manner_gate::fit(&store, &model, &[])?
            .save(&dir)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(summary)
}

/// The previous stage's checkpoint, if the stage has one; it must exist unless the stage resumes.
fn previous_checkpoint(
    stage: Stage,
    o: &StageOptions,
    ro: &RunOptions,
    resuming: bool,
) -> anyhow::Result<Option<PathBuf>> {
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
    Ok(prev)
}

/// The networks before the stage's first step (a resumed run's own checkpoint is loaded later, by the
/// runner): the previous stage's weights, SAM's style encoder from its owner, the warm start, and
/// SAM's eraser.
fn starting_networks(
    stage: Stage,
    o: &StageOptions,
    ro: &RunOptions,
    resuming: bool,
    store: &FeatureStore,
    dev: &Device,
) -> anyhow::Result<Built> {
    let prev = previous_checkpoint(stage, o, ro, resuming)?;
    let from = if resuming { None } else { prev.as_deref() };
    let mut b = build_nets(&o.config, store, from, dev)?;
    if stage == Stage::Sam && !resuming {
        // The style stage may have been resumed after t2m copied its weights: take the style
        // encoder from its owner, so more style training reaches SAM without retraining t2m.
        let style_ckpt = o.run.join(Stage::Style.name()).join(CHECKPOINT);
        if style_ckpt.exists() {
            runner::overlay(&b.varmap, &style_ckpt, |n| Stage::Style.trains(n))?;
        }
    }
    let mut keep_eraser = false;
    if let (Some(w), false) = (&o.warm_start, resuming) {
        // The warm start's eraser was fitted on its own style encoder's codes: it comes along only
        // when this run's encoder is that one; otherwise it is fitted again below.
        let cannot = || format!("{}: cannot warm-start from it", w.display());
        let saved = runner::load_tensors(w).with_context(cannot)?;
        let same_encoder =
            runner::matches(&b.varmap, &saved, |n| Stage::Style.trains(n)).with_context(cannot)?;
        runner::overlay_from(&b.varmap, &saved, w, |n| {
            stage.trains(n) || (same_encoder && n.starts_with(ERASER_PREFIX))
        })
        .with_context(cannot)?;
        if !same_encoder && stage == Stage::Sam {
            eprintln!(
                "{}: its style encoder is not this run's; the content eraser is fitted again",
                w.display()
            );
        }
        keep_eraser = same_encoder;
    }
    if stage == Stage::Sam && !resuming && !keep_eraser {
        // The previous stage's eraser may predate the style encoder taken from its owner above.
        for (name, var) in b.varmap.data().lock().expect("varmap lock").iter() {
            if name.starts_with(ERASER_PREFIX) {
                var.set(&var.as_tensor().zeros_like()?)?;
            }
        }
    }
    if stage == Stage::Sam && o.recipe.erase_content {
        // Fitted once per SAM run: a resumed checkpoint keeps its eraser, and one from before the
        // eraser existed gets one.
        if resuming {
            runner::overlay(&b.varmap, &ro.out.join(CHECKPOINT), |n| {
                n.starts_with(ERASER_PREFIX)
            })?;
        }
        ensure_eraser(&mut b, store, dev)?;
    }
    Ok(b)
}

/// The stage's window sampler; only the diffusion stages join pairs of clips.
fn stage_sampler<'a>(
    stage: Stage,
    o: &StageOptions,
    store: &'a FeatureStore,
) -> anyhow::Result<Sampler<'a>> {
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
    let sampler = Sampler::new(store, scfg);
    anyhow::ensure!(
        !sampler.clips.is_empty(),
        "no training clips in {}",
        o.data.display()
    );
    Ok(sampler)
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
