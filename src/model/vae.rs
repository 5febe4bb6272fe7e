//! Temporal-preserving motion VAE (paper Fig. "motion autoencoder"): one latent token per 4 frames.
//!
//! Encoder: input projection 134 → width, then [transformer block → stride-2 conv] × 2, then a linear
//! map to mean and log-variance. Decoder, mirrored: latent → width, then [×2 upsampling → block] × 2,
//! then LayerNorm and the output projection → 134. Blocks use banded attention (no GPE: the VAE needs
//! no global context, paper §Temporal attention).
//!
//! The convolutions are written as gathers + one matrix product each, so they need no layout changes:
//! the stride-2 down-sampling is exactly a kernel-4, stride-2, padding-1 `Conv1d`. The ×2 up-sampling
//! is, by config ([`Upsample`]), linear interpolation followed by a kernel-3 convolution at the doubled
//! rate (the default: one set of weights for every output frame, so nothing alternates frame to frame),
//! or the older kernel-3 sub-pixel convolution (each input position emits two outputs through two weight
//! sets), which contains the kernel-4, stride-2, padding-1 `ConvTranspose1d` as a special case.
//!
//! Sequences must have a multiple of 4 frames; [`pad_frames`] repeats the last frame to get there and
//! callers trim the decoded motion back.

use super::attention::{layer_norm, BandPlan, Block, LayerNorm};
use super::config::{ModelConfig, Upsample};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

/// Stride-2 temporal convolution, kernel 4, padding 1: `(B, L, C) → (B, L/2, C')`, L even.
#[derive(Clone, Debug)]
pub struct Down2 {
    pub proj: Linear,
}

impl Down2 {
    pub fn new(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            proj: candle_nn::linear(4 * c_in, c_out, vb.pp("proj"))?,
        })
    }
}

impl Module for Down2 {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, l, c) = x.dims3()?;
        let xp = x.pad_with_zeros(1, 1, 1)?;
        // Output o sees padded frames 2o .. 2o+3 = input frames 2o−1 .. 2o+2.
        let a = xp.narrow(1, 0, l)?.reshape((b, l / 2, 2 * c))?;
        let z = xp.narrow(1, 2, l)?.reshape((b, l / 2, 2 * c))?;
        self.proj.forward(&Tensor::cat(&[a, z], D::Minus1)?)
    }
}

/// ×2 temporal up-sampling, `(B, L, C) → (B, 2L, C')`, by [`Upsample`]: sub-pixel (kernel 3, two
/// weight sets) or linear interpolation followed by a kernel-3 convolution at the doubled rate.
#[derive(Clone, Debug)]
pub struct Up2 {
    pub proj: Linear,
    pub c_out: usize,
    pub kind: Upsample,
}

impl Up2 {
    pub fn new(c_in: usize, c_out: usize, kind: Upsample, vb: VarBuilder) -> Result<Self> {
        let outputs = match kind {
            Upsample::SubPixel => 2 * c_out,
            Upsample::Linear => c_out,
        };
        Ok(Self {
            proj: candle_nn::linear(3 * c_in, outputs, vb.pp("proj"))?,
            c_out,
            kind,
        })
    }
}

/// Kernel-3 windows `(B, L, 3C)` of a `(B, L, C)` sequence, zero-padded at both ends.
fn windows3(x: &Tensor) -> Result<Tensor> {
    let l = x.dim(1)?;
    let xp = x.pad_with_zeros(1, 1, 1)?;
    Tensor::cat(
        &[
            xp.narrow(1, 0, l)?,
            xp.narrow(1, 1, l)?,
            xp.narrow(1, 2, l)?,
        ],
        D::Minus1,
    )?
    // candle concatenates along the last dimension through transposes, so the windows are strided:
    // made contiguous, the projection is one (B·L, 3C) product, and its weight gradient one product
    // too instead of B of them summed (a fifth of the VAE's training step).
    .contiguous()
}

/// Linear interpolation to twice the rate, samples at i ∓ ¼ (the ends repeat their frame):
/// `out[2i] = ¾ x[i] + ¼ x[i−1]`, `out[2i+1] = ¾ x[i] + ¼ x[i+1]`.
pub fn interpolate2(x: &Tensor) -> Result<Tensor> {
    let (b, l, c) = x.dims3()?;
    if l == 1 {
        return Tensor::cat(&[x, x], 1);
    }
    let prev = Tensor::cat(&[x.narrow(1, 0, 1)?, x.narrow(1, 0, l - 1)?], 1)?;
    let next = Tensor::cat(&[x.narrow(1, 1, l - 1)?, x.narrow(1, l - 1, 1)?], 1)?;
    let centre = (x * 0.75)?;
    let even = (&centre + (prev * 0.25)?)?;
    let odd = (&centre + (next * 0.25)?)?;
    Tensor::stack(&[even, odd], 2)?.reshape((b, 2 * l, c))
}

impl Module for Up2 {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, l, _) = x.dims3()?;
        match self.kind {
            Upsample::SubPixel => self
                .proj
                .forward(&windows3(x)?)?
                .reshape((b, 2 * l, self.c_out)),
            Upsample::Linear => self.proj.forward(&windows3(&interpolate2(x)?)?),
        }
    }
}

#[derive(Clone, Debug)]
pub struct MotionVae {
    pub in_proj: Linear,
    pub enc_blocks: Vec<Block>,
    pub downs: Vec<Down2>,
    pub to_stats: Linear,
    pub dec_in: Linear,
    pub ups: Vec<Up2>,
    pub dec_blocks: Vec<Block>,
    pub ln_out: LayerNorm,
    pub out_proj: Linear,
    /// Normalizes the residual stream before the latent head: without it the head's inputs reach
    /// magnitudes of ~20 at initialization and log-variances of ~25, which blows up training.
    pub ln_stats: LayerNorm,
    pub window: usize,
    pub latent_dim: usize,
}

