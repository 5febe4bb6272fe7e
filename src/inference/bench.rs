//! `flexmogen bench`: generation speed and memory of a model on the machine it runs on (random
//! weights are fine: the cost does not depend on the values). Run it in `--release`.

use super::{Conditions, InferenceError, Model, SampleOptions};
use crate::model::amx::{self, Precision};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Frames of the short generation (200).
    pub frames: usize,
    /// Frames of the long generation for the scaling ratio (3,200).
    pub long_frames: usize,
    /// Steps used for the scaling ratio (both lengths).
    pub ratio_steps: usize,
    /// Frames of the peak-memory run (10,000) and its steps.
    pub memory_frames: usize,
    pub memory_steps: usize,
    /// Repetitions of the short timings (the minimum is reported).
    pub repeats: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            frames: 200,
            long_frames: 3200,
            ratio_steps: 10,
            memory_frames: 10_000,
            memory_steps: 5,
            repeats: 3,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub threads: usize,
    /// Load average (1 min) when the bench started: wall times on a busy machine are inflated, the
    /// CPU times (all threads of this process) much less so.
    pub load_average: Option<f64>,
    pub cpu_secs_100_steps: f64,
    pub cpu_secs_default_steps: f64,
    pub cpu_first_preview_secs: f64,
    pub frames: usize,
    /// Generation (sampling with full 3-pass CFG + decode) at 100 steps and at the default
    /// ([`super::settings::DEFAULT_STEPS`]), seconds.
    pub secs_100_steps: f64,
    pub secs_default_steps: f64,
    pub default_steps: u32,
    /// Time to the first preview: conditioning, one guided step and decoding its x̂0, seconds.
    pub first_preview_secs: f64,
    /// time(long_frames) / time(frames) at `ratio_steps` steps.
    pub length_ratio: f64,
    /// The same ratio in CPU time.
    pub cpu_length_ratio: f64,
    pub long_frames: usize,
    /// Regenerating 60 frames in the middle of a 2,000-frame take (inpainting, default steps,
    /// decode included) and generating the whole take, seconds.
    pub secs_regenerate_60_of_2000: f64,
    pub secs_generate_2000: f64,
    /// VmHWM after generating `memory_frames` frames (bytes; None where /proc is missing).
    pub peak_rss_bytes: Option<u64>,
    pub memory_frames: usize,
    /// The linear layers' precision everything above ran at ([`Model::precision`]).
    pub precision: &'static str,
    /// `frames` at the default steps under each precision this CPU runs, one after the other (wall
    /// seconds, minimum of the repeats): f32 alone without AMX.
    pub secs_default_by_precision: Vec<(&'static str, f64)>,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "threads: {}, load average at start: {}",
            self.threads,
            self.load_average.map_or("?".into(), |l| format!("{l:.2}"))
        )?;
        writeln!(
            f,
            "{} frames x 100 steps (3-pass CFG + decode): {:.3} s wall, {:.3} s cpu",
            self.frames, self.secs_100_steps, self.cpu_secs_100_steps
        )?;
        writeln!(
            f,
            "{} frames x {} steps (the default): {:.3} s wall, {:.3} s cpu ({:.1}x faster than 100)",
            self.frames,
            self.default_steps,
            self.secs_default_steps,
            self.cpu_secs_default_steps,
            self.secs_100_steps / self.secs_default_steps
        )?;
        writeln!(
            f,
            "first preview (first step + decode): {:.1} ms wall, {:.1} ms cpu",
            self.first_preview_secs * 1e3,
            self.cpu_first_preview_secs * 1e3
        )?;
        writeln!(
            f,
            "time({} frames) / time({} frames): {:.2} wall, {:.2} cpu",
            self.long_frames, self.frames, self.length_ratio, self.cpu_length_ratio
        )?;
        writeln!(
            f,
            "regenerate 60 of 2000 frames: {:.3} s wall; all 2000: {:.3} s ({:.0} % of the full time)",
            self.secs_regenerate_60_of_2000,
            self.secs_generate_2000,
            100.0 * self.secs_regenerate_60_of_2000 / self.secs_generate_2000
        )?;
        writeln!(f, "linear layers: {}", self.precision)?;
        if let Some(&(_, f32_secs)) = self.secs_default_by_precision.first() {
            for (p, secs) in &self.secs_default_by_precision {
                writeln!(
                    f,
                    "  {} frames x {} steps with {p} products: {:.3} s wall ({:.2}x f32)",
                    self.frames,
                    self.default_steps,
                    secs,
                    f32_secs / secs
                )?;
            }
        }
        match self.peak_rss_bytes {
            Some(b) => writeln!(
                f,
                "peak memory (VmHWM) after {} frames: {:.0} MiB",
                self.memory_frames,
                b as f64 / (1 << 20) as f64
            ),
            None => writeln!(f, "peak memory: unavailable"),
        }
    }
}

/// VmHWM (peak resident set) of this process, from /proc/self/status.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// CPU time (user + system, all threads) of this process in seconds, from /proc/self/stat
/// (clock ticks assumed 100 Hz, as on Linux x86-64).
pub fn cpu_secs() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    let f: Vec<&str> = s
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// The 1-minute load average (benchmarks report it: timings on a busy machine are inflated).
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Conditions with text and style on every token (so all three CFG rows run).
pub fn full_conditions(model: &Model, frames: usize) -> Conditions {
    let mut c = model.conditions(frames);
    let n = c.tokens;
    let text: Vec<f32> = (0..c.text_dim).map(|i| ((i as f32) * 0.37).sin()).collect();
    let style: Vec<f32> = (0..c.style_dim)
        .map(|i| ((i as f32) * 0.11).cos())
        .collect();
    c.set_text(0..n, &text);
    c.set_style(0..n, &style);
    c
}

