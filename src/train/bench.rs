//! `flexmogen bench --train`: one full training step of each stage (vae, style, t2m, sam) at the shipped
//! recipe's batch shapes, split into forward (the loss of one batch, [`stages::batch_loss`] — the very
//! function `train_stage` runs), backward (`loss.backward()`) and the AdamW step. Every timed step draws
//! the same batch (the sampler and the step's draws restart from one seed), so shapes and work are fixed;
//! the median of `repeats` steps after `warmup` warm-ups is reported.
//!
//! With a dump folder it also writes, per stage, what the PyTorch reference
//! (`benches/torch_train_reference.py`) needs to recompute the same step: the weights before the step,
//! the batch and every random draw of the loss, the loss, the gradients and the weights after one AdamW
//! step (see benches/README.md).

use super::batch::{Rng, Sampler, SamplerConfig, Window};
use super::data_build::FeatureStore;
use super::stages::{self, batch_loss, LossContext, Recipe, Record, Stage};
use crate::inference::NoiseSchedule;
use crate::model::style::{StyleSlot, TRAJECTORY_COLUMNS};
use crate::model::ModelConfig;
use crate::train::optim::AdamW;
use anyhow::Context;
use candle_core::{Device, Tensor, Var};
use candle_nn::{Optimizer, ParamsAdamW, VarMap};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One stage's benchmark shape: the batch and window length of the shipped recipe
/// (scripts/train_default.sh) and its learning rate.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct StageShape {
    pub stage: Stage,
    pub batch: usize,
    pub frames: usize,
    pub lr: f64,
}

impl StageShape {
    /// The recipe's shape of `stage` (not for [`Stage::Classifiers`]).
    pub fn recipe(stage: Stage) -> StageShape {
        let (batch, frames, lr) = match stage {
            Stage::Sam => (8, 120, 4e-4),
            Stage::T2m => (16, 160, 4e-4),
            _ => (16, 160, 1e-3),
        };
        StageShape {
            stage,
            batch,
            frames,
            lr,
        }
    }
}

pub struct TrainBenchOptions {
    /// The feature store (`flexmogen data build` output).
    pub data: PathBuf,
    /// Model folder whose weights the networks start from (config.json + model.safetensors); `None`:
    /// `config` with random weights (the cost does not depend on the values).
    pub model: Option<PathBuf>,
    /// Network sizes when `model` is `None`.
    pub config: ModelConfig,
    pub text_dir: PathBuf,
    pub stages: Vec<StageShape>,
    pub warmup: usize,
    pub repeats: usize,
    pub seed: u64,
    /// Write `DIR/<stage>/{weights,batch,grads,after}.safetensors` and `DIR/candle_train.json`.
    pub dump: Option<PathBuf>,
}

impl TrainBenchOptions {
    pub fn new(data: PathBuf) -> Self {
        TrainBenchOptions {
            data,
            model: None,
            config: ModelConfig::default_cpu(),
            text_dir: crate::model::text::TextEncoder::default_dir(),
            stages: [Stage::Vae, Stage::Style, Stage::T2m, Stage::Sam]
                .into_iter()
                .map(StageShape::recipe)
                .collect(),
            warmup: 2,
            repeats: 5,
            seed: 1,
            dump: None,
        }
    }
}

/// Milliseconds of one part of the step: median and all samples.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Part {
    pub median_ms: f64,
    pub samples_ms: Vec<f64>,
}

