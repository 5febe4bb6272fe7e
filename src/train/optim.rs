//! AdamW with the whole update of a parameter in one pass, in place.
//!
//! Why: candle-nn's AdamW builds every update from ten tensor ops (each a new buffer and a pass over
//! memory) and then copies three results back into their variables: 26–29 ms of a 3.5 M-parameter
//! t2m step, against PyTorch's 15 ms (benches/README.md). Here the moments are plain buffers and
//! each parameter is updated where it lies, split over rayon's threads.
//!
//! The arithmetic is candle-nn's (`AdamW::step`, f32 with its constants rounded to f32, in its
//! order), so updates agree with it to the last bit or so (tests/train/optim.rs). Variables that are
//! not f32 on the CPU are handed to candle-nn's AdamW.

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp2, Layout, Result, Var};
use candle_nn::{Optimizer, ParamsAdamW};
use std::cell::RefCell;

/// A parameter and its two moments.
struct Slot {
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
}

pub struct AdamW {
    slots: Vec<Slot>,
    /// Variables this optimizer cannot update in place (other devices or dtypes).
    others: Option<candle_nn::AdamW>,
    params: ParamsAdamW,
    step_t: usize,
}

/// One step's constants, as candle-nn's AdamW rounds them (f64 → f32 per use).
#[derive(Clone, Copy)]
struct Consts {
    b1: f32,
    one_minus_b1: f32,
    b2: f32,
    one_minus_b2: f32,
    scale_m: f32,
    scale_v: f32,
    decay: f32,
    eps: f32,
    lr: f32,
}

/// `θ, m, v` ← one AdamW update with gradient `g`, element by element.
#[inline(always)]
fn update(c: Consts, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((t, g), m), v) in theta.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let nm = *m * c.b1 + *g * c.one_minus_b1;
        let nv = *v * c.b2 + (*g * *g) * c.one_minus_b2;
        let (mh, vh) = (nm * c.scale_m, nv * c.scale_v);
        let adjusted = mh / (vh.sqrt() + c.eps);
        *t = *t * c.decay - adjusted * c.lr;
        *m = nm;
        *v = nv;
    }
}

#[target_feature(enable = "avx512f")]
unsafe fn update_avx512(c: Consts, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    update(c, theta, g, m, v)
}

/// [`update`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn update_avx2(c: Consts, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    update(c, theta, g, m, v)
}

/// Values per rayon task: large enough that a task's cost dwarfs handing it over.
const CHUNK: usize = 1 << 15;

fn update_parallel(c: Consts, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    use crate::model::isa::{self, Isa};
    use rayon::prelude::*;
    let isa = isa::active();
    let run = |t: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]| match isa {
        // SAFETY: the active instruction set is one the CPU runs.
        Isa::Avx512 | Isa::Amx => unsafe { update_avx512(c, t, g, m, v) },
        Isa::Avx2 => unsafe { update_avx2(c, t, g, m, v) },
        Isa::Generic => update(c, t, g, m, v),
    };
    if theta.len() <= CHUNK {
        return run(theta, g, m, v);
    }
    theta
        .par_chunks_mut(CHUNK)
        .zip(g.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK))
        .zip(v.par_chunks_mut(CHUNK))
        .for_each(|(((t, g), m), v)| run(t, g, m, v));
}

/// The in-place update of one parameter (its storage is the destination, the gradient the source).
struct UpdateOp<'a> {
    consts: Consts,
    moments: RefCell<(&'a mut [f32], &'a mut [f32])>,
}

impl InplaceOp2 for UpdateOp<'_> {
    fn name(&self) -> &'static str {
        "flexmogen-adamw"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        g: &CpuStorage,
        g_l: &Layout,
    ) -> Result<()> {
        let (CpuStorage::F32(theta), CpuStorage::F32(g)) = (dst, g) else {
            candle_core::bail!("adamw: f32 parameters and gradients expected")
        };
        let (Some((t0, t1)), Some((g0, g1))) =
            (dst_l.contiguous_offsets(), g_l.contiguous_offsets())
        else {
            candle_core::bail!("adamw: contiguous parameters and gradients expected")
        };
        let mut mv = self.moments.borrow_mut();
        let (m, v) = &mut *mv;
        if t1 - t0 != g1 - g0 || m.len() != t1 - t0 {
            candle_core::bail!("adamw: gradient of {} values for {}", g1 - g0, t1 - t0)
        }
        update_parallel(self.consts, &mut theta[t0..t1], &g[g0..g1], m, v);
        Ok(())
    }
}

impl Optimizer for AdamW {
    type Config = ParamsAdamW;

    fn new(vars: Vec<Var>, params: ParamsAdamW) -> Result<Self> {
        let (mine, others): (Vec<Var>, Vec<Var>) = vars
            .into_iter()
            .filter(|v| v.dtype().is_float())
            .partition(|v| {
                v.device().is_cpu()
                    && v.dtype() == candle_core::DType::F32
                    && v.as_tensor().is_contiguous()
            });
        let slots = mine
            .into_iter()
            .map(|var| {
                let n = var.elem_count();
                Slot {
                    var,
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                }
            })
            .collect();
        let others = if others.is_empty() {
            None
        } else {
            Some(candle_nn::AdamW::new(others, params.clone())?)
        };
        Ok(AdamW {
            slots,
            others,
            params,
            step_t: 0,
        })
    }

    fn learning_rate(&self) -> f64 {
        self.params.lr
    }

    fn set_learning_rate(&mut self, lr: f64) {
        self.params.lr = lr;
        if let Some(o) = self.others.as_mut() {
            o.set_learning_rate(lr);
        }
    }

    fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_t += 1;
        let p = &self.params;
        let t = self.step_t as i32;
        let consts = Consts {
            b1: p.beta1 as f32,
            one_minus_b1: (1.0 - p.beta1) as f32,
            b2: p.beta2 as f32,
            one_minus_b2: (1.0 - p.beta2) as f32,
            scale_m: (1.0 / (1.0 - p.beta1.powi(t))) as f32,
            scale_v: (1.0 / (1.0 - p.beta2.powi(t))) as f32,
            decay: (1.0 - p.lr * p.weight_decay) as f32,
            eps: p.eps as f32,
            lr: p.lr as f32,
        };
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else {
                continue;
            };
            let g = g.contiguous()?;
            let op = UpdateOp {
                consts,
                moments: RefCell::new((&mut slot.m, &mut slot.v)),
            };
            slot.var.as_tensor().inplace_op2(&g, &op)?;
        }
        if let Some(o) = self.others.as_mut() {
            o.step(grads)?;
        }
        Ok(())
    }
}
