//! `flexmogen::configure_cpu_threads` runs candle's element-wise kernels on one thread: this checks that
//! the number of element-wise threads does not change a training step's loss or any gradient, bit for
//! bit, on the default-size networks (activations far above candle's 64 Ki-element parallel threshold).
//! candle reads CANDLE_NUM_THREADS once per process, so the step runs in two child processes.
//! The same step also checks training's matrix products on AMX tiles (`amx::use_for_all_products`,
//! process-wide, so in child processes too) against gemm's.

use candle_core::{DType, Device, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use flexmogen::model::{ModelConfig, Networks};
use flexmogen::train::batch::Rng;
use std::collections::HashMap;

const CHILD: &str = "FLEXMOGEN_THREADS_CHILD_OUT";
const NAME: &str = "elementwise_threads_do_not_change_a_training_step";
/// The child's matrix-product precision (`f32`, `bf16x3`, `bf16`), installed as `flexmogen train` does.
const PRODUCTS: &str = "FLEXMOGEN_THREADS_CHILD_PRODUCTS";
const TILES: &str = "tile_products_keep_a_training_step_within_their_precision";

fn rand(rng: &mut Rng, shape: &[usize], scale: f32) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.normal() * scale).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// One deterministic step through all four networks; writes the loss and every gradient to `out`.
fn child(out: &str) {
    let dev = Device::Cpu;
    let cfg = ModelConfig::default_cpu();
    let varmap = VarMap::new();
    let nets = Networks::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &dev)).unwrap();
    let mut rng = Rng(3);
    let vars = {
        let data = varmap.data().lock().unwrap();
        let mut named: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        named
    };
    for (_, v) in &vars {
        let t = rand(&mut rng, v.dims(), 0.05);
        v.set(&t).unwrap();
    }
    let (b, n, c) = (4, 64, cfg.latent_dim());
    let z0 = rand(&mut rng, &[b, n, c], 1.0);
    let z_t = rand(&mut rng, &[b, n, c], 1.0);
    let t = Tensor::from_vec(vec![10f32, 300.0, 600.0, 990.0], b, &dev).unwrap();
    let text = rand(&mut rng, &[b, n, cfg.text_dim], 0.1);
    let style = rand(&mut rng, &[b, n, cfg.style_dim()], 1.0);
    let mask: Vec<f32> = (0..b * n).map(|i| (i % 7 != 0) as u8 as f32).collect();
    let mask = Tensor::from_vec(mask, (b, n), &dev).unwrap();
    let pred = nets
        .denoiser
        .forward(&z_t, &t, &text, &mask, Some((&style, &mask)), None)
        .unwrap();
    let x = nets.vae.decode(&pred).unwrap();
    let (mu, logvar) = nets.style_encoder.encode(&x).unwrap();
    let traj = x.narrow(2, 0, 6).unwrap();
    let rec = nets
        .style_decoder
        .forward(
            &traj,
            &mu,
            &text.narrow(1, 0, 1).unwrap().squeeze(1).unwrap(),
        )
        .unwrap();
    let (zm, _) = nets.vae.encode(&x).unwrap();
    let loss = (candle_nn::loss::mse(&pred, &z0).unwrap()
        + candle_nn::loss::mse(&rec, &x.detach()).unwrap()
        + (logvar
            .exp()
            .unwrap()
            .sum(D::Minus1)
            .unwrap()
            .mean_all()
            .unwrap()
            * 1e-3)
            .unwrap()
        + candle_nn::loss::mse(&zm, &z0).unwrap())
    .unwrap();
    let grads = loss.backward().unwrap();
    let mut all = HashMap::new();
    all.insert("loss".to_string(), loss.detach());
    for (name, v) in &vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            all.insert(name.clone(), g.clone());
        }
    }
    candle_core::safetensors::save(&all, out).unwrap();
}

/// [`child`] as a training command runs it: with `PRODUCTS` set, every product through the tiles
/// at that precision, on the training pool.
fn run_child(out: &str) {
    match std::env::var(PRODUCTS) {
        Ok(p) => {
            let p = flexmogen::model::amx::Precision::parse(&p).expect("a precision");
            flexmogen::model::amx::use_for_all_products(p);
            flexmogen::on_training_threads(|| child(out)).unwrap();
        }
        Err(_) => child(out),
    }
}