impl Part {
    fn new(mut samples_ms: Vec<f64>) -> Part {
        let mut s = samples_ms.clone();
        s.sort_by(f64::total_cmp);
        let median_ms = if s.is_empty() {
            f64::NAN
        } else if s.len() % 2 == 1 {
            s[s.len() / 2]
        } else {
            0.5 * (s[s.len() / 2 - 1] + s[s.len() / 2])
        };
        samples_ms.shrink_to_fit();
        Part {
            median_ms,
            samples_ms,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct StageTiming {
    pub stage: &'static str,
    pub batch: usize,
    pub frames: usize,
    /// Trained parameters (scalars) of the stage.
    pub parameters: usize,
    pub loss: f32,
    /// Drawing the batch's windows from the store (not part of the step's three parts).
    pub data: Part,
    pub forward: Part,
    pub backward: Part,
    pub optimizer: Part,
    /// Forward + backward + optimizer of each step.
    pub step: Part,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainBenchReport {
    pub threads: usize,
    /// How the step's matrix products ran (`f32`: gemm; `bf16x3`, `bf16`: AMX tiles).
    pub matrix_products: String,
    pub warmup: usize,
    pub repeats: usize,
    pub weights: String,
    pub load_average: f64,
    pub stages: Vec<StageTiming>,
    /// Sum of the stages' median steps.
    pub total_step_ms: f64,
}

impl std::fmt::Display for TrainBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "training step per stage, median of {} after {} warm-up, {} threads, {} products, weights {}, load {:.2}",
            self.repeats, self.warmup, self.threads, self.matrix_products, self.weights, self.load_average
        )?;
        writeln!(
            f,
            "{:>6} {:>12} {:>10} {:>11} {:>11} {:>11} {:>11} {:>9}",
            "stage",
            "batch",
            "params",
            "forward ms",
            "backward ms",
            "AdamW ms",
            "step ms",
            "data ms"
        )?;
        for s in &self.stages {
            writeln!(
                f,
                "{:>6} {:>12} {:>10} {:>11.1} {:>11.1} {:>11.1} {:>11.1} {:>9.1}",
                s.stage,
                format!("{} x {}", s.batch, s.frames),
                s.parameters,
                s.forward.median_ms,
                s.backward.median_ms,
                s.optimizer.median_ms,
                s.step.median_ms,
                s.data.median_ms
            )?;
        }
        write!(f, "{:>6} total step {:.1} ms", "all", self.total_step_ms)
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn save(map: &HashMap<String, Tensor>, path: &Path) -> anyhow::Result<()> {
    candle_core::safetensors::save(map, path).with_context(|| path.display().to_string())
}

/// Benchmark every stage in `o.stages`.
pub fn run(o: &TrainBenchOptions) -> anyhow::Result<TrainBenchReport> {
    let dev = Device::Cpu;
    let store = FeatureStore::open(&o.data)?;
    let (cfg, weights) = model_config(o)?;
    let needs_text = o.stages.iter().any(|s| s.stage != Stage::Vae);
    let captions = if needs_text {
        Some(stages::caption_embeddings(&o.text_dir, &dev)?)
    } else {
        None
    };
    // The PyTorch reference ports the VAE's reconstruction and KL terms, not the foot or kinematic
    // terms.
    let recipe = Recipe {
        vae_foot: 0.0,
        vae_kinematic: Default::default(),
        ..Recipe::default()
    };
    let schedule = NoiseSchedule::new(&cfg.diffusion);
    if let Some(d) = &o.dump {
        std::fs::create_dir_all(d).with_context(|| d.display().to_string())?;
    }
    let bench = Bench {
        o,
        store: &store,
        cfg: &cfg,
        weights: weights.as_deref(),
        captions: captions.as_ref(),
        recipe: &recipe,
        schedule: &schedule,
        dev: &dev,
    };
    let mut out = Vec::new();
    for shape in &o.stages {
        out.push(bench.stage(shape)?);
    }
    let total_step_ms = out.iter().map(|s| s.step.median_ms).sum();
    let report = TrainBenchReport {
        threads: candle_core::utils::get_num_threads(),
        matrix_products: crate::model::amx::all_products_precision().name().into(),
        warmup: o.warmup,
        repeats: o.repeats,
        weights: match &weights {
            Some(p) => p.display().to_string(),
            None => "random".into(),
        },
        load_average: crate::inference::bench::load_average().unwrap_or(f64::NAN),
        stages: out,
        total_step_ms,
    };
    if let Some(d) = &o.dump {
        std::fs::write(
            d.join("candle_train.json"),
            serde_json::to_string_pretty(&report)?,
        )?;
    }
    Ok(report)
}

/// The network sizes and, with a model folder, its weights file.
fn model_config(o: &TrainBenchOptions) -> anyhow::Result<(ModelConfig, Option<PathBuf>)> {
    Ok(match &o.model {
        Some(dir) => {
            let p = dir.join("config.json");
            let cfg: ModelConfig = serde_json::from_slice(
                &std::fs::read(&p).with_context(|| p.display().to_string())?,
            )
            .with_context(|| format!("{}: not a model config", p.display()))?;
            (cfg, Some(dir.join("model.safetensors")))
        }
        None => (o.config.clone(), None),
    })
}

/// What every stage's benchmark shares.
struct Bench<'a> {
    o: &'a TrainBenchOptions,
    store: &'a FeatureStore,
    cfg: &'a ModelConfig,
    weights: Option<&'a Path>,
    captions: Option<&'a Tensor>,
    recipe: &'a Recipe,
    schedule: &'a NoiseSchedule,
    dev: &'a Device,
}

/// One step's milliseconds: drawing the batch, forward, backward, AdamW.
struct StepTimes {
    data: f64,
    forward: f64,
    backward: f64,
    optimizer: f64,
}

impl Bench<'_> {
    /// Times `o.warmup + o.repeats` steps of one stage, each on the same batch and draws; the first
    /// is dumped when asked for.
    fn stage(&self, shape: &StageShape) -> anyhow::Result<StageTiming> {
        let (o, store, cfg, dev) = (self.o, self.store, self.cfg, self.dev);
        anyhow::ensure!(
            shape.stage != Stage::Classifiers,
            "the classifiers are not benchmarked"
        );
        // Fresh networks per stage, so every stage starts from the same weights.
        let mut built = stages::build_nets(cfg, store, self.weights, dev)?;
        if shape.stage == Stage::Sam && self.recipe.erase_content {
            // As `train_stage` does when SAM starts: the style codes go through the content eraser
            // (the weights' own, else one fitted now).
            stages::ensure_eraser(&mut built, store, dev)?;
        }
        let sampler = self.sampler(shape)?;
        let nets = stages::stage_networks(&built.varmap, cfg, shape.stage, dev)?;
        let ctx = LossContext {
            stage: shape.stage,
            nets: &nets,
            sampler: &sampler,
            captions: self.captions,
            recipe: self.recipe,
            schedule: self.schedule,
            dev,
        };
        let named = stages::stage_named_vars(&built.varmap, shape.stage);
        let vars: Vec<Var> = named.iter().map(|(_, v)| v.clone()).collect();
        let parameters = vars.iter().map(|v| v.elem_count()).sum();
        let mut opt = AdamW::new(
            vars,
            ParamsAdamW {
                lr: shape.lr,
                weight_decay: 0.01,
                ..Default::default()
            },
        )?;
        let dump_dir = o.dump.as_ref().map(|d| d.join(shape.stage.name()));
        let (mut data, mut fwd, mut bwd, mut adam, mut step) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut loss_value = f32::NAN;
        for i in 0..o.warmup + o.repeats {
            let dump = dump_dir.as_deref().filter(|_| i == 0);
            let (value, t) = self.step(shape, &ctx, &built.varmap, &named, &mut opt, dump)?;
            if i >= o.warmup {
                data.push(t.data);
                fwd.push(t.forward);
                bwd.push(t.backward);
                adam.push(t.optimizer);
                step.push(t.forward + t.backward + t.optimizer);
                loss_value = value;
            }
        }
        Ok(StageTiming {
            stage: shape.stage.name(),
            batch: shape.batch,
            frames: shape.frames,
            parameters,
            loss: loss_value,
            data: Part::new(data),
            forward: Part::new(fwd),
            backward: Part::new(bwd),
            optimizer: Part::new(adam),
            step: Part::new(step),
        })
    }

    /// Windows of exactly the shape's length; pairs only for the diffusion stages, as in training.
    fn sampler(&self, shape: &StageShape) -> anyhow::Result<Sampler<'_>> {
        let sampler = Sampler::new(
            self.store,
            SamplerConfig {
                min_frames: shape.frames,
                max_frames: shape.frames,
                pair_prob: if matches!(shape.stage, Stage::T2m | Stage::Sam) {
                    self.recipe.pair_prob
                } else {
                    0.0
                },
                blend_frames: 8,
                same_content_prob: self.recipe.pair_same_content,
            },
        );
        anyhow::ensure!(
            !sampler.clips.is_empty(),
            "no training clips in {}",
            self.o.data.display()
        );
        Ok(sampler)
    }

