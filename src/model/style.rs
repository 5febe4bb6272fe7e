//! Per-body-part style VAE (paper §Pretraining style encoder) and the style decoder used to train it.
//!
//! The code has six 64-wide slots: five body parts and the root (paper: "five body parts … together with a
//! root component, 6 × 64 = 384"). Our [`BodyPart`] table has four limb groups plus the root, so the
//! legs are split left/right to make the five parts; the timeline's `legs` lane fills both leg slots
//! ([`StyleSlot::for_part`]). Each slot reads its joints' 6D rotation columns of the feature vector; the
//! root slot reads the root velocities, the hip translation, the Hips rotation and the foot contacts.
//! Together the slots cover all 134 features exactly once.
//!
//! Encoder: per-slot input projection + slot embedding, then `layers` × [temporal banded-attention block
//! (weights shared by the slots, run on each slot's sequence independently) → part-mixing attention
//! across the six slot tokens of each frame], then temporal mean pooling to a per-slot mean/log-variance.
//! The paper learns a part-dependence graph; we use a fixed one: each part attends itself and the root,
//! the root only itself. The root (hips and trajectory) conditions how every limb moves, while the limb
//! codes stay separate so they can be mixed per part at generation time.

use super::attention::{layer_norm, BandPlan, Block, LayerNorm};
use super::config::{ModelConfig, STYLE_SLOTS};
use crate::motion::features::{CONTACTS, FEATURE_DIM, ROTATIONS};
use crate::motion::rig::BodyPart;
use candle_core::{Device, Module, Result, Tensor, D};
use candle_nn::{Init, Linear, VarBuilder};

/// One slot of the style code, in code order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StyleSlot {
    LeftLeg,
    RightLeg,
    Spine,
    LeftArm,
    RightArm,
    Root,
}

impl StyleSlot {
    pub const ALL: [StyleSlot; STYLE_SLOTS] = [
        StyleSlot::LeftLeg,
        StyleSlot::RightLeg,
        StyleSlot::Spine,
        StyleSlot::LeftArm,
        StyleSlot::RightArm,
        StyleSlot::Root,
    ];

    /// Position of the slot in the code: values `index·w .. (index+1)·w` (w = part width, 64).
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            StyleSlot::LeftLeg => "left_leg",
            StyleSlot::RightLeg => "right_leg",
            StyleSlot::Spine => "spine",
            StyleSlot::LeftArm => "left_arm",
            StyleSlot::RightArm => "right_arm",
            StyleSlot::Root => "root",
        }
    }

    /// Model-skeleton joints whose rotations this slot reads.
    pub fn joints(self) -> &'static [usize] {
        match self {
            StyleSlot::LeftLeg => &BodyPart::Legs.joints()[..4],
            StyleSlot::RightLeg => &BodyPart::Legs.joints()[4..],
            StyleSlot::Spine => BodyPart::Spine.joints(),
            StyleSlot::LeftArm => BodyPart::LeftArm.joints(),
            StyleSlot::RightArm => BodyPart::RightArm.joints(),
            StyleSlot::Root => BodyPart::Root.joints(),
        }
    }

    /// Feature columns this slot reads (see the module doc).
    pub fn feature_columns(self) -> Vec<usize> {
        let mut cols: Vec<usize> = Vec::new();
        if self == StyleSlot::Root {
            cols.extend(0..ROTATIONS); // root velocities and hip translation
        }
        for &j in self.joints() {
            cols.extend(ROTATIONS + 6 * j..ROTATIONS + 6 * j + 6);
        }
        if self == StyleSlot::Root {
            cols.extend(CONTACTS..FEATURE_DIM);
        }
        cols
    }

    /// The code slots a timeline body-part lane sets.
    pub fn for_part(part: BodyPart) -> &'static [StyleSlot] {
        match part {
            BodyPart::Legs => &[StyleSlot::LeftLeg, StyleSlot::RightLeg],
            BodyPart::Spine => &[StyleSlot::Spine],
            BodyPart::LeftArm => &[StyleSlot::LeftArm],
            BodyPart::RightArm => &[StyleSlot::RightArm],
            BodyPart::Root => &[StyleSlot::Root],
        }
    }
}

/// Columns of the feature vector the style decoder gets as the root trajectory: root angular and
/// linear velocity and the hip translation.
pub const TRAJECTORY_COLUMNS: std::ops::Range<usize> = 0..ROTATIONS;

/// Dense attention across the six slot tokens of each frame, masked by the part-dependence graph.
#[derive(Clone, Debug)]
pub struct PartMixing {
    pub ln: LayerNorm,
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub o: Linear,
    pub heads: usize,
}

/// Allowed attention from slot `p` (query) to slot `q` (key): itself and the root.
pub fn part_dependence(p: StyleSlot, q: StyleSlot) -> bool {
    p == q || q == StyleSlot::Root
}

