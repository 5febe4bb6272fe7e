//! FlexMoGen Studio: text- and style-driven character motion authoring.

pub mod app;
pub mod inference;
pub mod io;
pub mod model;
pub mod motion;
pub mod timeline;
pub mod train;
pub mod viewport;

/// Keep candle's element-wise kernels on the calling thread unless `CANDLE_NUM_THREADS` is set.
/// Call once at start-up, before any tensor work.
///
/// candle 0.11 runs every element-wise op of ≥ 64 Ki elements on its own thread pool (size
/// `CANDLE_NUM_THREADS`, default `RAYON_NUM_THREADS` or all cores), whose workers and caller spin-wait
/// (25,000 spins) around each op, beside rayon's pool that runs the matrix products. On this 2-core
/// machine the two pools' spinning threads take the cores from each other: `perf` put ~60 % of a t2m
/// training step in `BarrierGuard::drop` and the pool workers' spin loop. With one element-wise thread
/// (matrix products still on rayon's threads) the t2m step went from 1.8 s to 0.46 s and 100 sampling
/// steps from 4.0 s to 2.2 s under load (benches/README.md). Sampling has its own set-up,
/// [`configure_inference_threads`]. Results are bit-identical: the element-wise kernels compute each
/// element on its own (tests/candle_threads.rs).
pub fn configure_cpu_threads() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // Single-threaded at this point (start of main), so setting the environment is sound.
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
}

/// Runs `f` (a training job) on a rayon pool of all cores (`RAYON_NUM_THREADS` if set) whose
/// first worker is the thread that runs it, so the step's own work and its parallel parts (matrix
/// products, the fused kernels' row blocks, AdamW) share the pool's threads instead of a blocked
/// caller handing every parallel op to the pool and waiting: the four stages' steps took 1.70–1.74 s
/// this way against 1.96–2.02 s from the main thread (`flexmogen bench --train`, alternated runs).
pub fn on_training_threads<R: Send>(f: impl FnOnce() -> R + Send) -> anyhow::Result<R> {
    let pool = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("train-{i}"))
        .build()?;
    Ok(pool.install(f))
}

/// Sampling: one thread per matrix product, and the denoiser's own split of each step into
/// independent units (CFG rows × chunks) over the cores instead ([`inference::compute_threads`]).
/// Call once at start-up, before any tensor work; `RAYON_NUM_THREADS`, when set, wins.
///
/// At sampling sizes (150 rows × 256 wide) gemm's two-thread split lost to one thread (200 frames ×
/// 100 steps: 1.85 s with it, 1.69 s without; benches/README.md), because each product is too
/// small to amortize the hand-over. candle's element-wise pool follows `RAYON_NUM_THREADS` unless
/// `CANDLE_NUM_THREADS` is set, so it runs on the calling thread too.
pub fn configure_inference_threads() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // Single-threaded at this point (start of main), so setting the environment is sound.
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}
