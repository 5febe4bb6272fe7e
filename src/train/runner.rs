//! What every training stage shares: a step loop with a time budget, AdamW, a progress bar with loss and
//! ETA, a CSV loss log, and checkpoints that `--resume` continues from (weights, step and RNG; AdamW's
//! moments restart, which costs a few hundred steps of warm-up, not correctness).

use super::batch::Rng;
use crate::train::optim::AdamW;
use anyhow::Context;
use candle_core::{Device, Tensor};
use candle_nn::{Optimizer, ParamsAdamW, VarMap};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct RunOptions {
    pub out: PathBuf,
    /// Stop after this many steps ...
    pub max_steps: usize,
    /// ... or after this much wall time, whichever comes first.
    pub minutes: Option<f64>,
    pub lr: f64,
    pub weight_decay: f64,
    /// Linear warm-up steps, then cosine decay to 10 % over `max_steps`.
    pub warmup: usize,
    pub seed: u64,
    pub resume: bool,
    pub checkpoint_every_secs: f64,
    pub log_every: usize,
    pub quiet: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            out: PathBuf::from("runs/stage"),
            max_steps: 1000,
            minutes: None,
            lr: 1e-3,
            weight_decay: 0.01,
            warmup: 100,
            seed: 0,
            resume: false,
            checkpoint_every_secs: 120.0,
            log_every: 10,
            quiet: false,
        }
    }
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RunState {
    pub step: usize,
    pub rng: u64,
    pub seconds: f64,
    pub last_loss: f32,
    /// Smoothed loss (exponential moving average, 0.98).
    pub ema_loss: f32,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub steps: usize,
    pub seconds: f64,
    pub first_loss: f32,
    pub final_ema_loss: f32,
    pub checkpoint: PathBuf,
}

pub const CHECKPOINT: &str = "checkpoint.safetensors";
pub const STATE: &str = "state.json";
pub const LOSS_LOG: &str = "loss.csv";

fn lr_at(o: &RunOptions, step: usize) -> f64 {
    if step < o.warmup {
        return o.lr * (step + 1) as f64 / o.warmup as f64;
    }
    let p =
        ((step - o.warmup) as f64 / (o.max_steps.saturating_sub(o.warmup)).max(1) as f64).min(1.0);
    o.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
}

/// Replace the variables selected by `pick` with the tensors of the same name in `path` (tensors that
/// newer models added and whose zero is the identity may be missing: they keep their value).
pub fn overlay(varmap: &VarMap, path: &Path, pick: impl Fn(&str) -> bool) -> anyhow::Result<()> {
    overlay_from(varmap, &load_tensors(path)?, path, pick)
}

/// Every tensor of a safetensors file (CPU).
pub fn load_tensors(path: &Path) -> anyhow::Result<HashMap<String, Tensor>> {
    candle_core::safetensors::load(path, &Device::Cpu)
        .with_context(|| format!("{}: cannot load", path.display()))
}

/// [`overlay`] from tensors already loaded from `path` (named in errors).
pub fn overlay_from(
    varmap: &VarMap,
    saved: &HashMap<String, Tensor>,
    path: &Path,
    pick: impl Fn(&str) -> bool,
) -> anyhow::Result<()> {
    let data = varmap.data().lock().expect("varmap lock");
    for (name, var) in data.iter().filter(|(n, _)| pick(n)) {
        let Some(t) = saved.get(name) else {
            if crate::model::weights::defaults_to_zero(name) {
                continue;
            }
            anyhow::bail!("{}: no tensor {name}", path.display());
        };
        var.set(&t.to_device(var.device())?)
            .with_context(|| format!("{}: {name} has the wrong shape", path.display()))?;
    }
    Ok(())
}

