//! Latent denoiser G(z_t, t, c, s): predicts the clean latent (paper §Pretraining T2M, Fig. overview).
//!
//! Per token the input is `W_in z_t + time(t) + W_c c̃ + W_g gpe`, where `c̃` is the token's text
//! embedding or, where the token has no text, a learned null embedding (zero-initialized, trained by
//! the 10 % text dropout). Text thus enters only through the backbone's token stream, i.e. the queries
//! path ("the action enters through the frozen backbone's text-conditioned queries"); style enters only
//! through SAM as key/value biases. Then `layers` pre-LN blocks of banded attention (±K tokens) and an
//! MLP, LayerNorm and the output projection to the latent width.
//!
//! SAM, in every layer: `ΔK_t = G_K(P_K s_t)`, `ΔV_t = G_V(P_V s_t)` with `P` a 384 → d projection and
//! `G` a zero-initialized d → d gate (both with biases), added per token to K and V before attention,
//! shared by all heads. "No style" at a token means ΔK = ΔV = 0 there (the bias is masked), so style-
//! dropped rows are exactly the text-to-motion backbone, with or without trained SAM weights.
//!
//! Conditions do not change during sampling, so [`Denoiser::prepare`] computes the per-token condition
//! and every layer's SAM biases once per generation; each step only runs [`Denoiser::forward_prepared`].

use super::amx::Precision;
use super::attention::{gpe, layer_norm, BandPlan, Block, LayerNorm, SamBias};
use super::config::ModelConfig;
use super::dense::{dense, Dense};
use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{Init, VarBuilder};

/// Linear layer with zero-initialized weight and bias (SAM's gate).
fn zero_linear(d_in: usize, d_out: usize, vb: VarBuilder) -> Result<Dense> {
    let w = vb.get_with_hints((d_out, d_in), "weight", Init::Const(0.0))?;
    let b = vb.get_with_hints(d_out, "bias", Init::Const(0.0))?;
    Ok(Dense::new(w, Some(b)))
}

/// Style Adaptation Module of one layer.
#[derive(Clone, Debug)]
pub struct Sam {
    pub k_proj: Dense,
    pub k_gate: Dense,
    pub v_proj: Dense,
    pub v_gate: Dense,
}

impl Sam {
    fn new(style_dim: usize, d: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            k_proj: dense(style_dim, d, vb.pp("k_proj"))?,
            k_gate: zero_linear(d, d, vb.pp("k_gate"))?,
            v_proj: dense(style_dim, d, vb.pp("v_proj"))?,
            v_gate: zero_linear(d, d, vb.pp("v_gate"))?,
        })
    }

    /// `(ΔK, ΔV)` for style codes `(B, N, 384)`.
    pub fn biases(&self, style: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((
            self.k_gate.forward(&self.k_proj.forward(style)?)?,
            self.v_gate.forward(&self.v_proj.forward(style)?)?,
        ))
    }
}

/// Step-independent inputs of the denoiser for one batch of sequences (rows).
#[derive(Clone, Debug)]
pub struct Prepared {
    /// Per-token condition `W_c c̃ + W_g gpe`, `(B, N, d)`.
    pub cond: Tensor,
    /// Per-layer SAM biases `(ΔK, ΔV)`, each `(B, N, d)`; `None` = no style anywhere.
    pub sam: Option<Vec<(Tensor, Tensor)>>,
}

impl Prepared {
    /// Tokens `start..start + len` of every row.
    pub fn narrow(&self, start: usize, len: usize) -> Result<Prepared> {
        self.narrow_dim(1, start, len)
    }

    /// Rows `start..start + len` (CFG rows) of every tensor.
    pub fn narrow_rows(&self, start: usize, len: usize) -> Result<Prepared> {
        if start == 0 && len == self.cond.dim(0)? {
            return Ok(self.clone());
        }
        self.narrow_dim(0, start, len)
    }

    fn narrow_dim(&self, dim: usize, start: usize, len: usize) -> Result<Prepared> {
        Ok(Prepared {
            cond: self.cond.narrow(dim, start, len)?,
            sam: match &self.sam {
                None => None,
                Some(v) => Some(
                    v.iter()
                        .map(|(k, vv)| {
                            Ok((k.narrow(dim, start, len)?, vv.narrow(dim, start, len)?))
                        })
                        .collect::<Result<Vec<_>>>()?,
                ),
            },
        })
    }

