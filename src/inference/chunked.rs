//! Denoiser evaluation over any length in chunks (DESIGN.md "Long sequences").
//!
//! With L layers of ±K attention a token's output depends on the inputs within L·K tokens, and the
//! error a chunk edge causes (missing neighbours) moves inward by K per layer, so a chunk's core is
//! exact when it is padded by a halo of L·K real tokens on each side. Everything else is per token
//! (projections, MLPs, time embedding) and the GPE is computed once from the full sequence and sliced
//! with the other conditions, so chunked and full passes agree up to float rounding while memory is
//! bounded by chunk + 2·halo tokens.

use super::diffusion::{Guidance, X0Predictor};
use super::sharded::{forward_sharded, Shards};
use super::{Conditions, InferenceError};
use crate::model::attention::BandPlan;
use crate::model::denoiser::{Denoiser, Prepared};
use candle_core::{Device, Result, Tensor};
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// Which conditions a CFG row keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    pub text: bool,
    pub style: bool,
}

/// The layers cut into per-thread shards with their thread count, built on first use and shared by
/// every generation of one model ([`super::Model`] keeps one): a shard's layers are copies of the
/// weights, and on AMX CPUs they pack their tiles on first use, which should happen once.
pub type ShardCache = std::sync::Arc<OnceLock<Option<(usize, Shards)>>>;

/// Band plans by sequence length, reused across steps (and shared by the worker threads of a step),
/// and the layers' shards.
#[derive(Default)]
pub struct PlanCache {
    plans: Mutex<HashMap<usize, BandPlan>>,
    shards: ShardCache,
}

impl PlanCache {
    /// No plans yet; the shards from (and built into) `shards`.
    pub fn with_shards(shards: ShardCache) -> PlanCache {
        PlanCache {
            plans: Mutex::default(),
            shards,
        }
    }

    fn get(&self, den: &Denoiser, n: usize, dev: &Device) -> Result<BandPlan> {
        let mut plans = self.plans.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = plans.get(&n) {
            return Ok(p.clone());
        }
        let p = den.plan(n, None, dev)?;
        plans.insert(n, p.clone());
        Ok(p)
    }

    /// The layers split `threads` ways (`None`: they cannot be, or a build failed: the caller falls
    /// back to splitting rows and tokens). Built once; a later call with another thread count gets
    /// `None`.
    fn shards(&self, den: &Denoiser, threads: usize) -> Option<&Shards> {
        let s = self.shards.get_or_init(|| {
            Shards::new(den, threads)
                .ok()
                .flatten()
                .map(|s| (threads, s))
        });
        match s {
            Some((t, s)) if *t == threads => Some(s),
            _ => None,
        }
    }
}

/// The CFG rows in batch order, `[G(∅,∅), G(c,∅)?, G(∅,s)? or G(c,s)?]` (the order
/// [`Guidance::combine`] reads; the style row keeps the text when `style_given_text`).
pub fn cfg_rows(has_content: bool, has_style: bool, style_given_text: bool) -> Vec<Row> {
    let mut rows = vec![Row {
        text: false,
        style: false,
    }];
    if has_content {
        rows.push(Row {
            text: true,
            style: false,
        });
    }
    if has_style {
        rows.push(Row {
            text: has_content && style_given_text,
            style: true,
        });
    }
    rows
}

/// The raw per-row inputs of [`Denoiser::prepare`] for one batch of CFG rows.
#[derive(Clone, Debug)]
pub struct RowInputs {
    /// `(R, N, text_dim)`: the sequence's text embeddings, the same in every row.
    pub text: Tensor,
    /// `(R, N)`: 1 where the token has text and the row keeps text.
    pub text_mask: Tensor,
    /// `((R, N, style_dim) codes, (R, N) mask)`; `None` when no row has style anywhere.
    pub style: Option<(Tensor, Tensor)>,
    /// `(1, N)` GPE of the full sequence.
    pub gpe: Tensor,
}

