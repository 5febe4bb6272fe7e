//! The fused softmax and layer norm that training uses (`inference::kernels`), against candle's
//! composed ops (values and gradients) and against finite differences.

use candle_core::{Device, Tensor, Var, D};
use flexmogen::model::attention::LayerNorm;
use flexmogen::model::kernels;

fn max_abs(a: &Tensor, b: &Tensor) -> f32 {
    flexmogen::inference::max_abs_diff(a, b).unwrap()
}

fn randn(shape: &[usize], scale: f64) -> Tensor {
    (Tensor::randn(0f32, 1., shape, &Device::Cpu).unwrap() * scale).unwrap()
}

/// `Σ f(x) ⊙ w` for a fixed random `w`: a scalar whose gradient reaches every output element.
fn weighted(y: &Tensor, w: &Tensor) -> Tensor {
    (y * w).unwrap().sum_all().unwrap()
}

/// Central differences of `f` at `x` for a few elements, against the analytic gradient `g`.
fn finite_difference_error(x: &Tensor, g: &Tensor, f: &dyn Fn(&Tensor) -> f32) -> f32 {
    let v: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
    let gv: Vec<f32> = g.flatten_all().unwrap().to_vec1().unwrap();
    let eps = 1e-2f32;
    let mut err = 0f32;
    for i in (0..v.len()).step_by(v.len().div_ceil(40)) {
        let at = |d: f32| {
            let mut m = v.clone();
            m[i] += d;
            f(&Tensor::from_vec(m, x.shape(), &Device::Cpu).unwrap())
        };
        let fd = (at(eps) - at(-eps)) / (2.0 * eps);
        err = err.max((fd - gv[i]).abs() / (1.0 + gv[i].abs()));
    }
    err
}

#[test]
fn fused_softmax_matches_the_composed_ops_and_finite_differences() {
    // The attention's shape: rows of 32 key columns, some masked with a large negative logit; 150
    // rows, so the rows are split over rayon's threads.
    let x0 = randn(&[3, 50, 32], 3.0);
    let mask: Vec<f32> = (0..3 * 50 * 32)
        .map(|i| if i % 32 > 20 { -1e30 } else { 0.0 })
        .collect();
    let x0 = (x0 + Tensor::from_vec(mask, (3, 50, 32), &Device::Cpu).unwrap()).unwrap();
    let w = randn(&[3, 50, 32], 1.0);
    let x = Var::from_tensor(&x0).unwrap();
    let fused = kernels::softmax_last_dim_train(x.as_tensor())
        .unwrap()
        .unwrap();
    let composed = candle_nn::ops::softmax(x.as_tensor(), D::Minus1).unwrap();
    assert!(max_abs(&fused, &composed) < 1e-6);
    let gf = weighted(&fused, &w).backward().unwrap();
    let gc = weighted(&composed, &w).backward().unwrap();
    let (gf, gc) = (gf.get(&x).unwrap(), gc.get(&x).unwrap());
    let d = max_abs(gf, gc);
    assert!(d < 1e-5, "softmax gradient vs composed ops: {d}");
    let f = |t: &Tensor| {
        weighted(&kernels::softmax_last_dim_train(t).unwrap().unwrap(), &w)
            .to_scalar::<f32>()
            .unwrap()
    };
    let e = finite_difference_error(x.as_tensor(), gf, &f);
    assert!(e < 2e-2, "softmax gradient vs finite differences: {e}");
}

#[test]
fn fused_layer_norm_matches_the_composed_ops_and_finite_differences() {
    // 160 rows: split over rayon's threads, the weight and bias gradients summed over the parts.
    let x = Var::from_tensor(&(randn(&[4, 40, 48], 2.0) + 0.5).unwrap()).unwrap();
    let wv = Var::from_tensor(&(randn(&[48], 0.3) + 1.0).unwrap()).unwrap();
    let bv = Var::from_tensor(&randn(&[48], 0.3)).unwrap();
    let ln = LayerNorm {
        weight: wv.as_tensor().clone(),
        bias: bv.as_tensor().clone(),
        eps: 1e-5,
    };
    let w = randn(&[4, 40, 48], 1.0);
    let fused = kernels::layer_norm_train(x.as_tensor(), &ln.weight, &ln.bias, 1e-5)
        .unwrap()
        .unwrap();
    let composed = ln.forward_composed(x.as_tensor()).unwrap();
    assert!(max_abs(&fused, &composed) < 1e-5);
    let gf = weighted(&fused, &w).backward().unwrap();
    let gc = weighted(&composed, &w).backward().unwrap();
    for (name, v) in [("x", &x), ("weight", &wv), ("bias", &bv)] {
        let d = max_abs(gf.get(v).unwrap(), gc.get(v).unwrap());
        assert!(d < 1e-4, "layer norm {name} gradient vs composed ops: {d}");
    }
    let f = |t: &Tensor| {
        let y = kernels::layer_norm_train(t, &ln.weight, &ln.bias, 1e-5)
            .unwrap()
            .unwrap();
        weighted(&y, &w).to_scalar::<f32>().unwrap()
    };
    let e = finite_difference_error(x.as_tensor(), gf.get(&x).unwrap(), &f);
    assert!(e < 2e-2, "layer norm x gradient vs finite differences: {e}");
    let fw = |t: &Tensor| {
        let y = kernels::layer_norm_train(x.as_tensor(), t, &ln.bias, 1e-5)
            .unwrap()
            .unwrap();
        weighted(&y, &w).to_scalar::<f32>().unwrap()
    };
    let e = finite_difference_error(wv.as_tensor(), gf.get(&wv).unwrap(), &fw);
    assert!(
        e < 2e-2,
        "layer norm weight gradient vs finite differences: {e}"
    );
}