/// Whether every picked parameter of `varmap` equals the tensor of that name in `saved` (a
/// parameter `saved` lacks counts as different).
pub fn matches(
    varmap: &VarMap,
    saved: &HashMap<String, Tensor>,
    pick: impl Fn(&str) -> bool,
) -> anyhow::Result<bool> {
    let data = varmap.data().lock().expect("varmap lock");
    for (name, var) in data.iter().filter(|(n, _)| pick(n)) {
        let Some(t) = saved.get(name) else {
            return Ok(false);
        };
        let a = var
            .as_tensor()
            .to_device(&Device::Cpu)?
            .to_dtype(candle_core::DType::F32)?;
        let b = t.to_dtype(candle_core::DType::F32)?;
        if a.shape() != b.shape() || (a - b)?.abs()?.max_all()?.to_scalar::<f32>()? != 0.0 {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Load `out/checkpoint.safetensors` into `varmap` and return the saved state, if resuming.
pub fn resume_state(o: &RunOptions, varmap: &mut VarMap) -> anyhow::Result<RunState> {
    let ckpt = o.out.join(CHECKPOINT);
    if o.resume && ckpt.exists() {
        overlay(varmap, &ckpt, |_| true)
            .with_context(|| format!("{}: cannot load checkpoint", ckpt.display()))?;
        let sp = o.out.join(STATE);
        let state: RunState =
            serde_json::from_slice(&std::fs::read(&sp).with_context(|| sp.display().to_string())?)
                .with_context(|| format!("{}: not a training state", sp.display()))?;
        Ok(state)
    } else {
        Ok(RunState {
            rng: o.seed,
            ..Default::default()
        })
    }
}

pub fn save_checkpoint(o: &RunOptions, varmap: &VarMap, state: &RunState) -> anyhow::Result<()> {
    std::fs::create_dir_all(&o.out)?;
    // VarMap::save writes in place; write beside and rename so a kill mid-save keeps the old one.
    let tmp = o.out.join(format!("{CHECKPOINT}.tmp"));
    varmap
        .save(&tmp)
        .with_context(|| tmp.display().to_string())?;
    std::fs::rename(&tmp, o.out.join(CHECKPOINT))?;
    crate::io::write_atomic(
        &o.out.join(STATE),
        serde_json::to_string_pretty(state)?.as_bytes(),
    )?;
    Ok(())
}

/// Run `step_fn` (which returns the scalar loss of one batch) until the budget ends.
pub fn run(
    name: &str,
    o: &RunOptions,
    varmap: &mut VarMap,
    vars: Vec<candle_core::Var>,
    mut step_fn: impl FnMut(&mut Rng, usize) -> anyhow::Result<Tensor>,
) -> anyhow::Result<RunSummary> {
    std::fs::create_dir_all(&o.out).with_context(|| o.out.display().to_string())?;
    let mut state = resume_state(o, varmap)?;
    let mut opt = AdamW::new(
        vars,
        ParamsAdamW {
            lr: o.lr,
            weight_decay: o.weight_decay,
            ..Default::default()
        },
    )?;
    let log_path = o.out.join(LOSS_LOG);
    let new_log = !(o.resume && log_path.exists());
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(!new_log)
        .write(true)
        .truncate(new_log)
        .open(&log_path)
        .with_context(|| log_path.display().to_string())?;
    if new_log {
        writeln!(log, "step,seconds,loss,ema_loss,lr")?;
    }
    let bar = if o.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(o.max_steps as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}<{eta_precise}] {bar:30} {pos}/{len} {msg}",
        )
        .expect("valid template"),
    );
    bar.set_prefix(name.to_string());
    bar.set_position(state.step as u64);
    let start = Instant::now();
    let seconds_before = state.seconds;
    let mut last_ckpt = Instant::now();
    let mut rng = Rng(state.rng);
    let mut first_loss = f32::NAN;
    while state.step < o.max_steps {
        if let Some(m) = o.minutes {
            if start.elapsed().as_secs_f64() > m * 60.0 {
                break;
            }
        }
        opt.set_learning_rate(lr_at(o, state.step));
        let loss = step_fn(&mut rng, state.step)?;
        let value = loss.to_scalar::<f32>()?;
        anyhow::ensure!(
            value.is_finite(),
            "{name}: loss became {value} at step {}",
            state.step
        );
        opt.backward_step(&loss)?;
        if first_loss.is_nan() {
            first_loss = value;
        }
        state.ema_loss = if state.step == 0 || state.ema_loss == 0.0 {
            value
        } else {
            0.98 * state.ema_loss + 0.02 * value
        };
        state.last_loss = value;
        state.step += 1;
        state.seconds = seconds_before + start.elapsed().as_secs_f64();
        if state.step % o.log_every == 0 {
            writeln!(
                log,
                "{},{:.1},{:.6},{:.6},{:.3e}",
                state.step,
                state.seconds,
                value,
                state.ema_loss,
                lr_at(o, state.step)
            )?;
            bar.set_message(format!("loss {:.4} (ema {:.4})", value, state.ema_loss));
        }
        bar.set_position(state.step as u64);
        if last_ckpt.elapsed().as_secs_f64() > o.checkpoint_every_secs {
            state.rng = rng.0;
            save_checkpoint(o, varmap, &state)?;
            last_ckpt = Instant::now();
        }
    }
    state.rng = rng.0;
    save_checkpoint(o, varmap, &state)?;
    bar.finish_and_clear();
    Ok(RunSummary {
        steps: state.step,
        seconds: state.seconds,
        first_loss,
        final_ema_loss: state.ema_loss,
        checkpoint: o.out.join(CHECKPOINT),
    })
}

/// Read the loss log back (step, ema loss) — for tests and the model card.
pub fn read_loss_log(dir: &Path) -> anyhow::Result<Vec<(usize, f32)>> {
    let text = std::fs::read_to_string(dir.join(LOSS_LOG))?;
    Ok(text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.first()?.parse().ok()?, f.get(3)?.parse().ok()?))
        })
        .collect())
}