impl RowInputs {
    pub fn new(
        den: &Denoiser,
        cond: &Conditions,
        rows: &[Row],
        dev: &Device,
    ) -> std::result::Result<Self, InferenceError> {
        let n = cond.tokens;
        let r = rows.len();
        let mut text = Vec::with_capacity(r * cond.text.len());
        let mut tmask = Vec::with_capacity(r * n);
        let mut style = Vec::with_capacity(r * cond.style.len());
        let mut smask = Vec::with_capacity(r * n);
        for row in rows {
            text.extend_from_slice(&cond.text);
            tmask.extend(cond.has_text.iter().map(|&h| (h && row.text) as u8 as f32));
            style.extend_from_slice(&cond.style);
            smask.extend(
                cond.has_style
                    .iter()
                    .map(|&h| (h && row.style) as u8 as f32),
            );
        }
        let any_style = smask.iter().any(|&m| m > 0.0);
        let style = if any_style {
            Some((
                Tensor::from_vec(style, (r, n, cond.style_dim), dev)?,
                Tensor::from_vec(smask, (r, n), dev)?,
            ))
        } else {
            None
        };
        Ok(RowInputs {
            text: Tensor::from_vec(text, (r, n, cond.text_dim), dev)?,
            text_mask: Tensor::from_vec(tmask, (r, n), dev)?,
            style,
            gpe: den.gpe_tensor(n, 0, n, dev)?,
        })
    }

    pub fn prepare(&self, den: &Denoiser) -> Result<Prepared> {
        den.prepare(
            &self.text,
            &self.text_mask,
            self.style.as_ref().map(|(s, m)| (s, m)),
            &self.gpe,
        )
    }
}

/// Builds the step-independent inputs for the given rows (one batch row each) of `cond`.
pub fn prepare_rows(
    den: &Denoiser,
    cond: &Conditions,
    rows: &[Row],
    dev: &Device,
) -> std::result::Result<Prepared, InferenceError> {
    Ok(RowInputs::new(den, cond, rows, dev)?.prepare(den)?)
}

/// `(core start, core end, input start, input end)` of one chunk of the sequence.
pub type Span = (usize, usize, usize, usize);

/// `k` balanced chunks of `n` tokens, each read with `halo` tokens either side.
fn spans(n: usize, k: usize, halo: usize) -> Vec<Span> {
    if k <= 1 {
        return vec![(0, n, 0, n)];
    }
    let core = n.div_ceil(k);
    (0..k)
        .map(|i| {
            let (s, e) = (i * core, ((i + 1) * core).min(n));
            (s, e, s.saturating_sub(halo), (e + halo).min(n))
        })
        .filter(|&(s, e, _, _)| s < e)
        .collect()
}

/// The chunk count that memory requires: at least `n / chunk` chunks.
fn min_chunks(n: usize, halo: usize, chunk: Option<usize>) -> usize {
    match chunk {
        Some(c) if n > c + 2 * halo => n.div_ceil(c.max(1)),
        _ => 1,
    }
}

/// A unit's fixed cost (op dispatch, packing the weights) in token-rows, so ties go to fewer units.
const UNIT_COST: usize = 8;

/// Extra work of splitting every layer over the threads instead ([`super::sharded`]), as a share
/// of the ideal `work / threads`: layer norms and residual sums repeated on every thread, two
/// barriers per layer, narrower matrix products (measured on 2 cores: `flexmogen bench`).
const SHARD_OVERHEAD: f64 = 0.2;