impl MotionVae {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let c = &cfg.vae;
        let w = c.width;
        let block = |vb: VarBuilder| Block::new(w, c.heads, c.window, c.pos_dim, c.mlp_ratio, vb);
        let mut enc_blocks = Vec::new();
        let mut downs = Vec::new();
        let mut ups = Vec::new();
        let mut dec_blocks = Vec::new();
        for i in 0..2 {
            enc_blocks.push(block(vb.pp(format!("enc.blocks.{i}")))?);
            downs.push(Down2::new(w, w, vb.pp(format!("enc.down.{i}")))?);
            ups.push(Up2::new(w, w, c.upsample, vb.pp(format!("dec.up.{i}")))?);
            dec_blocks.push(block(vb.pp(format!("dec.blocks.{i}")))?);
        }
        Ok(Self {
            in_proj: candle_nn::linear(cfg.feature_dim, w, vb.pp("enc.in_proj"))?,
            enc_blocks,
            downs,
            to_stats: candle_nn::linear(w, 2 * c.latent_dim, vb.pp("enc.to_stats"))?,
            dec_in: candle_nn::linear(c.latent_dim, w, vb.pp("dec.in_proj"))?,
            ups,
            dec_blocks,
            ln_out: layer_norm(w, vb.pp("dec.ln_out"))?,
            out_proj: candle_nn::linear(w, cfg.feature_dim, vb.pp("dec.out_proj"))?,
            ln_stats: layer_norm(w, vb.pp("enc.ln_out"))?,
            window: c.window,
            latent_dim: c.latent_dim,
        })
    }

    /// Normalized features `(B, F, 134)`, F a multiple of 4 → `(mean, logvar)`, each `(B, F/4, latent)`.
    pub fn encode(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let (_, f, _) = x.dims3()?;
        if f % 4 != 0 || f == 0 {
            candle_core::bail!(
                "VAE input has {f} frames; it needs a positive multiple of 4 (pad_frames)"
            );
        }
        let dev = x.device();
        let mut h = self.in_proj.forward(x)?;
        let mut len = f;
        for (blk, down) in self.enc_blocks.iter().zip(&self.downs) {
            let plan = BandPlan::new(len, self.window, None, dev)?;
            h = blk.forward(&h, &plan, None)?;
            h = down.forward(&h)?;
            len /= 2;
        }
        let stats = self.to_stats.forward(&self.ln_stats.forward(&h)?)?;
        let mean = stats.narrow(D::Minus1, 0, self.latent_dim)?;
        let logvar = stats.narrow(D::Minus1, self.latent_dim, self.latent_dim)?;
        Ok((mean, logvar))
    }

    /// Latent `(B, N, latent)` → normalized features `(B, 4N, 134)`.
    pub fn decode(&self, z: &Tensor) -> Result<Tensor> {
        let (_, n, _) = z.dims3()?;
        let dev = z.device();
        let mut h = self.dec_in.forward(z)?;
        let mut len = n;
        for (up, blk) in self.ups.iter().zip(&self.dec_blocks) {
            h = up.forward(&h)?;
            len *= 2;
            let plan = BandPlan::new(len, self.window, None, dev)?;
            h = blk.forward(&h, &plan, None)?;
        }
        self.out_proj.forward(&self.ln_out.forward(&h)?)
    }

    /// Tokens each side that a decoded token depends on (the halo for chunked decoding): ±1 token for
    /// the first ×2 stage, ±window half-tokens for its block, ±1 half-token for the second ×2 stage,
    /// ±window frames for the last block; rounded up, plus one token of margin.
    pub fn decode_halo(&self) -> usize {
        1 + self.window.div_ceil(2) + 1 + self.window.div_ceil(4) + 1
    }

    /// [`Self::decode`] in chunks of `chunk` tokens (plus [`Self::decode_halo`] each side), so memory
    /// is bounded by the chunk; equal to the full pass up to float rounding.
    pub fn decode_chunked(&self, z: &Tensor, chunk: usize) -> Result<Tensor> {
        let (_, n, _) = z.dims3()?;
        let halo = self.decode_halo();
        if n <= chunk + 2 * halo {
            return self.decode(z);
        }
        let mut outs = Vec::new();
        let mut s = 0;
        while s < n {
            let e = (s + chunk).min(n);
            let a = s.saturating_sub(halo);
            let b = (e + halo).min(n);
            let y = self.decode(&z.narrow(1, a, b - a)?)?;
            outs.push(y.narrow(1, 4 * (s - a), 4 * (e - s))?);
            s = e;
        }
        Tensor::cat(&outs, 1)
    }
}

/// Repeats the last frame of a `(B, F, C)` tensor so F becomes a multiple of 4; returns it and F.
pub fn pad_frames(x: &Tensor) -> Result<(Tensor, usize)> {
    let (_, f, _) = x.dims3()?;
    if f == 0 {
        candle_core::bail!("cannot pad an empty motion");
    }
    let target = f.div_ceil(4) * 4;
    if target == f {
        return Ok((x.clone(), f));
    }
    let last = x.narrow(1, f - 1, 1)?;
    let rep = last.repeat((1, target - f, 1))?;
    Ok((Tensor::cat(&[x, &rep], 1)?, f))
}