/// (wall, cpu) seconds of one generation.
fn time_generate(model: &Model, frames: usize, steps: usize) -> Result<(f64, f64), InferenceError> {
    let cond = full_conditions(model, frames);
    let mut opts = SampleOptions::default();
    opts.ddim.steps = steps;
    let (t, c) = (Instant::now(), cpu_secs());
    model.generate(&cond, frames, &opts, &mut |_| {}, &|| false)?;
    Ok((t.elapsed().as_secs_f64(), cpu_secs() - c))
}

/// A 2,000-frame take at the default steps, then frames 970..1030 of it regenerated by inpainting
/// (as the app does after an edit there), each decoded: wall seconds of the regeneration and of the
/// take.
fn regenerate_times(model: &Model) -> Result<(f64, f64), InferenceError> {
    let frames = 2000;
    let cond = full_conditions(model, frames);
    let opts = SampleOptions::default();
    let t = Instant::now();
    let prev = model.sample_inpaint(&cond, &opts, None, &mut |_| {}, &|| false)?;
    model.decode(&prev, frames, opts.decode_chunk_tokens)?;
    let full = t.elapsed().as_secs_f64();
    let fpt = model.config.frames_per_token;
    let keep: Vec<bool> = (0..cond.tokens)
        .map(|k| !(970 / fpt..1030usize.div_ceil(fpt)).contains(&k))
        .collect();
    let ip = super::Inpaint {
        latent: &prev,
        keep: &keep,
    };
    let t = Instant::now();
    let z = model.sample_inpaint(&cond, &opts, Some(&ip), &mut |_| {}, &|| false)?;
    model.decode(&z, frames, opts.decode_chunk_tokens)?;
    Ok((t.elapsed().as_secs_f64(), full))
}

pub fn run(model: &Model, opts: &BenchOptions) -> Result<BenchReport, InferenceError> {
    let load = load_average();
    let reps = opts.repeats.max(1);
    // Minimum wall and minimum CPU over the repeats.
    let best = |frames, steps| -> Result<(f64, f64), InferenceError> {
        let mut b = (f64::INFINITY, f64::INFINITY);
        for _ in 0..reps {
            let (w, c) = time_generate(model, frames, steps)?;
            b = (b.0.min(w), b.1.min(c));
        }
        Ok(b)
    };
    time_generate(model, opts.frames, 2)?; // warm-up
    let secs_100 = best(opts.frames, 100)?;
    let default_steps = super::settings::DEFAULT_STEPS;
    let secs_default = best(opts.frames, default_steps as usize)?;

    let mut first = f64::INFINITY;
    // CPU time of the first preview is below the tick resolution: average over many.
    let mut first_cpu = 0.0;
    let first_reps = 5 * reps;
    for _ in 0..first_reps {
        let c0 = cpu_secs();
        let cond = full_conditions(model, opts.frames);
        let mut sopts = SampleOptions::default();
        sopts.ddim.steps = 100;
        let t = Instant::now();
        let at = std::cell::Cell::new(None);
        let r = model.sample(
            &cond,
            &sopts,
            &mut |s| {
                if s.step == 0 {
                    let _ = model.decode_preview(s.x0);
                    at.set(Some(t.elapsed().as_secs_f64()));
                }
            },
            &|| at.get().is_some(),
        );
        match r {
            Err(InferenceError::Cancelled) | Ok(_) => {}
            Err(e) => return Err(e),
        }
        first = first.min(at.get().unwrap_or(f64::INFINITY));
        first_cpu += cpu_secs() - c0;
    }

    let short = best(opts.frames, opts.ratio_steps)?;
    // The same estimator (minimum of the repeats) for both lengths.
    let long = best(opts.long_frames, opts.ratio_steps)?;
    let (secs_regen, secs_2000) = regenerate_times(model)?;
    time_generate(model, opts.memory_frames, opts.memory_steps)?;
    let precision = model.precision();
    let mut by_precision = Vec::new();
    let all = [Precision::F32, Precision::Bf16x3, Precision::Bf16];
    let mut m = model.clone();
    for p in if amx::available() {
        &all[..]
    } else {
        &all[..1]
    } {
        m.set_precision(*p);
        time_generate(&m, opts.frames, 2)?; // builds the shards, packs the tiles
        let mut b = f64::INFINITY;
        for _ in 0..reps {
            b = b.min(time_generate(&m, opts.frames, default_steps as usize)?.0);
        }
        by_precision.push((p.name(), b));
    }
    Ok(BenchReport {
        secs_regenerate_60_of_2000: secs_regen,
        secs_generate_2000: secs_2000,
        threads: super::compute_threads(),
        load_average: load,
        cpu_secs_100_steps: secs_100.1,
        cpu_secs_default_steps: secs_default.1,
        cpu_first_preview_secs: first_cpu / first_reps as f64,
        frames: opts.frames,
        secs_100_steps: secs_100.0,
        secs_default_steps: secs_default.0,
        default_steps,
        first_preview_secs: first,
        length_ratio: long.0 / short.0,
        cpu_length_ratio: long.1 / short.1,
        long_frames: opts.long_frames,
        peak_rss_bytes: peak_rss_bytes(),
        memory_frames: opts.memory_frames,
        precision: precision.name(),
        secs_default_by_precision: by_precision,
    })
}