    pub fn tokens(&self) -> Result<usize> {
        self.cond.dim(1)
    }

    /// Layer `i`'s SAM biases as attention takes them (`None`: no style in this batch).
    pub fn sam_bias(&self, i: usize) -> Option<SamBias<'_>> {
        self.sam.as_ref().map(|v| SamBias {
            dk: &v[i].0,
            dv: &v[i].1,
        })
    }
}

#[derive(Clone, Debug)]
pub struct Denoiser {
    pub in_proj: Dense,
    pub time1: Dense,
    pub time2: Dense,
    pub text_proj: Dense,
    /// Learned "no text" embedding in text-embedding space, `(384,)`.
    pub null_text: Tensor,
    pub gpe_proj: Dense,
    pub layers: Vec<Block>,
    pub sam: Vec<Sam>,
    pub ln_out: LayerNorm,
    pub out_proj: Dense,
    pub width: usize,
    pub window: usize,
    pub gpe_length: f32,
    time_freqs: Tensor,
}

impl Denoiser {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let c = &cfg.denoiser;
        let d = c.width;
        let mut layers = Vec::new();
        let mut sam = Vec::new();
        for i in 0..c.layers {
            layers.push(Block::new(
                d,
                c.heads,
                c.window,
                c.pos_dim,
                c.mlp_ratio,
                vb.pp(format!("layers.{i}")),
            )?);
            sam.push(Sam::new(cfg.style_dim(), d, vb.pp(format!("sam.{i}")))?);
        }
        let half = d / 2;
        let freqs: Vec<f32> = (0..half)
            .map(|i| (-(10000f64.ln()) * i as f64 / half as f64).exp() as f32)
            .collect();
        Ok(Self {
            in_proj: dense(cfg.latent_dim(), d, vb.pp("in_proj"))?,
            time1: dense(2 * half, d, vb.pp("time.fc1"))?,
            time2: dense(d, d, vb.pp("time.fc2"))?,
            text_proj: dense(cfg.text_dim, d, vb.pp("text_proj"))?,
            null_text: vb.get_with_hints(cfg.text_dim, "null_text", Init::Const(0.0))?,
            gpe_proj: dense(1, d, vb.pp("gpe_proj"))?,
            layers,
            sam,
            ln_out: layer_norm(d, vb.pp("ln_out"))?,
            out_proj: dense(d, cfg.latent_dim(), vb.pp("out_proj"))?,
            width: d,
            window: c.window,
            gpe_length: c.gpe_length,
            time_freqs: Tensor::from_vec(freqs, (1, half), vb.device())?,
        })
    }

    /// Sampling's layout: each layer's `q`, `k`, `v` run as one product into the fused band
    /// kernel, and every linear layer multiplies at `precision` ([`super::dense`]). Training
    /// networks never call this, so they keep candle's f32 ops throughout.
    pub fn prepare_for_sampling(&mut self, precision: Precision) -> Result<()> {
        for b in &mut self.layers {
            b.attn.fuse_qkv()?;
        }
        self.set_precision(precision);
        Ok(())
    }

    /// The linear layers' precision in sampling (see [`Self::prepare_for_sampling`]).
    pub fn set_precision(&mut self, p: Precision) {
        let mut all: Vec<&mut Dense> = vec![
            &mut self.in_proj,
            &mut self.time1,
            &mut self.time2,
            &mut self.text_proj,
            &mut self.gpe_proj,
            &mut self.out_proj,
        ];
        for b in &mut self.layers {
            let a = &mut b.attn;
            all.extend([
                &mut a.q,
                &mut a.k,
                &mut a.v,
                &mut a.o,
                &mut b.mlp.fc1,
                &mut b.mlp.fc2,
            ]);
            all.extend(a.qkv.as_mut());
        }
        for s in &mut self.sam {
            all.extend([&mut s.k_proj, &mut s.k_gate, &mut s.v_proj, &mut s.v_gate]);
        }
        for d in all {
            d.set_precision(p);
        }
    }

    /// The precision of the linear layers (that of the output projection; all are set together).
    pub fn precision(&self) -> Precision {
        self.out_proj.precision()
    }

    /// GPE of tokens `start..start + len` of a `total`-token sequence as a `(1, len)` tensor.
    pub fn gpe_tensor(
        &self,
        total: usize,
        start: usize,
        len: usize,
        dev: &Device,
    ) -> Result<Tensor> {
        Tensor::from_vec(gpe(total, start, len, self.gpe_length), (1, len), dev)
    }

    /// Step-independent part. `text`: `(B, N, 384)`, `text_mask`: `(B, N)` (1 = text present);
    /// `style`: optional `((B, N, 384) codes, (B, N) mask)`; `gpe`: `(B or 1, N)`.
    pub fn prepare(
        &self,
        text: &Tensor,
        text_mask: &Tensor,
        style: Option<(&Tensor, &Tensor)>,
        gpe: &Tensor,
    ) -> Result<Prepared> {
        let m = text_mask.to_dtype(DType::F32)?.unsqueeze(D::Minus1)?;
        let null = self.null_text.reshape((1, 1, ()))?;
        // c̃ = m·c + (1 − m)·null
        let text_in = (text.broadcast_mul(&m)? + (1.0 - &m)?.broadcast_mul(&null)?)?;
        let g = self
            .gpe_proj
            .forward(&gpe.to_dtype(DType::F32)?.unsqueeze(D::Minus1)?)?;
        let cond = self.text_proj.forward(&text_in)?.broadcast_add(&g)?;
        let sam = match style {
            None => None,
            Some((codes, mask)) => {
                let sm = mask.to_dtype(DType::F32)?.unsqueeze(D::Minus1)?;
                Some(
                    self.sam
                        .iter()
                        .map(|s| {
                            let (dk, dv) = s.biases(codes)?;
                            Ok((dk.broadcast_mul(&sm)?, dv.broadcast_mul(&sm)?))
                        })
                        .collect::<Result<Vec<_>>>()?,
                )
            }
        };
        Ok(Prepared { cond, sam })
    }

    /// Sinusoidal embedding of the diffusion step → MLP: `(B,)` f32 steps → `(B, d)`.
    pub fn time_embedding(&self, t: &Tensor) -> Result<Tensor> {
        let a = t
            .to_dtype(DType::F32)?
            .unsqueeze(1)?
            .broadcast_mul(&self.time_freqs)?;
        let e = Tensor::cat(&[a.sin()?, a.cos()?], 1)?;
        self.time2
            .forward(&super::kernels::silu(&self.time1.forward(&e)?)?)
    }

    /// The band plan for `n` tokens (reusable across steps and layers).
    pub fn plan(&self, n: usize, key_mask: Option<&Tensor>, dev: &Device) -> Result<BandPlan> {
        BandPlan::new(n, self.window, key_mask, dev)
    }

    /// The first layer's input: `W_in z_t + time(t) + condition`, `(B, N, d)`.
    pub fn input_tokens(&self, z_t: &Tensor, t: &Tensor, prep: &Prepared) -> Result<Tensor> {
        let temb = self.time_embedding(t)?.unsqueeze(1)?;
        self.in_proj
            .forward(z_t)?
            .broadcast_add(&prep.cond)?
            .broadcast_add(&temb)
    }

    /// One denoiser evaluation. `z_t`: `(B or 1, N, latent)` (a single row is shared by all condition
    /// rows, as in CFG); `t`: `(B or 1,)` steps; returns the predicted clean latent `(B, N, latent)`.
    pub fn forward_prepared(
        &self,
        z_t: &Tensor,
        t: &Tensor,
        prep: &Prepared,
        plan: &BandPlan,
    ) -> Result<Tensor> {
        let mut h = self.input_tokens(z_t, t, prep)?;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h, plan, prep.sam_bias(i))?;
        }
        self.out_proj.forward(&self.ln_out.forward(&h)?)
    }

    /// Training-style full forward: prepare + one evaluation over whole sequences. `key_mask`
    /// `(B, N)` marks real tokens when sequences are padded; GPE is computed from each row's full
    /// length N.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        z_t: &Tensor,
        t: &Tensor,
        text: &Tensor,
        text_mask: &Tensor,
        style: Option<(&Tensor, &Tensor)>,
        key_mask: Option<&Tensor>,
    ) -> Result<Tensor> {
        let (_, n, _) = z_t.dims3()?;
        let dev = z_t.device();
        let g = self.gpe_tensor(n, 0, n, dev)?;
        let prep = self.prepare(text, text_mask, style, &g)?;
        let plan = self.plan(n, key_mask, dev)?;
        self.forward_prepared(z_t, t, &prep, &plan)
    }
}