#[test]
fn a_module_layer_norm_trains_through_the_fused_kernel() {
    // LayerNorm::forward with a tracked input takes the fused kernel and still gives gradients.
    let x = Var::from_tensor(&randn(&[2, 3, 16], 1.0)).unwrap();
    let wv = Var::from_tensor(&Tensor::ones(16, candle_core::DType::F32, &Device::Cpu).unwrap())
        .unwrap();
    let ln = LayerNorm {
        weight: wv.as_tensor().clone(),
        bias: Tensor::zeros(16, candle_core::DType::F32, &Device::Cpu).unwrap(),
        eps: 1e-5,
    };
    let y = candle_core::Module::forward(&ln, x.as_tensor()).unwrap();
    let g = weighted(&y, &randn(&[2, 3, 16], 1.0)).backward().unwrap();
    assert!(g.get(&x).is_some() && g.get(&wv).is_some());
}

/// The fused band op (`model::band_grad`, what `BandedAttention::forward` runs in training) against
/// the blocked, skewed composition: values and the gradient of every input and parameter, with and
/// without SAM's per-token biases, at head widths that take the vector loops (64, 16) and their
/// remainder (12), sequences shorter than the window and not a multiple of the query block.
#[test]
fn fused_banded_attention_matches_the_composed_ops() {
    use candle_nn::{VarBuilder, VarMap};
    use flexmogen::model::attention::{BandPlan, BandedAttention, SamBias};
    for (rows, n, d, heads, window) in [
        (3, 13, 64, 4, 3),
        (2, 40, 256, 4, 8),
        (2, 5, 48, 4, 8),
        (1, 1, 32, 2, 2),
    ] {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, candle_core::DType::F32, &Device::Cpu);
        let att = BandedAttention::new(d, heads, window, 16, vb).unwrap();
        let x = Var::from_tensor(&randn(&[rows, n, d], 1.0)).unwrap();
        let dk = Var::from_tensor(&randn(&[rows, n, d], 0.5)).unwrap();
        let dv = Var::from_tensor(&randn(&[rows, n, d], 0.5)).unwrap();
        let w = randn(&[rows, n, d], 1.0);
        let plan = BandPlan::new(n, window, None, &Device::Cpu).unwrap();
        for with_sam in [false, true] {
            let sam = with_sam.then(|| SamBias {
                dk: dk.as_tensor(),
                dv: dv.as_tensor(),
            });
            let fused = att.forward(x.as_tensor(), &plan, sam).unwrap();
            let composed = att.forward_composed(x.as_tensor(), &plan, sam).unwrap();
            let what = format!("{rows}×{n}×{d}, {heads} heads, window {window}, SAM {with_sam}");
            let dy = max_abs(&fused, &composed);
            assert!(dy < 1e-5, "{what}: output differs by {dy}");
            let gf = weighted(&fused, &w).backward().unwrap();
            let gc = weighted(&composed, &w).backward().unwrap();
            let mut vars: Vec<(String, Var)> = vec![("x".into(), x.clone())];
            if with_sam {
                vars.push(("dk".into(), dk.clone()));
                vars.push(("dv".into(), dv.clone()));
            }
            for (name, v) in vm.data().lock().unwrap().iter() {
                vars.push((name.clone(), v.clone()));
            }
            let scale = |t: &Tensor| {
                t.abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            // Each error is measured against the larger of its own scale and a thousandth of the
            // largest gradient; the key bias's gradient is zero but for rounding (a shift of every
            // key leaves the softmax as it is), so both must be that, not equal.
            let largest = vars
                .iter()
                .filter_map(|(_, v)| gc.get(v).map(scale))
                .fold(0f32, f32::max);
            for (name, v) in &vars {
                let (a, b) = (gf.get(v), gc.get(v));
                let (Some(a), Some(b)) = (a, b) else {
                    panic!("{what}: {name} has a gradient in only one of the two")
                };
                if name.ends_with("k.bias") {
                    let (sa, sb) = (scale(a), scale(b));
                    assert!(
                        sa.max(sb) < 1e-4 * largest,
                        "{what}: key bias gradient {sa} (composed {sb}), largest {largest}"
                    );
                    continue;
                }
                let e = max_abs(a, b) / scale(b).max(1e-3 * largest);
                assert!(
                    e < 1e-4,
                    "{what}: {name} gradient differs by {e} of its scale"
                );
            }
        }
    }
}

#[test]
fn fused_silu_matches_candles_and_finite_differences() {
    // 3 × 50 × 700 values: split over rayon's threads in blocks, with a remainder block.
    let x = Var::from_tensor(&randn(&[3, 50, 700], 3.0)).unwrap();
    let w = randn(&[3, 50, 700], 1.0);
    let fused = kernels::silu_train(x.as_tensor()).unwrap().unwrap();
    let composed = x.as_tensor().silu().unwrap();
    let dy = max_abs(&fused, &composed);
    assert!(dy < 1e-5, "silu values differ by {dy}");
    let gf = weighted(&fused, &w).backward().unwrap();
    let gc = weighted(&composed, &w).backward().unwrap();
    let d = max_abs(gf.get(&x).unwrap(), gc.get(&x).unwrap());
    assert!(d < 1e-5, "silu gradient vs candle's: {d}");
    let f = |t: &Tensor| {
        weighted(&kernels::silu_train(t).unwrap().unwrap(), &w)
            .to_scalar::<f32>()
            .unwrap()
    };
    let e = finite_difference_error(x.as_tensor(), gf.get(&x).unwrap(), &f);
    assert!(e < 2e-2, "silu gradient vs finite differences: {e}");
}
