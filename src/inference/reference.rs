//! `flexmogen bench --reference-dump DIR`: one denoiser forward's inputs and output, and its speed,
//! for the independent PyTorch reference in `benches/torch_reference.py` (see `benches/README.md`).
//!
//! The batch is what one sampling step evaluates: the three CFG rows `[G(∅,∅), G(c,∅), G(∅,s)]` built
//! by the sampler's own [`RowInputs`] from real conditions (two prompts through the text encoder,
//! a style code from the style encoder on a shipped reference clip), with masks that are neither all
//! ones nor all zeros so the null-text and masked-SAM paths are exercised. `z_t` is seeded noise and
//! the step fixed. Written files:
//!
//! * `inputs.safetensors`: `z_t (1, N, C)` (shared by the rows, as in CFG), `t (1,)`,
//!   `text (3, N, 384)`, `text_mask (3, N)`, `style (3, N, 384)`, `style_mask (3, N)`, `gpe (1, N)`.
//!   There is no key mask: sampling runs unpadded sequences.
//! * `output.safetensors`: `x0 (3, N, C)` from [`Denoiser::forward_prepared`], and `cond (3, N, d)`
//!   from [`Denoiser::prepare`] (to tell a mismatch in the conditioning from one in the layers).
//! * `candle_timing.json`: medians of `repeats` timed forwards after warm-up, see [`Timing`].

use super::bench::cpu_secs;
use super::chunked::{cfg_rows, forward_chunked, PlanCache, RowInputs, ShardCache};
use super::{Conditions, Model};
use crate::model::denoiser::Prepared;
use crate::model::text::TextEncoder;
use crate::model::SeededRng;
use candle_core::Tensor;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct DumpOptions {
    /// Frames of the sequence (256 = 64 latent tokens).
    pub frames: usize,
    /// The training step of `z_t`.
    pub t: usize,
    /// Seed of `z_t`.
    pub seed: u64,
    /// Untimed forwards before timing.
    pub warmup: usize,
    /// Timed forwards (the median is reported).
    pub repeats: usize,
    /// Style reference clip (BVH).
    pub style_clip: PathBuf,
    /// Prompts: the first on tokens `[0, N/2)`, the second on `[N/2, N − N/8)`, none after.
    pub prompts: [String; 2],
}

impl DumpOptions {
    /// The defaults, with the style clip `ASSETS/styles/elderly.bvh`.
    pub fn with_assets(assets: &Path) -> Self {
        DumpOptions {
            frames: 256,
            t: 500,
            seed: 7,
            warmup: 3,
            repeats: 20,
            style_clip: assets.join("styles").join("elderly.bvh"),
            prompts: [
                "a person walks forward".into(),
                "a person jumps up and down".into(),
            ],
        }
    }
}

/// What `candle_timing.json` holds. Wall times are per forward in milliseconds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Timing {
    pub threads: usize,
    /// 1-minute load average before timing (other work on the machine inflates wall times).
    pub load_average: Option<f64>,
    pub rows: usize,
    pub tokens: usize,
    pub frames: usize,
    pub t: usize,
    pub warmup: usize,
    pub repeats: usize,
    /// One step as the sampler runs it ([`forward_chunked`] over `threads` threads) with the
    /// conditions and band plans prepared once.
    pub step_ms_median: f64,
    pub step_ms: Vec<f64>,
    /// Process CPU time (all threads) over the timed steps, per step (10 ms tick resolution overall).
    pub step_cpu_ms_mean: f64,
    /// Prepare + band plan + step, from the raw inputs (`Denoiser::forward`'s work).
    pub full_ms_median: f64,
    pub prompts: [String; 2],
    pub style_clip: String,
    pub model: String,
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Real conditions for `frames` frames: text and style codes from the model's own encoders.
fn conditions(
    model: &Model,
    text: &mut TextEncoder,
    opts: &DumpOptions,
) -> anyhow::Result<Conditions> {
    let mut c = model.conditions(opts.frames);
    let n = c.tokens;
    let e = text.encode(&[opts.prompts[0].as_str(), opts.prompts[1].as_str()])?;
    c.set_text(0..n / 2, &e[0]);
    c.set_text(n / 2..n - n / 8, &e[1]);
    let path = &opts.style_clip;
    let clip = crate::io::bvh::read_file(path)?;
    let r = crate::io::retarget::retarget(path, &clip.motion)?;
    let f = crate::motion::features::encode(&r.motion)
        .map_err(|e| anyhow::anyhow!("{}: feature encoding: {e}", path.display()))?;
    let code = model.encode_style(&f)?;
    c.set_style(n / 8..n, &code);
    Ok(c)
}

