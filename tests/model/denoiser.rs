//! Denoiser, SAM, CFG, chunking and determinism.

use candle_core::{Device, Tensor};
use flexmogen::inference::chunked::{
    forward_chunked, prefer_sharded, prepare_rows, split_work, PlanCache, Row,
};
use flexmogen::inference::{
    Conditions, Guidance, GuidedDenoiser, Model, SampleOptions, X0Predictor,
};
use flexmogen::model::amx::Precision;
use flexmogen::model::{weights, ModelConfig, SeededRng, WeightsSource};

fn max_abs(a: &Tensor, b: &Tensor) -> f32 {
    flexmogen::inference::max_abs_diff(a, b).unwrap()
}

/// A random model whose SAM gates are random too (so style actually changes the output).
fn model_with_live_sam(cfg: &ModelConfig, seed: u64) -> Model {
    let dev = Device::Cpu;
    let mut t = weights::random_tensors(cfg, seed, &dev).unwrap();
    let mut rng = SeededRng::new(seed ^ 0xabc);
    for (name, v) in t.iter_mut() {
        if name.contains("_gate.") {
            *v = (rng.randn(v.dims(), &dev).unwrap() * 0.05).unwrap();
        }
    }
    Model::from_tensors(cfg.clone(), t, WeightsSource::Random { seed }, &dev).unwrap()
}

fn conditions(model: &Model, tokens: usize, seed: u64) -> Conditions {
    let mut rng = SeededRng::new(seed);
    let mut c = Conditions::empty(tokens, model.config.text_dim, model.config.style_dim());
    let t1 = rng.normals(c.text_dim);
    let t2 = rng.normals(c.text_dim);
    let s1 = rng.normals(c.style_dim);
    let s2 = rng.normals(c.style_dim);
    // Two prompts, two styles switching at different tokens, and an unconditioned stretch.
    c.set_text(0..tokens / 2, &t1);
    c.set_text(tokens / 2..tokens - 3, &t2);
    c.set_style(2..tokens / 3, &s1);
    c.set_style(tokens / 3..tokens, &s2);
    c
}

#[test]
fn zero_gate_sam_leaves_the_output_exactly_unchanged() {
    let cfg = ModelConfig::tiny();
    let model = Model::random(&cfg, 3, &Device::Cpu).unwrap(); // gates zero-initialized
    let den = &model.nets.denoiser;
    let dev = Device::Cpu;
    let n = 23;
    let cond = conditions(&model, n, 5);
    let z = SeededRng::new(9)
        .randn(&[1, n, cfg.latent_dim()], &dev)
        .unwrap();
    let with_style = prepare_rows(
        den,
        &cond,
        &[Row {
            text: true,
            style: true,
        }],
        &dev,
    )
    .unwrap();
    assert!(with_style.sam.is_some());
    let mut no_style_cond = cond.clone();
    no_style_cond.has_style.iter_mut().for_each(|h| *h = false);
    let no_style = prepare_rows(
        den,
        &no_style_cond,
        &[Row {
            text: true,
            style: false,
        }],
        &dev,
    )
    .unwrap();
    assert!(no_style.sam.is_none(), "no style at all = SAM not run");
    let plans = PlanCache::default();
    let a = forward_chunked(den, &z, 500, &with_style, None, &plans, 1).unwrap();
    let b = forward_chunked(den, &z, 500, &no_style, None, &plans, 1).unwrap();
    assert_eq!(a.to_vec3::<f32>().unwrap(), b.to_vec3::<f32>().unwrap());

    // With live gates the style does change the output (the test above is not vacuous).
    let live = model_with_live_sam(&cfg, 3);
    let den = &live.nets.denoiser;
    let a = forward_chunked(
        den,
        &z,
        500,
        &prepare_rows(
            den,
            &cond,
            &[Row {
                text: true,
                style: true,
            }],
            &dev,
        )
        .unwrap(),
        None,
        &plans,
        1,
    )
    .unwrap();
    let b = forward_chunked(
        den,
        &z,
        500,
        &prepare_rows(
            den,
            &no_style_cond,
            &[Row {
                text: true,
                style: false,
            }],
            &dev,
        )
        .unwrap(),
        None,
        &plans,
        1,
    )
    .unwrap();
    assert!(max_abs(&a, &b) > 1e-4);
}