    /// One timed step from the seed (so every step draws the same batch); with `dump`, what the
    /// PyTorch reference needs to recompute it is written there.
    fn step(
        &self,
        shape: &StageShape,
        ctx: &LossContext,
        varmap: &VarMap,
        named: &[(String, Var)],
        opt: &mut AdamW,
        dump: Option<&Path>,
    ) -> anyhow::Result<(f32, StepTimes)> {
        let mut rng = Rng(self.o.seed);
        let t = Instant::now();
        let ws: Vec<Window> = (0..shape.batch)
            .map(|_| ctx.sampler.window(shape.frames, &mut rng))
            .collect();
        let t_data = ms(t);
        let mut rec: Record = dump.is_some().then(HashMap::new);
        if let Some(d) = dump {
            std::fs::create_dir_all(d)?;
            let all: HashMap<String, Tensor> = varmap
                .data()
                .lock()
                .expect("varmap lock")
                .iter()
                .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
                .collect::<candle_core::Result<_>>()?;
            save(&all, &d.join("weights.safetensors"))?;
        }
        let t = Instant::now();
        let loss = batch_loss(ctx, &ws, &mut rng, &mut rec)?;
        let value = loss.to_scalar::<f32>()?;
        let t_fwd = ms(t);
        let t = Instant::now();
        let grads = loss.backward()?;
        let t_bwd = ms(t);
        let t = Instant::now();
        opt.step(&grads)?;
        let t_adam = ms(t);
        anyhow::ensure!(value.is_finite(), "{}: loss is {value}", shape.stage.name());
        if let (Some(mut rec), Some(d)) = (rec, dump) {
            rec.insert("loss".into(), loss.detach());
            self.dump_step(shape, d, &rec, &grads, named, value)?;
        }
        drop(grads);
        let times = StepTimes {
            data: t_data,
            forward: t_fwd,
            backward: t_bwd,
            optimizer: t_adam,
        };
        Ok((value, times))
    }