/// Splits one step into chunks × row groups for `threads` threads: the split whose largest thread
/// load (rows × tokens read, halos included, placed largest first on the least loaded thread) is
/// smallest. At least `n / chunk` chunks (the memory bound). Short sequences split their CFG rows
/// (a halo would cost more than the chunk); long ones split their tokens, which balances 3 rows
/// over 2 threads where a row split cannot. Returns the spans and the row groups `(start, len)`.
pub fn split_work(
    n: usize,
    rows: usize,
    halo: usize,
    chunk: Option<usize>,
    threads: usize,
) -> (Vec<Span>, Vec<(usize, usize)>) {
    let (_, sp, groups) = best_units(n, rows, halo, chunk, threads);
    (sp, groups)
}

/// Whether splitting each layer over the threads beats the best split into units ([`split_work`]).
pub fn prefer_sharded(
    n: usize,
    rows: usize,
    halo: usize,
    chunk: Option<usize>,
    threads: usize,
) -> bool {
    let (units, _, _) = best_units(n, rows, halo, chunk, threads);
    sharded_beats(units, n, rows, halo, chunk, threads)
}

/// Whether the layer split's cost (the memory chunks' work shared evenly, plus
/// [`SHARD_OVERHEAD`]) is below `units`, the best unit split's makespan.
fn sharded_beats(
    units: usize,
    n: usize,
    rows: usize,
    halo: usize,
    chunk: Option<usize>,
    threads: usize,
) -> bool {
    if threads < 2 {
        return false;
    }
    let k = min_chunks(n, halo, chunk);
    let work: usize = spans(n, k, halo)
        .iter()
        .map(|&(_, _, a, b)| (b - a) * rows.max(1) + UNIT_COST)
        .sum();
    (work as f64 / threads as f64) * (1.0 + SHARD_OVERHEAD) < units as f64
}

/// `FLEXMOGEN_SPLIT=layers` or `units` forces one way of spreading a step over the threads (to
/// measure both; `flexmogen bench`), read once.
fn forced_split() -> Option<bool> {
    static MODE: OnceLock<Option<bool>> = OnceLock::new();
    *MODE.get_or_init(|| match std::env::var("FLEXMOGEN_SPLIT").as_deref() {
        Ok("layers") => Some(true),
        Ok("units") => Some(false),
        _ => None,
    })
}

/// [`split_work`] with its makespan.
fn best_units(
    n: usize,
    rows: usize,
    halo: usize,
    chunk: Option<usize>,
    threads: usize,
) -> (usize, Vec<Span>, Vec<(usize, usize)>) {
    let min_k = min_chunks(n, halo, chunk);
    let rows = rows.max(1);
    let mut best: Option<(usize, Vec<Span>, usize)> = None;
    let max_k = if threads > 1 {
        min_k + 2 * threads
    } else {
        min_k
    };
    for k in min_k..=max_k {
        let sp = spans(n, k, halo);
        for g in 1..=rows.min(threads) {
            let mut costs: Vec<usize> = sp
                .iter()
                .flat_map(|&(_, _, a, b)| {
                    (0..g).map(move |j| (b - a) * group_len(rows, g, j) + UNIT_COST)
                })
                .collect();
            costs.sort_unstable_by(|a, b| b.cmp(a));
            let mut load = vec![0usize; threads.min(costs.len()).max(1)];
            for c in costs {
                let i = (0..load.len()).min_by_key(|&i| load[i]).unwrap_or(0);
                load[i] += c;
            }
            let makespan = load.into_iter().max().unwrap_or(0);
            if best.as_ref().is_none_or(|(m, _, _)| makespan < *m) {
                best = Some((makespan, sp.clone(), g));
            }
        }
    }
    let (m, sp, g) = best.unwrap_or_else(|| (0, spans(n, min_k, halo), 1));
    let groups = (0..g)
        .map(|j| {
            let start: usize = (0..j).map(|i| group_len(rows, g, i)).sum();
            (start, group_len(rows, g, j))
        })
        .collect();
    (m, sp, groups)
}

/// Rows in group `j` of `rows` split into `g` groups as evenly as possible, larger groups first.
fn group_len(rows: usize, g: usize, j: usize) -> usize {
    rows / g + (j < rows % g) as usize
}

