//! One denoiser evaluation split over threads inside each layer (tensor parallelism): each thread
//! owns a slice of every layer's attention heads and MLP hidden units, so it multiplies by (and
//! packs) only its share of the weights, and the CFG rows need not divide among the threads.
//!
//! Per layer, thread `w` computes its heads' attention output times its columns of the output
//! projection, and its hidden units' MLP output; these partial sums are exchanged through two
//! barriers per layer and every thread adds them in the same order, so all threads carry the same
//! residual stream. The rest (layer norms, residual adds) is small and repeated on every thread.
//! `chunked::forward_chunked` picks this split where splitting rows or tokens balances
//! badly: 3 CFG rows on 2 threads, a single row, or short sequences whose halos would cost more
//! than they save.

use crate::model::attention::{banded_heads, stack_qkv, BandPlan, Block, SamBias};
use crate::model::denoiser::{Denoiser, Prepared};
use crate::model::dense::Dense;
use candle_core::{Module, Result, Tensor};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

/// A weight `(out, in)` restricted to output rows `r0..r0 + len`, stored row-major as `(in, len)`
/// and returned as its `(len, in)` transposed view (the layout [`super::Model`] gives every linear
/// layer: gemm then reads it without a transposing copy).
fn rows_of(w: &Tensor, r0: usize, len: usize) -> Result<Tensor> {
    w.narrow(0, r0, len)?.t()?.contiguous()?.t()
}

/// A weight `(out, in)` restricted to input columns `c0..c0 + len`, as a `(out, len)` view of a
/// row-major `(len, out)` copy.
fn cols_of(w: &Tensor, c0: usize, len: usize) -> Result<Tensor> {
    w.narrow(1, c0, len)?.t()?.contiguous()?.t()
}

fn slice_linear(l: &Dense, r0: usize, len: usize) -> Result<Dense> {
    let b = match l.bias() {
        Some(b) => Some(b.narrow(0, r0, len)?.contiguous()?),
        None => None,
    };
    Ok(tiled_like(l, Dense::new(rows_of(l.weight(), r0, len)?, b)))
}

/// `d`, multiplying at `like`'s precision.
fn tiled_like(like: &Dense, mut d: Dense) -> Dense {
    d.set_precision(like.precision());
    d
}

/// One thread's share of one layer.
#[derive(Clone, Debug)]
struct LayerShard {
    q: Dense,
    k: Dense,
    v: Dense,
    /// This shard's `q | k | v` stacked, where the layer has them stacked (sampling).
    qkv: Option<Dense>,
    k_pos: Tensor,
    v_pos: Tensor,
    /// Output projection columns of this shard's channels, no bias.
    o: Dense,
    fc1: Dense,
    /// Second MLP projection columns of this shard's hidden units, no bias.
    fc2: Dense,
}

/// One thread's share of every layer: heads `heads` wide starting at channel `c0`.
#[derive(Clone, Debug)]
struct Shard {
    layers: Vec<LayerShard>,
    heads: usize,
    c0: usize,
    cw: usize,
}

/// The denoiser's layers cut into `threads` shards (built once per generation: a copy of the layer
/// weights, ~13 MB at the default size).
#[derive(Clone, Debug)]
pub struct Shards {
    shards: Vec<Shard>,
}

/// `parts` balanced pieces of `n`, larger first: `(start, len)`.
fn pieces(n: usize, parts: usize) -> Vec<(usize, usize)> {
    let mut start = 0;
    (0..parts)
        .map(|j| {
            let len = n / parts + (j < n % parts) as usize;
            let p = (start, len);
            start += len;
            p
        })
        .collect()
}