/// Writes the dump to `dir` (created if missing) and returns the timing it wrote.
pub fn dump(
    model: &Model,
    text: &mut TextEncoder,
    model_name: &str,
    dir: &Path,
    opts: &DumpOptions,
) -> anyhow::Result<Timing> {
    let dev = &model.device;
    let den = &model.nets.denoiser;
    let cond = conditions(model, text, opts)?;
    let n = cond.tokens;
    let inputs = RowInputs::new(den, &cond, &cfg_rows(true, true, false), dev)?;
    let (style, style_mask) = inputs
        .style
        .clone()
        .ok_or_else(|| anyhow::anyhow!("the style row has no style"))?;
    let z = SeededRng::new(opts.seed).randn(&[1, n, model.config.latent_dim()], dev)?;
    let t = Tensor::new(&[opts.t as f32], dev)?;

    let prep = inputs.prepare(den)?;
    let plan = den.plan(n, None, dev)?;
    let x0 = den.forward_prepared(&z, &t, &prep, &plan)?;

    std::fs::create_dir_all(dir)?;
    let tensors: HashMap<String, Tensor> = [
        ("z_t", z.clone()),
        ("t", t.clone()),
        ("text", inputs.text.clone()),
        ("text_mask", inputs.text_mask.clone()),
        ("style", style),
        ("style_mask", style_mask),
        ("gpe", inputs.gpe.clone()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    candle_core::safetensors::save(&tensors, dir.join("inputs.safetensors"))?;
    let out: HashMap<String, Tensor> = [("x0".to_string(), x0), ("cond".to_string(), prep.cond)]
        .into_iter()
        .collect();
    candle_core::safetensors::save(&out, dir.join("output.safetensors"))?;

    // Timing: the step alone, then the whole forward from the raw inputs.
    // The sampler's step: the CFG rows spread over the cores (`forward_chunked`).
    let prep = inputs.prepare(den)?;
    let threads = super::compute_threads();
    let shards = ShardCache::default();
    let plans = PlanCache::with_shards(shards.clone());
    let step = |prep: &Prepared| forward_chunked(den, &z, opts.t, prep, None, &plans, threads);
    for _ in 0..opts.warmup {
        step(&prep)?;
    }
    let load_average = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok());
    let reps = opts.repeats.max(1);
    let mut step_ms = Vec::with_capacity(reps);
    let c0 = cpu_secs();
    for _ in 0..reps {
        let s = Instant::now();
        step(&prep)?;
        step_ms.push(s.elapsed().as_secs_f64() * 1e3);
    }
    let step_cpu_ms_mean = (cpu_secs() - c0) * 1e3 / reps as f64;
    let mut full_ms = Vec::with_capacity(reps);
    for _ in 0..reps {
        let s = Instant::now();
        let prep = inputs.prepare(den)?;
        // A new generation's work: conditions and band plans, with the model's layer shards.
        let plans = PlanCache::with_shards(shards.clone());
        forward_chunked(den, &z, opts.t, &prep, None, &plans, threads)?;
        full_ms.push(s.elapsed().as_secs_f64() * 1e3);
    }
    let timing = Timing {
        threads,
        load_average,
        rows: 3,
        tokens: n,
        frames: opts.frames,
        t: opts.t,
        warmup: opts.warmup,
        repeats: reps,
        step_ms_median: median(&step_ms),
        step_ms,
        step_cpu_ms_mean,
        full_ms_median: median(&full_ms),
        prompts: opts.prompts.clone(),
        style_clip: opts.style_clip.display().to_string(),
        model: model_name.to_string(),
    };
    std::fs::write(
        dir.join("candle_timing.json"),
        serde_json::to_string_pretty(&timing)?,
    )?;
    Ok(timing)
}
