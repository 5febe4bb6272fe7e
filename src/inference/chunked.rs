//! Denoiser evaluation over any length in chunks (DESIGN.md "Long sequences").
//!
//! With L layers of ±K attention a token's output depends on the inputs within L·K tokens, and the
//! error a chunk edge causes (missing neighbours) moves inward by K per layer, so a chunk's core is
//! exact when it is padded by a halo of L·K real tokens on each side. Everything else is per token
//! (projections, MLPs, time embedding) and the GPE is computed once from the full sequence and sliced
//! with the other conditions, so chunked and full passes agree up to float rounding while memory is
//! bounded by chunk + 2·halo tokens.

use super::attention::BandPlan;
use super::denoiser::{Denoiser, Prepared};
use super::diffusion::{Guidance, X0Predictor};
use super::{Conditions, InferenceError};
use candle_core::{Device, Result, Tensor};
use std::cell::RefCell;
use std::collections::HashMap;

/// Which conditions a CFG row keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    pub text: bool,
    pub style: bool,
}

/// Band plans by sequence length, reused across steps.
#[derive(Default)]
pub struct PlanCache {
    plans: RefCell<HashMap<usize, BandPlan>>,
}

impl PlanCache {
    fn get(&self, den: &Denoiser, n: usize, dev: &Device) -> Result<BandPlan> {
        if let Some(p) = self.plans.borrow().get(&n) {
            return Ok(p.clone());
        }
        let p = den.plan(n, None, dev)?;
        self.plans.borrow_mut().insert(n, p.clone());
        Ok(p)
    }
}

/// The CFG rows in batch order, `[G(∅,∅), G(c,∅)?, G(∅,s)?]` (the order [`Guidance::combine`] reads).
pub fn cfg_rows(has_content: bool, has_style: bool) -> Vec<Row> {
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
            text: false,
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

/// Denoiser over all rows of `prep` for latent `z` `(1 or R, N, C)` at step `t`, in cores of `chunk`
/// tokens with a halo of `layers × window` tokens (`None`, or a sequence that fits, = one pass).
pub fn forward_chunked(
    den: &Denoiser,
    z: &Tensor,
    t: usize,
    prep: &Prepared,
    chunk: Option<usize>,
    plans: &PlanCache,
) -> Result<Tensor> {
    let (_, n, _) = z.dims3()?;
    let dev = z.device();
    let tt = Tensor::new(&[t as f32], dev)?;
    let halo = den.layers.len() * den.window;
    let chunk = match chunk {
        Some(c) if n > c + 2 * halo => c.max(1),
        _ => {
            let plan = plans.get(den, n, dev)?;
            return den.forward_prepared(z, &tt, prep, &plan);
        }
    };
    // Balanced cores: as many chunks as needed, all about the same length.
    let k = n.div_ceil(chunk);
    let core = n.div_ceil(k);
    let mut outs = Vec::with_capacity(k);
    let mut s = 0;
    while s < n {
        let e = (s + core).min(n);
        let a = s.saturating_sub(halo);
        let b = (e + halo).min(n);
        let plan = plans.get(den, b - a, dev)?;
        let y =
            den.forward_prepared(&z.narrow(1, a, b - a)?, &tt, &prep.narrow(a, b - a)?, &plan)?;
        outs.push(y.narrow(1, s - a, e - s)?);
        s = e;
    }
    Tensor::cat(&outs, 1)
}

/// The denoiser with classifier-free guidance over conditions `cond`, as an [`X0Predictor`]. The CFG
/// passes run as one batch: rows `[G(∅,∅), G(c,∅), G(∅,s)]`; a row whose weight is 0 or whose condition
/// is absent everywhere is left out (its term is zero).
pub struct GuidedDenoiser<'a> {
    den: &'a Denoiser,
    prep: Prepared,
    has_content: bool,
    has_style: bool,
    guidance: Guidance,
    chunk: Option<usize>,
    plans: PlanCache,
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
            prep: prepare_rows(den, cond, &cfg_rows(has_content, has_style), dev)?,
            has_content,
            has_style,
            guidance,
            chunk,
            plans: PlanCache::default(),
        })
    }

    /// Number of batch rows each step evaluates (1–3).
    pub fn rows(&self) -> usize {
        1 + self.has_content as usize + self.has_style as usize
    }
}

impl X0Predictor for GuidedDenoiser<'_> {
    fn predict_x0(&self, z_t: &Tensor, t: usize) -> std::result::Result<Tensor, InferenceError> {
        let rows = forward_chunked(self.den, z_t, t, &self.prep, self.chunk, &self.plans)?;
        Ok(self
            .guidance
            .combine(&rows, self.has_content, self.has_style)?)
    }
}