/// Runs test `name`'s child with `env` and reads back its loss and gradients.
fn step_in_child(
    name: &str,
    dir: &std::path::Path,
    tag: &str,
    env: &[(&str, &str)],
) -> HashMap<String, Tensor> {
    let out = dir.join(format!("grads_{tag}.safetensors"));
    let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
    cmd.args([name, "--exact", "--nocapture"])
        .env(CHILD, &out)
        .env("RAYON_NUM_THREADS", "2");
    for (k, v) in env {
        cmd.env(k, v);
    }
    assert!(cmd.status().unwrap().success(), "child {tag} failed");
    candle_core::safetensors::load(&out, &Device::Cpu).unwrap()
}

#[test]
fn tile_products_keep_a_training_step_within_their_precision() {
    if let Ok(out) = std::env::var(CHILD) {
        run_child(&out);
        return;
    }
    if !flexmogen::model::amx::available() {
        eprintln!("no AMX on this CPU: training's tile products not tested");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let gemm = step_in_child(TILES, dir.path(), "f32", &[(PRODUCTS, "f32")]);
    let flat = |m: &HashMap<String, Tensor>| -> Vec<f32> {
        let mut keys: Vec<_> = m.keys().filter(|k| *k != "loss").cloned().collect();
        keys.sort();
        keys.iter()
            .flat_map(|k| m[k].flatten_all().unwrap().to_vec1::<f32>().unwrap())
            .collect()
    };
    let reference = flat(&gemm);
    let norm = reference.iter().map(|x| x * x).sum::<f32>().sqrt();
    // bf16x3 is ≈ f32 (~16 bits per operand); one bf16 product keeps 8 bits, and moves a step's
    // gradients by a few per cent, as PyTorch's autocast does (benches/README.md).
    for (p, bound) in [("bf16x3", 1e-4), ("bf16", 0.05)] {
        let tiles = step_in_child(TILES, dir.path(), p, &[(PRODUCTS, p)]);
        assert_eq!(tiles.len(), gemm.len(), "{p}: not the same gradients");
        let v = flat(&tiles);
        let err = v
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f32>()
            .sqrt()
            / norm;
        eprintln!("{p} products: gradients {err:.2e} (relative L2) from gemm's");
        assert!(
            err < bound,
            "{p}: gradients {err} (relative L2) from gemm's"
        );
        let (la, lb) = (
            tiles["loss"].to_scalar::<f32>().unwrap(),
            gemm["loss"].to_scalar::<f32>().unwrap(),
        );
        assert!(
            ((la - lb) / lb).abs() < bound,
            "{p}: loss {la} against gemm's {lb}"
        );
        if p == "bf16" {
            assert!(
                err > 1e-5,
                "bf16 products left the gradients as gemm's: not on the tiles?"
            );
        }
    }
}

#[test]
fn elementwise_threads_do_not_change_a_training_step() {
    if let Ok(out) = std::env::var(CHILD) {
        run_child(&out);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut results = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.path().join(format!("grads{threads}.safetensors"));
        let status = std::process::Command::new(std::env::current_exe().unwrap())
            .args([NAME, "--exact", "--nocapture"])
            .env(CHILD, &out)
            .env("CANDLE_NUM_THREADS", threads)
            .env("RAYON_NUM_THREADS", "2")
            .status()
            .unwrap();
        assert!(status.success(), "child with {threads} threads failed");
        results.push(candle_core::safetensors::load(&out, &Device::Cpu).unwrap());
    }
    let (a, b) = (&results[0], &results[1]);
    assert!(a.len() > 300, "only {} gradients", a.len());
    assert_eq!(a.len(), b.len());
    for (k, ta) in a {
        let va: Vec<f32> = ta.flatten_all().unwrap().to_vec1().unwrap();
        let vb: Vec<f32> = b[k].flatten_all().unwrap().to_vec1().unwrap();
        assert!(
            va.iter().zip(&vb).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{k} differs between 1 and 2 element-wise threads"
        );
    }
}