#[test]
fn cfg_with_unit_content_weight_and_no_style_is_the_conditional_pass() {
    let cfg = ModelConfig::tiny();
    let mut model = model_with_live_sam(&cfg, 4);
    // The formula is checked in f32: with bf16 tiles (the default on AMX CPUs) batched and separate
    // passes agreed only to 1.7e-4 once, in a full test run under load.
    model.set_precision(flexmogen::model::amx::Precision::F32);
    let den = &model.nets.denoiser;
    let dev = Device::Cpu;
    let n = 31;
    let cond = conditions(&model, n, 6);
    let z = SeededRng::new(1)
        .randn(&[1, n, cfg.latent_dim()], &dev)
        .unwrap();
    let g = Guidance {
        w_content: 1.0,
        w_style: 0.0,
        ..Guidance::default()
    };
    let guided = GuidedDenoiser::new(den, &cond, g, None, &dev).unwrap();
    assert_eq!(guided.rows(), 2);
    let a = guided.predict_x0(&z, 321).unwrap();
    let plain = prepare_rows(
        den,
        &cond,
        &[Row {
            text: true,
            style: false,
        }],
        &dev,
    )
    .unwrap();
    let b = forward_chunked(den, &z, 321, &plain, None, &PlanCache::default(), 1).unwrap();
    let d = max_abs(&a, &b);
    assert!(d <= 1e-5, "CFG(1, 0) vs G(c, ∅): {d}");

    // Full 3-row CFG is the formula applied to three separate passes: with the paper's style term
    // `G(∅,s) − G(∅,∅)`, and with the style direction taken given the prompt, `G(c,s) − G(c,∅)`.
    let pass = |text, style| {
        let p = prepare_rows(den, &cond, &[Row { text, style }], &dev).unwrap();
        forward_chunked(den, &z, 321, &p, None, &PlanCache::default(), 1).unwrap()
    };
    let (g0, gc, gs, gcs) = (
        pass(false, false),
        pass(true, false),
        pass(false, true),
        pass(true, true),
    );
    let batched_vs_passes = |style_given_text: bool, style_row: &Tensor, base: &Tensor| {
        let g = Guidance {
            style_given_text,
            ..Guidance::default()
        };
        let guided = GuidedDenoiser::new(den, &cond, g, None, &dev).unwrap();
        assert_eq!(guided.rows(), 3);
        let a = guided.predict_x0(&z, 321).unwrap();
        let expect = (&g0
            + ((&gc - &g0).unwrap() * g.w_content as f64).unwrap()
            + ((style_row - base).unwrap() * g.w_style as f64).unwrap())
        .unwrap();
        max_abs(&a, &expect)
    };
    let d = batched_vs_passes(false, &gs, &g0);
    assert!(d <= 1e-4, "batched CFG vs separate passes: {d}");
    let d = batched_vs_passes(true, &gcs, &gc);
    assert!(
        d <= 1e-4,
        "batched CFG (style given text) vs separate passes: {d}"
    );
    assert!(
        max_abs(&gcs, &gs) > 1e-4,
        "the style row must differ from G(∅,s)"
    );
}

#[test]
fn chunked_equals_full_pass_on_500_tokens_default_config() {
    let cfg = ModelConfig::default_cpu();
    let model = model_with_live_sam(&cfg, 7);
    let den = &model.nets.denoiser;
    let dev = Device::Cpu;
    let n = 500; // 2,000 frames
    let cond = conditions(&model, n, 8);
    let z = SeededRng::new(2)
        .randn(&[1, n, cfg.latent_dim()], &dev)
        .unwrap();
    let full = GuidedDenoiser::new(den, &cond, Guidance::default(), None, &dev)
        .unwrap()
        .with_threads(1);
    let chunked = GuidedDenoiser::new(den, &cond, Guidance::default(), Some(96), &dev)
        .unwrap()
        .with_threads(1);
    let a = full.predict_x0(&z, 700).unwrap();
    let b = chunked.predict_x0(&z, 700).unwrap();
    let d = max_abs(&a, &b);
    let scale = a
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    eprintln!("chunked vs full: max abs diff {d}, output max abs {scale}");
    assert!(
        d <= 1e-4,
        "chunked vs full max abs diff {d} (output max {scale})"
    );
}