    /// The step's batch and draws, gradients, weights after the step, and its settings.
    fn dump_step(
        &self,
        shape: &StageShape,
        d: &Path,
        rec: &HashMap<String, Tensor>,
        grads: &candle_core::backprop::GradStore,
        named: &[(String, Var)],
        value: f32,
    ) -> anyhow::Result<()> {
        save(rec, &d.join("batch.safetensors"))?;
        let mut g = HashMap::new();
        let mut after = HashMap::new();
        for (name, v) in named {
            let gv = grads
                .get(v.as_tensor())
                .with_context(|| format!("{name}: no gradient"))?;
            g.insert(name.clone(), gv.clone());
            after.insert(name.clone(), v.as_tensor().copy()?);
        }
        save(&g, &d.join("grads.safetensors"))?;
        save(&after, &d.join("after.safetensors"))?;
        std::fs::write(
            d.join("step.json"),
            serde_json::to_string_pretty(&serde_json::json!({
                "stage": shape.stage.name(),
                "batch": shape.batch,
                "frames": shape.frames,
                "lr": shape.lr,
                "weight_decay": 0.01,
                "beta1": 0.9,
                "beta2": 0.999,
                "eps": 1e-8,
                "recipe": self.recipe,
                "loss": value,
                "config": self.cfg,
                "style_columns": StyleSlot::ALL
                    .iter()
                    .map(|s| (s.name(), s.feature_columns()))
                    .collect::<Vec<_>>(),
                "trajectory_columns": [TRAJECTORY_COLUMNS.start, TRAJECTORY_COLUMNS.end],
                "trained": named.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
            }))?,
        )?;
        Ok(())
    }
}