impl PartMixing {
    fn new(d: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            ln: layer_norm(d, vb.pp("ln"))?,
            q: candle_nn::linear(d, d, vb.pp("q"))?,
            k: candle_nn::linear(d, d, vb.pp("k"))?,
            v: candle_nn::linear(d, d, vb.pp("v"))?,
            o: candle_nn::linear(d, d, vb.pp("o"))?,
            heads,
        })
    }

    /// `x`: `(M, 6, d)` (M = batch × frames); returns `x + Attn(LN(x))`.
    fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let (m, s, d) = x.dims3()?;
        let h = self.heads;
        let dh = d / h;
        let y = self.ln.forward(x)?;
        let split = |t: Tensor| -> Result<Tensor> {
            t.reshape((m, s, h, dh))?.transpose(1, 2)?.contiguous()
        };
        let q = split((self.q.forward(&y)? * (1.0 / (dh as f64).sqrt()))?)?;
        let k = split(self.k.forward(&y)?)?;
        let v = split(self.v.forward(&y)?)?;
        let att = q.matmul(&k.t()?)?.broadcast_add(mask)?;
        let att = super::attention::softmax_last_dim(&att)?;
        let out = att.matmul(&v)?.transpose(1, 2)?.reshape((m, s, d))?;
        x + self.o.forward(&out)?
    }
}

fn part_mask(dev: &Device) -> Result<Tensor> {
    let mut m = vec![0f32; STYLE_SLOTS * STYLE_SLOTS];
    for p in StyleSlot::ALL {
        for q in StyleSlot::ALL {
            if !part_dependence(p, q) {
                m[p.index() * STYLE_SLOTS + q.index()] = -1e30;
            }
        }
    }
    Tensor::from_vec(m, (STYLE_SLOTS, STYLE_SLOTS), dev)
}

#[derive(Clone, Debug)]
pub struct StyleEncoder {
    pub inputs: Vec<Linear>,
    pub slot_embed: Tensor,
    pub temporal: Vec<Block>,
    pub mixing: Vec<PartMixing>,
    pub ln_out: LayerNorm,
    pub head: Linear,
    /// Per-slot concept eraser `x − E (x − c)` fitted after the style stage (`train::erase`): it takes
    /// the linearly readable action out of the code. Zero (the identity) until fitted.
    pub eraser_proj: Tensor,
    pub eraser_center: Tensor,
    columns: Vec<Tensor>,
    mask: Tensor,
    width: usize,
    window: usize,
}

impl StyleEncoder {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let c = &cfg.style;
        let w = c.part_width;
        let dev = vb.device().clone();
        let mut inputs = Vec::new();
        let mut columns = Vec::new();
        for s in StyleSlot::ALL {
            let cols = s.feature_columns();
            inputs.push(candle_nn::linear(
                cols.len(),
                w,
                vb.pp(format!("input.{}", s.name())),
            )?);
            let cols: Vec<u32> = cols.into_iter().map(|c| c as u32).collect();
            let n = cols.len();
            columns.push(Tensor::from_vec(cols, n, &dev)?);
        }
        let mut temporal = Vec::new();
        let mut mixing = Vec::new();
        for i in 0..c.layers {
            temporal.push(Block::new(
                w,
                c.heads,
                c.window,
                c.pos_dim,
                c.mlp_ratio,
                vb.pp(format!("layers.{i}.temporal")),
            )?);
            mixing.push(PartMixing::new(
                w,
                c.heads,
                vb.pp(format!("layers.{i}.mixing")),
            )?);
        }
        Ok(Self {
            inputs,
            slot_embed: vb.get_with_hints(
                (STYLE_SLOTS, w),
                "slot_embed",
                Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            temporal,
            mixing,
            ln_out: layer_norm(w, vb.pp("ln_out"))?,
            head: candle_nn::linear(w, 2 * w, vb.pp("head"))?,
            eraser_proj: vb.get_with_hints((STYLE_SLOTS, w, w), "eraser.proj", Init::Const(0.0))?,
            eraser_center: vb.get_with_hints(
                (STYLE_SLOTS, w),
                "eraser.center",
                Init::Const(0.0),
            )?,
            columns,
            mask: part_mask(&dev)?,
            width: w,
            window: c.window,
        })
    }