impl Shards {
    /// `None` when the layers cannot be split `threads` ways (fewer heads than threads, or one
    /// thread).
    pub fn new(den: &Denoiser, threads: usize) -> Result<Option<Shards>> {
        let Some(first) = den.layers.first() else {
            return Ok(None);
        };
        let heads = first.attn.heads;
        if threads < 2 || heads < threads {
            return Ok(None);
        }
        let dh = den.width / heads;
        let hidden = first.mlp.fc1.weight().dim(0)?;
        let head_parts = pieces(heads, threads);
        let hidden_parts = pieces(hidden, threads);
        let shards = head_parts
            .iter()
            .zip(&hidden_parts)
            .map(|(&(h0, hn), &(m0, mn))| {
                let (c0, cw) = (h0 * dh, hn * dh);
                let layers = den
                    .layers
                    .iter()
                    .map(|b: &Block| {
                        let a = &b.attn;
                        let (q, k, v) = (
                            slice_linear(&a.q, c0, cw)?,
                            slice_linear(&a.k, c0, cw)?,
                            slice_linear(&a.v, c0, cw)?,
                        );
                        let qkv = match a.qkv {
                            Some(_) => Some(stack_qkv(&q, &k, &v)?),
                            None => None,
                        };
                        Ok(LayerShard {
                            q,
                            k,
                            v,
                            qkv,
                            k_pos: a.k_pos.narrow(0, c0, cw)?.contiguous()?,
                            v_pos: a.v_pos.narrow(0, c0, cw)?.contiguous()?,
                            o: tiled_like(&a.o, Dense::new(cols_of(a.o.weight(), c0, cw)?, None)),
                            fc1: slice_linear(&b.mlp.fc1, m0, mn)?,
                            fc2: tiled_like(
                                &b.mlp.fc2,
                                Dense::new(cols_of(b.mlp.fc2.weight(), m0, mn)?, None),
                            ),
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok(Shard {
                    layers,
                    heads: hn,
                    c0,
                    cw,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Some(Shards { shards }))
    }

    pub fn threads(&self) -> usize {
        self.shards.len()
    }
}

/// [`Denoiser::forward_prepared`] with every layer split over the shards' threads (the calling
/// thread is one of them). Equal to the one-thread pass up to float rounding (the output
/// projections are summed in parts).
pub fn forward_sharded(
    den: &Denoiser,
    shards: &Shards,
    z_t: &Tensor,
    t: &Tensor,
    prep: &Prepared,
    plan: &BandPlan,
) -> Result<Tensor> {
    let h0 = den.input_tokens(z_t, t, prep)?;
    let threads = shards.threads();
    // Partial sums of the current phase; phases alternate between the two sets so that a fast
    // thread never overwrites a slot another thread has yet to read (one barrier per phase).
    let slots: [Vec<Mutex<Option<Tensor>>>; 2] =
        std::array::from_fn(|_| (0..threads).map(|_| Mutex::new(None)).collect());
    let barrier = SpinBarrier::new(threads);
    let first_error: Mutex<Option<candle_core::Error>> = Mutex::new(None);
    let note_error = |e: candle_core::Error| {
        first_error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_or_insert(e);
    };

    let run = |w: usize| -> Option<Tensor> {
        let shard = &shards.shards[w];
        let mut x = h0.clone();
        let mut ok = true;
        let mut phase = 0usize;
        // Every thread passes the same 2 × layers barriers even after a failure (a missing
        // partial marks the pass failed), so an error never leaves a thread waiting.
        let mut exchange = |ok: &mut bool, x: &mut Tensor, part: Option<Result<Tensor>>| {
            let set = &slots[phase % 2];
            let part = match part {
                Some(Ok(p)) => Some(p),
                Some(Err(e)) => {
                    note_error(e);
                    None
                }
                None => None,
            };
            *set[w].lock().unwrap_or_else(|e| e.into_inner()) = part;
            barrier.wait();
            if *ok {
                let mut sum = x.clone();
                for s in set.iter() {
                    let p = s.lock().unwrap_or_else(|e| e.into_inner()).clone();
                    match p.map(|p| sum.add(&p)) {
                        Some(Ok(v)) => sum = v,
                        Some(Err(e)) => {
                            note_error(e);
                            *ok = false;
                            break;
                        }
                        None => {
                            *ok = false;
                            break;
                        }
                    }
                }
                if *ok {
                    *x = sum;
                }
            }
            phase += 1;
        };
        for (i, (layer, ls)) in den.layers.iter().zip(&shard.layers).enumerate() {
            let attn =
                ok.then(|| guarded(|| attention_part(layer, ls, shard, i, w, &x, prep, plan)));
            exchange(&mut ok, &mut x, attn);
            let mlp = ok.then(|| guarded(|| mlp_part(layer, ls, w, &x)));
            exchange(&mut ok, &mut x, mlp);
        }
        ok.then_some(x)
    };

    let run = &run;
    let x = std::thread::scope(|scope| {
        let helpers: Vec<_> = (1..threads).map(|w| scope.spawn(move || run(w))).collect();
        let x = run(0);
        for h in helpers {
            let _ = h.join();
        }
        x
    });
    match x {
        Some(x) => den.out_proj.forward(&den.ln_out.forward(&x)?),
        None => Err(first_error
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .unwrap_or_else(|| candle_core::Error::Msg("sharded denoiser pass failed".into()))),
    }
}

/// One shard's share of layer `i`'s attention output (its heads, projected); shard 0 adds the bias.
#[allow(clippy::too_many_arguments)]
fn attention_part(
    layer: &Block,
    ls: &LayerShard,
    shard: &Shard,
    i: usize,
    w: usize,
    x: &Tensor,
    prep: &Prepared,
    plan: &BandPlan,
) -> Result<Tensor> {
    let biases = match &prep.sam {
        Some(v) => Some((
            v[i].0.narrow(2, shard.c0, shard.cw)?,
            v[i].1.narrow(2, shard.c0, shard.cw)?,
        )),
        None => None,
    };
    let sam = biases.as_ref().map(|(dk, dv)| SamBias { dk, dv });
    let a = banded_heads(
        [&ls.q, &ls.k, &ls.v],
        ls.qkv.as_ref(),
        &layer.attn.rel_pos,
        &ls.k_pos,
        &ls.v_pos,
        shard.heads,
        &layer.ln1.forward(x)?,
        plan,
        sam,
    )?;
    let p = ls.o.forward(&a)?;
    match (w, layer.attn.o.bias()) {
        (0, Some(b)) => p.broadcast_add(b),
        _ => Ok(p),
    }
}

/// One shard's share of the layer's MLP output (its hidden columns); shard 0 adds the bias.
fn mlp_part(layer: &Block, ls: &LayerShard, w: usize, x: &Tensor) -> Result<Tensor> {
    let m = ls.fc1.forward_silu(&layer.ln2.forward(x)?)?;
    let p = ls.fc2.forward(&m)?;
    match (w, layer.mlp.fc2.bias()) {
        (0, Some(b)) => p.broadcast_add(b),
        _ => Ok(p),
    }
}

/// Runs `f`, turning a panic into an error so that the other threads are not left at a barrier.
fn guarded(f: impl FnOnce() -> Result<Tensor>) -> Result<Tensor> {
    catch_unwind(AssertUnwindSafe(f))
        .unwrap_or_else(|_| Err(candle_core::Error::Msg("a denoiser thread panicked".into())))
}

/// A barrier for the sub-millisecond phases of a sharded pass: a waiting thread spins for a few
/// microseconds (the usual wait: its partner is finishing the same amount of work on the other
/// core), then sleeps on a condition variable, so a long wait (a partner descheduled for the UI on a
/// 2-core machine) costs no CPU. std's `Barrier` always sleeps, and paid the kernel's wake-up
/// latency at every one of a step's 2 × layers exchanges.
struct SpinBarrier {
    threads: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

/// Spin iterations before sleeping (~10 µs).
const SPINS: u32 = 4_000;

impl SpinBarrier {
    fn new(threads: usize) -> Self {
        SpinBarrier {
            threads,
            arrived: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
        }
    }

    fn wait(&self) {
        let gen = self.generation.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.threads {
            self.arrived.store(0, Ordering::Relaxed);
            // Bumped under the lock, so a thread about to sleep either sees it or is woken.
            let _g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.generation.fetch_add(1, Ordering::Release);
            self.wake.notify_all();
            return;
        }
        for _ in 0..SPINS {
            if self.generation.load(Ordering::Acquire) != gen {
                return;
            }
            std::hint::spin_loop();
        }
        let mut g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        while self.generation.load(Ordering::Acquire) == gen {
            g = self.wake.wait(g).unwrap_or_else(|e| e.into_inner());
        }
    }
}