/// Denoiser over all rows of `prep` for latent `z` `(1 or R, N, C)` at step `t`, in cores of `chunk`
/// tokens with a halo of `layers × window` tokens (`None`, or a sequence that fits, = one pass).
///
/// The work is cut into units (a chunk × a group of CFG rows) that `threads` threads evaluate at
/// once. Units are independent, so the result does not depend on `threads`. At our sizes (3 rows of
/// 50–250 tokens, width 256) one matrix product is too small to split well: on 2 cores gemm's own
/// threading was slower than one thread, while one thread per unit keeps both cores busy
/// (`flexmogen bench`, benches/README.md).
pub fn forward_chunked(
    den: &Denoiser,
    z: &Tensor,
    t: usize,
    prep: &Prepared,
    chunk: Option<usize>,
    plans: &PlanCache,
    threads: usize,
) -> Result<Tensor> {
    let (zr, n, _) = z.dims3()?;
    let rows = prep.cond.dim(0)?;
    let dev = z.device();
    let tt = Tensor::new(&[t as f32], dev)?;
    let halo = den.layers.len() * den.window;
    // One search for the best unit split serves both the choice and, if units win, the split.
    let (makespan, unit_spans, group_rows) = best_units(n, rows, halo, chunk, threads.max(1));
    let layers =
        forced_split().unwrap_or_else(|| sharded_beats(makespan, n, rows, halo, chunk, threads));
    let sharded = if layers {
        plans.shards(den, threads)
    } else {
        None
    };
    if let Some(shards) = sharded {
        // Memory chunks one after the other, each over all rows with every layer split.
        let outs = spans(n, min_chunks(n, halo, chunk), halo)
            .into_iter()
            .map(|(s, e, a, b)| {
                let zc = z.narrow(1, a, b - a)?;
                let plan = plans.get(den, b - a, dev)?;
                forward_sharded(den, shards, &zc, &tt, &prep.narrow(a, b - a)?, &plan)?.narrow(
                    1,
                    s - a,
                    e - s,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        return Tensor::cat(&outs, 1);
    }
    let groups = group_rows.len();
    let units: Vec<(usize, usize)> = (0..unit_spans.len())
        .flat_map(|c| (0..groups).map(move |g| (c, g)))
        .collect();
    let eval = |&(c, g): &(usize, usize)| -> Result<Tensor> {
        let (s, e, a, b) = unit_spans[c];
        let (r0, nr) = group_rows[g];
        let zc = z.narrow(1, a, b - a)?;
        let zc = if zr == 1 { zc } else { zc.narrow(0, r0, nr)? };
        let pc = prep.narrow(a, b - a)?.narrow_rows(r0, nr)?;
        let plan = plans.get(den, b - a, dev)?;
        den.forward_prepared(&zc, &tt, &pc, &plan)?
            .narrow(1, s - a, e - s)
    };
    let outs: Vec<Tensor> = if units.len() == 1 || threads <= 1 {
        units.iter().map(eval).collect::<Result<_>>()?
    } else {
        let next = AtomicUsize::new(0);
        let slots: Vec<Mutex<Option<Result<Tensor>>>> =
            units.iter().map(|_| Mutex::new(None)).collect();
        std::thread::scope(|scope| {
            for _ in 0..threads.min(units.len()) {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(u) = units.get(i) else { break };
                    let y = eval(u);
                    *slots[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(y);
                });
            }
        });
        slots
            .into_iter()
            .map(|s| {
                s.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .unwrap_or_else(|| Err(candle_core::Error::Msg("denoiser unit not run".into())))
            })
            .collect::<Result<_>>()?
    };
    // Units are chunk-major: rows of a chunk side by side, then chunks along the sequence (`cat` of
    // one tensor returns it as it is).
    let per_chunk: Vec<Tensor> = outs
        .chunks(groups)
        .map(|g| Tensor::cat(g, 0))
        .collect::<Result<_>>()?;
    Tensor::cat(&per_chunk, 1)
}

/// The denoiser with classifier-free guidance over conditions `cond`, as an [`X0Predictor`]. The CFG
/// passes run as one batch: rows `[G(∅,∅), G(c,∅), G(∅,s) or G(c,s)]` ([`Guidance::style_given_text`]);
/// a row whose weight is 0 or whose condition is absent everywhere is left out (its term is zero).
pub struct GuidedDenoiser<'a> {
    den: &'a Denoiser,
    prep: Prepared,
    has_content: bool,
    has_style: bool,
    guidance: Guidance,
    chunk: Option<usize>,
    plans: PlanCache,
    threads: usize,
    /// Inpainting: the tokens being regenerated and the latent pinned everywhere else. Only they
    /// and a halo of `layers × window` tokens each side are evaluated, since nothing farther reaches
    /// them and every other token's x̂0 is the pinned latent anyway.
    active: Option<(std::ops::Range<usize>, Tensor)>,
}

impl<'a> GuidedDenoiser<'a> {
    pub fn new(
        den: &'a Denoiser,
        cond: &Conditions,
        guidance: Guidance,
        chunk: Option<usize>,
        dev: &Device,
    ) -> std::result::Result<Self, InferenceError> {
        let has_content = guidance.w_content != 0.0 && cond.has_text.iter().any(|&h| h);
        let has_style = guidance.w_style != 0.0 && cond.has_style.iter().any(|&h| h);
        Ok(Self {
            den,
            prep: prepare_rows(
                den,
                cond,
                &cfg_rows(has_content, has_style, guidance.style_given_text),
                dev,
            )?,
            has_content,
            has_style,
            guidance,
            chunk,
            plans: PlanCache::default(),
            threads: super::compute_threads(),
            active: None,
        })
    }

    /// Evaluate only around `tokens` (inpainting: the rest is pinned to `pinned`, `(1, N, C)`).
    pub fn with_active(mut self, tokens: std::ops::Range<usize>, pinned: Tensor) -> Self {
        self.active = Some((tokens, pinned));
        self
    }

    /// Take the layers' shards from (and build them into) `cache`, shared across generations.
    pub fn with_shard_cache(mut self, cache: ShardCache) -> Self {
        self.plans = PlanCache::with_shards(cache);
        self
    }

    /// Spread each step over `threads` threads (default [`super::compute_threads`]; 1 = one pass
    /// over all rows when the sequence fits one chunk).
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// Number of batch rows each step evaluates (1–3).
    pub fn rows(&self) -> usize {
        1 + self.has_content as usize + self.has_style as usize
    }
}

impl X0Predictor for GuidedDenoiser<'_> {
    fn predict_x0(&self, z_t: &Tensor, t: usize) -> std::result::Result<Tensor, InferenceError> {
        let n = z_t.dim(1)?;
        if let Some((r, pinned)) = &self.active {
            let halo = self.den.layers.len() * self.den.window;
            let (a, b) = (r.start.saturating_sub(halo), (r.end + halo).min(n));
            if b > a && b - a < n {
                let rows = forward_chunked(
                    self.den,
                    &z_t.narrow(1, a, b - a)?,
                    t,
                    &self.prep.narrow(a, b - a)?,
                    self.chunk,
                    &self.plans,
                    self.threads,
                )?;
                let x = self
                    .guidance
                    .combine(&rows, self.has_content, self.has_style)?;
                let parts = [pinned.narrow(1, 0, a)?, x, pinned.narrow(1, b, n - b)?];
                return Ok(Tensor::cat(&parts, 1)?);
            }
        }
        let rows = forward_chunked(
            self.den,
            z_t,
            t,
            &self.prep,
            self.chunk,
            &self.plans,
            self.threads,
        )?;
        Ok(self
            .guidance
            .combine(&rows, self.has_content, self.has_style)?)
    }
}