#[test]
fn same_seed_same_output_bit_for_bit() {
    let cfg = ModelConfig::tiny();
    let model = model_with_live_sam(&cfg, 5);
    let frames = 60;
    let cond = conditions(&model, model.tokens_for(frames), 3);
    let mut opts = SampleOptions::default();
    opts.ddim.steps = 8;
    opts.ddim.eta = 0.5;
    opts.ddim.seed = 42;
    let run = |o: &SampleOptions| {
        model
            .generate(&cond, frames, o, &mut |_| {}, &|| false)
            .unwrap()
    };
    let a = run(&opts);
    let b = run(&opts);
    assert_eq!(a.frames, frames);
    assert_eq!(a.data.len(), frames * 134);
    assert!(a
        .data
        .iter()
        .zip(&b.data)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    opts.ddim.seed = 43;
    let c = run(&opts);
    assert_ne!(a.data, c.data);
}

#[test]
fn callback_sees_every_step_and_cancel_stops() {
    let cfg = ModelConfig::tiny();
    let model = Model::random(&cfg, 1, &Device::Cpu).unwrap();
    assert!(model.is_random_init());
    let cond = conditions(&model, 10, 1);
    let mut opts = SampleOptions::default();
    opts.ddim.steps = 5;
    let mut seen = Vec::new();
    model
        .sample(
            &cond,
            &opts,
            &mut |s| {
                assert_eq!(s.x0.dims(), &[1, 10, cfg.latent_dim()]);
                seen.push((s.step, s.steps));
                let preview = model.decode_preview(s.x0).unwrap();
                assert_eq!(preview.frames, 40);
            },
            &|| false,
        )
        .unwrap();
    assert_eq!(seen, (0..5).map(|i| (i, 5)).collect::<Vec<_>>());
    let count = std::cell::Cell::new(0);
    let r = model.sample(&cond, &opts, &mut |_| {}, &|| {
        count.set(count.get() + 1);
        count.get() > 2
    });
    assert!(matches!(
        r,
        Err(flexmogen::inference::InferenceError::Cancelled)
    ));
}

#[test]
fn a_step_split_over_threads_equals_one_pass() {
    let cfg = ModelConfig::default_cpu();
    let mut model = model_with_live_sam(&cfg, 5);
    let dev = Device::Cpu;
    // The splits change only the order of additions: equal to rounding in f32 and in bf16x3 tile
    // products (f32 without AMX). One bf16 rounding can flip where another did not, so the
    // default bf16 products agree only to bf16's precision.
    // 50 tokens (200 frames: the rows are split) and 300 tokens (the tokens are split).
    for (p, n) in [
        (Precision::F32, 50),
        (Precision::F32, 300),
        (Precision::Bf16x3, 50),
    ] {
        model.set_precision(p);
        let den = &model.nets.denoiser;
        let cond = conditions(&model, n, 9);
        let z = SeededRng::new(4)
            .randn(&[1, n, cfg.latent_dim()], &dev)
            .unwrap();
        let g = |threads| {
            GuidedDenoiser::new(den, &cond, Guidance::default(), Some(1024), &dev)
                .unwrap()
                .with_threads(threads)
                .predict_x0(&z, 400)
                .unwrap()
        };
        let one = g(1);
        for threads in [2, 3, 5] {
            let d = max_abs(&one, &g(threads));
            assert!(d <= 1e-4, "{p:?}, {n} tokens, {threads} threads vs 1: {d}");
        }
    }
}

#[test]
fn work_split_balances_rows_for_short_and_tokens_for_long_sequences() {
    let halo = 32;
    // One thread: one pass (or the memory chunks), never more.
    let (s, g) = split_work(800, 3, halo, Some(1024), 1);
    assert_eq!((s.len(), g), (1, vec![(0, 3)]));
    let (s, _) = split_work(3000, 3, halo, Some(1024), 1);
    assert_eq!(s.len(), 3);
    // 200 frames on 2 threads: the halo would cost more than a chunk, so the rows split 2 + 1.
    let (s, g) = split_work(50, 3, halo, Some(1024), 2);
    assert_eq!(s, vec![(0, 50, 0, 50)]);
    assert_eq!(g, vec![(0, 2), (2, 1)]);
    // ... which leaves one thread idle a third of the time: splitting each layer is preferred,
    // but not where rows divide evenly, nor on one thread.
    assert!(prefer_sharded(50, 3, halo, Some(1024), 2));
    assert!(prefer_sharded(50, 1, halo, Some(1024), 2));
    assert!(!prefer_sharded(50, 2, halo, Some(1024), 2));
    assert!(!prefer_sharded(50, 3, halo, Some(1024), 1));
    // 3,200 frames on 2 threads: two chunks of all three rows (2 × 432 token-rows each).
    let (s, g) = split_work(800, 3, halo, Some(1024), 2);
    assert_eq!(s, vec![(0, 400, 0, 432), (400, 800, 368, 800)]);
    assert_eq!(g, vec![(0, 3)]);
    // Every split covers every token exactly once, in order, and every row.
    for (n, rows, threads) in [(7, 1, 4), (50, 2, 3), (1000, 3, 8), (2500, 3, 2)] {
        let (s, g) = split_work(n, rows, halo, Some(1024), threads);
        assert_eq!(s.first().unwrap().0, 0);
        assert_eq!(s.last().unwrap().1, n);
        for w in s.windows(2) {
            assert_eq!(w[0].1, w[1].0);
        }
        for &(cs, ce, a, b) in &s {
            assert!(a <= cs && ce <= b && b - a <= 1024 + 2 * halo);
        }
        assert_eq!(g.iter().map(|&(_, l)| l).sum::<usize>(), rows);
    }
}

#[test]
fn layers_split_over_threads_equal_one_pass() {
    use flexmogen::inference::sharded::{forward_sharded, Shards};
    let cfg = ModelConfig::default_cpu();
    let mut model = model_with_live_sam(&cfg, 6);
    model.set_precision(Precision::Bf16x3); // see a_step_split_over_threads_equals_one_pass
    let den = &model.nets.denoiser;
    let dev = Device::Cpu;
    let n = 37;
    let cond = conditions(&model, n, 2);
    let rows = [
        Row {
            text: false,
            style: false,
        },
        Row {
            text: true,
            style: false,
        },
        Row {
            text: false,
            style: true,
        },
    ];
    let prep = prepare_rows(den, &cond, &rows, &dev).unwrap();
    assert!(prep.sam.is_some());
    let z = SeededRng::new(8)
        .randn(&[1, n, cfg.latent_dim()], &dev)
        .unwrap();
    let t = Tensor::new(&[250f32], &dev).unwrap();
    let plan = den.plan(n, None, &dev).unwrap();
    let one = den.forward_prepared(&z, &t, &prep, &plan).unwrap();
    // 2 threads: 2 + 2 heads; 3 threads: 2 + 1 + 1 heads and uneven MLP slices.
    for threads in [2, 3, 4] {
        let shards = Shards::new(den, threads).unwrap().unwrap();
        assert_eq!(shards.threads(), threads);
        let split = forward_sharded(den, &shards, &z, &t, &prep, &plan).unwrap();
        let d = max_abs(&one, &split);
        assert!(d <= 1e-4, "{threads} threads vs one pass: {d}");
    }
    // More threads than heads cannot be split by heads; one thread needs no split.
    assert!(Shards::new(den, 5).unwrap().is_none());
    assert!(Shards::new(den, 1).unwrap().is_none());
}

#[test]
fn an_error_in_one_shard_is_returned_without_hanging_the_others() {
    use flexmogen::inference::sharded::{forward_sharded, Shards};
    let cfg = ModelConfig::default_cpu();
    let model = model_with_live_sam(&cfg, 2);
    let den = &model.nets.denoiser;
    let dev = Device::Cpu;
    let n = 12;
    let cond = conditions(&model, n, 4);
    let rows = [Row {
        text: true,
        style: true,
    }];
    let mut prep = prepare_rows(den, &cond, &rows, &dev).unwrap();
    // SAM biases half as wide as the layers: the first shard's channels exist, the second's do not.
    let half = den.width / 2;
    for (k, v) in prep.sam.as_mut().unwrap().iter_mut() {
        *k = k.narrow(2, 0, half).unwrap();
        *v = v.narrow(2, 0, half).unwrap();
    }
    let z = SeededRng::new(1)
        .randn(&[1, n, cfg.latent_dim()], &dev)
        .unwrap();
    let t = Tensor::new(&[100f32], &dev).unwrap();
    let plan = den.plan(n, None, &dev).unwrap();
    let shards = Shards::new(den, 2).unwrap().unwrap();
    assert!(forward_sharded(den, &shards, &z, &t, &prep, &plan).is_err());
}