    /// Normalized features `(B, F, 134)` → `(mean, logvar)`, each `(B, 384)` in slot order.
    pub fn encode(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let (b, f, _) = x.dims3()?;
        if f == 0 {
            candle_core::bail!("style clip has no frames");
        }
        let w = self.width;
        let s = STYLE_SLOTS;
        let mut parts = Vec::with_capacity(s);
        for (i, (lin, cols)) in self.inputs.iter().zip(&self.columns).enumerate() {
            let xi = x.index_select(cols, 2)?;
            let e = self.slot_embed.narrow(0, i, 1)?.unsqueeze(0)?;
            parts.push(lin.forward(&xi)?.broadcast_add(&e)?);
        }
        // (B, 6, F, w) → slots as batch for the temporal blocks.
        let mut h = Tensor::stack(&parts, 1)?.reshape((b * s, f, w))?;
        let plan = BandPlan::new(f, self.window, None, x.device())?;
        for (t, m) in self.temporal.iter().zip(&self.mixing) {
            h = t.forward(&h, &plan, None)?;
            let hp = h
                .reshape((b, s, f, w))?
                .transpose(1, 2)?
                .contiguous()?
                .reshape((b * f, s, w))?;
            let hp = m.forward(&hp, &self.mask)?;
            h = hp
                .reshape((b, f, s, w))?
                .transpose(1, 2)?
                .contiguous()?
                .reshape((b * s, f, w))?;
        }
        let pooled = self.ln_out.forward(&h)?.mean(1)?; // (B·6, w)
        let stats = self.head.forward(&pooled)?.reshape((b, s, 2 * w))?;
        let mean = stats.narrow(D::Minus1, 0, w)?.reshape((b, s * w))?;
        let logvar = stats.narrow(D::Minus1, w, w)?.reshape((b, s * w))?;
        Ok((mean, logvar))
    }
}

/// Parameter-name prefix of the style code's eraser in a model file.
pub const ERASER_PREFIX: &str = "style_encoder.eraser.";

impl StyleEncoder {
    /// Whether the eraser has been fitted (it is all zeros, the identity, until then).
    pub fn has_eraser(&self) -> Result<bool> {
        Ok(self.eraser_proj.abs()?.max_all()?.to_scalar::<f32>()? != 0.0)
    }

    /// A code `(B, 384)` with the eraser applied, slot by slot (so body-part mixing stays valid).
    pub fn erase(&self, code: &Tensor) -> Result<Tensor> {
        let (b, _) = code.dims2()?;
        let (s, w) = (STYLE_SLOTS, self.width);
        let d = code
            .reshape((b, s, w))?
            .broadcast_sub(&self.eraser_center.unsqueeze(0)?)?
            .transpose(0, 1)?
            .contiguous()?; // (6, B, w)
        let e = d.matmul(&self.eraser_proj.transpose(1, 2)?)?;
        code - e.transpose(0, 1)?.reshape((b, s * w))?
    }
}

/// Rebuilds motion from the root trajectory, a style code and the content caption's text embedding
/// (DESIGN.md: style is what neither the trajectory nor the text explains). Training only.
#[derive(Clone, Debug)]
pub struct StyleDecoder {
    pub traj_proj: Linear,
    pub code_proj: Linear,
    pub text_proj: Linear,
    pub blocks: Vec<Block>,
    pub ln_out: LayerNorm,
    pub out_proj: Linear,
    window: usize,
}

impl StyleDecoder {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let c = &cfg.style;
        let w = c.decoder_width;
        let mut blocks = Vec::new();
        for i in 0..c.decoder_layers {
            blocks.push(Block::new(
                w,
                c.heads,
                c.window,
                c.pos_dim,
                c.mlp_ratio,
                vb.pp(format!("blocks.{i}")),
            )?);
        }
        Ok(Self {
            traj_proj: candle_nn::linear(TRAJECTORY_COLUMNS.len(), w, vb.pp("traj_proj"))?,
            code_proj: candle_nn::linear(cfg.style_dim(), w, vb.pp("code_proj"))?,
            text_proj: candle_nn::linear(cfg.text_dim, w, vb.pp("text_proj"))?,
            blocks,
            ln_out: layer_norm(w, vb.pp("ln_out"))?,
            out_proj: candle_nn::linear(w, cfg.feature_dim, vb.pp("out_proj"))?,
            window: c.window,
        })
    }

    /// `trajectory`: `(B, F, 6)` normalized [`TRAJECTORY_COLUMNS`]; `code`: `(B, 384)`;
    /// `text`: `(B, 384)` → normalized features `(B, F, 134)`.
    pub fn forward(&self, trajectory: &Tensor, code: &Tensor, text: &Tensor) -> Result<Tensor> {
        let (_, f, _) = trajectory.dims3()?;
        let cond = (self.code_proj.forward(code)? + self.text_proj.forward(text)?)?.unsqueeze(1)?;
        let mut h = self.traj_proj.forward(trajectory)?.broadcast_add(&cond)?;
        let plan = BandPlan::new(f, self.window, None, trajectory.device())?;
        for b in &self.blocks {
            h = b.forward(&h, &plan, None)?;
        }
        self.out_proj.forward(&self.ln_out.forward(&h)?)
    }
}
