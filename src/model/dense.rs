//! Linear layer for the denoiser: candle's `Linear`, except that a layer given a tile precision
//! ([`Dense::set_precision`]; the inference floor's model does, training never does) multiplies
//! through AMX ([`super::amx`]). Tracked gradients, other devices and [`Precision::F32`] take
//! candle's product.

use super::amx::{self, Packed, Precision};
use candle_core::{CpuStorage, CustomOp1, Layout, Module, Result, Shape, Tensor};
use candle_nn::{Linear, VarBuilder};
use std::sync::{Arc, OnceLock};

#[derive(Clone, Debug)]
pub struct Dense {
    linear: Linear,
    /// How sampling multiplies ([`Precision::F32`]: candle's product, the default).
    precision: Precision,
    /// The weight packed into tiles on first use (`None`: it cannot be, so candle's product serves).
    /// Shared by clones, so a model cloned for a worker packs once.
    packed: Arc<OnceLock<Option<Packed>>>,
}

impl From<Linear> for Dense {
    fn from(linear: Linear) -> Self {
        Dense {
            linear,
            precision: Precision::F32,
            packed: Arc::default(),
        }
    }
}

/// `candle_nn::linear` as a [`Dense`].
pub fn dense(d_in: usize, d_out: usize, vb: VarBuilder) -> Result<Dense> {
    candle_nn::linear(d_in, d_out, vb).map(Dense::from)
}

impl Dense {
    pub fn new(weight: Tensor, bias: Option<Tensor>) -> Dense {
        Linear::new(weight, bias).into()
    }

    /// Multiply at `p` ([`amx::runnable`] of it: f32 on CPUs without AMX). The packed tiles
    /// serve both tile precisions.
    pub fn set_precision(&mut self, p: Precision) {
        self.precision = amx::runnable(p);
    }

    pub fn precision(&self) -> Precision {
        self.precision
    }

    pub fn weight(&self) -> &Tensor {
        self.linear.weight()
    }

    pub fn bias(&self) -> Option<&Tensor> {
        self.linear.bias()
    }

    fn pack(&self) -> Option<Packed> {
        let w = self.linear.weight();
        let (n, k) = w.dims2().ok()?;
        let wt = w
            .t()
            .ok()?
            .contiguous()
            .ok()?
            .flatten_all()
            .ok()?
            .to_vec1::<f32>()
            .ok()?;
        let bias = match self.linear.bias() {
            Some(b) => Some(b.to_vec1::<f32>().ok()?),
            None => None,
        };
        Some(Packed::new(&wt, k, n, bias, true))
    }
}

struct TileProduct<'a> {
    packed: &'a Packed,
    three: bool,
    /// Apply SiLU to the result (the MLP's hidden layer) while it is in cache.
    silu: bool,
}

impl CustomOp1 for TileProduct<'_> {
    fn name(&self) -> &'static str {
        "flexmogen-amx-linear"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(v), Some((a, b))) = (s, l.contiguous_offsets()) else {
            candle_core::bail!("amx linear: f32 contiguous input expected")
        };
        let x = &v[a..b];
        let (k, n) = (self.packed.k(), self.packed.n());
        let mut dims = l.dims().to_vec();
        if dims.last() != Some(&k) {
            candle_core::bail!("amx linear: input {:?}, weight takes {k}", l.dims());
        }
        let m = x.len() / k.max(1);
        let mut out = vec![0f32; m * n];
        amx::matmul(x, m, self.packed, self.three, &mut out);
        if self.silu {
            super::kernels::silu_in_place(&mut out);
        }
        *dims.last_mut().expect("checked") = n;
        Ok((CpuStorage::F32(out), Shape::from(dims)))
    }
}

impl Module for Dense {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self.tile_product(x, false) {
            Some(y) => y,
            None => self.linear.forward(x),
        }
    }
}

impl Dense {
    /// `silu(x Wᵀ + b)`, fused into the tile product where there is one.
    pub fn forward_silu(&self, x: &Tensor) -> Result<Tensor> {
        match self.tile_product(x, true) {
            Some(y) => y,
            None => super::kernels::silu(&self.linear.forward(x)?),
        }
    }

    /// The product on AMX tiles, or `None` where candle's product serves (see the module doc).
    fn tile_product(&self, x: &Tensor, silu: bool) -> Option<Result<Tensor>> {
        let p = self.precision;
        let w = self.linear.weight();
        let tile = p != Precision::F32
            && x.device().is_cpu()
            && x.dtype() == candle_core::DType::F32
            && w.dtype() == candle_core::DType::F32
            && !x.track_op()
            && !w.track_op();
        if !tile {
            return None;
        }
        let packed = self.packed.get_or_init(|| self.pack()).as_ref()?;
        let op = TileProduct {
            packed,
            three: p == Precision::Bf16x3,
            silu,
        };
        Some(x.contiguous().and_then(|x| x.apply_op1_no_bwd(&op)))
    }
}
