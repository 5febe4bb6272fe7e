//! Banded attention against a dense, masked reference written in the paper's concatenation form.

use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use flexmogen::model::attention::{gpe, BandPlan, BandedAttention, SamBias};
use flexmogen::model::SeededRng;
use std::collections::HashMap;

fn rand_tensor(rng: &mut SeededRng, shape: &[usize], std: f64) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| (rng.normal() * std) as f32).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

fn make_attention(d: usize, heads: usize, k: usize, p: usize, seed: u64) -> BandedAttention {
    let mut rng = SeededRng::new(seed);
    let s = 1.0 / (d as f64).sqrt();
    let mut m = HashMap::new();
    for l in ["q", "k", "v", "o"] {
        m.insert(format!("{l}.weight"), rand_tensor(&mut rng, &[d, d], s));
        m.insert(format!("{l}.bias"), rand_tensor(&mut rng, &[d], 0.1));
    }
    m.insert(
        "rel_pos".into(),
        rand_tensor(&mut rng, &[2 * k + 1, p], 1.0),
    );
    m.insert("k_pos".into(), rand_tensor(&mut rng, &[d, p], 0.5));
    m.insert("v_pos".into(), rand_tensor(&mut rng, &[d, p], 0.5));
    let vb = VarBuilder::from_tensors(m, candle_core::DType::F32, &Device::Cpu);
    BandedAttention::new(d, heads, k, p, vb).unwrap()
}

fn mat(t: &Tensor) -> Vec<Vec<f64>> {
    t.to_vec2::<f32>()
        .unwrap()
        .into_iter()
        .map(|r| r.into_iter().map(|x| x as f64).collect())
        .collect()
}
fn vec1(t: &Tensor) -> Vec<f64> {
    t.to_vec1::<f32>()
        .unwrap()
        .into_iter()
        .map(|x| x as f64)
        .collect()
}
fn matvec(w: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
    w.iter()
        .map(|r| r.iter().zip(x).map(|(a, b)| a * b).sum())
        .collect()
}

/// y_i = Wo Σ_j softmax_j(q_i·k_j^(i)/√dh) v_j^(i) over ALL j with a −∞ mask outside ±K (and outside
/// `key_valid`), where k_j^(i) = [W^k_x | W^k_p] [x_j ‖ p_{j−i}] + b^k (+ Δk_j): the concatenation form.
fn dense_reference(
    a: &BandedAttention,
    x: &[Vec<f64>],
    dk: Option<&[Vec<f64>]>,
    key_valid: Option<&[bool]>,
) -> Vec<Vec<f64>> {
    let n = x.len();
    let d = x[0].len();
    let h = a.heads;
    let dh = d / h;
    let k = a.window as isize;
    let (wq, bq) = (mat(a.q.weight()), vec1(a.q.bias().unwrap()));
    let (wk, bk) = (mat(a.k.weight()), vec1(a.k.bias().unwrap()));
    let (wv, bv) = (mat(a.v.weight()), vec1(a.v.bias().unwrap()));
    let (wo, bo) = (mat(a.o.weight()), vec1(a.o.bias().unwrap()));
    let (wkp, wvp, pos) = (mat(&a.k_pos), mat(&a.v_pos), mat(&a.rel_pos));
    // Concatenated projection matrices W^k = [W^k_x | W^k_p], d × (d + p).
    let cat = |wx: &[Vec<f64>], wp: &[Vec<f64>]| -> Vec<Vec<f64>> {
        wx.iter()
            .zip(wp)
            .map(|(a, b)| a.iter().chain(b).copied().collect())
            .collect()
    };
    let (wk_full, wv_full) = (cat(&wk, &wkp), cat(&wv, &wvp));
    let mut out = Vec::new();
    for i in 0..n {
        let q: Vec<f64> = matvec(&wq, &x[i])
            .iter()
            .zip(&bq)
            .map(|(a, b)| a + b)
            .collect();
        let mut y = vec![0.0; d];
        for hh in 0..h {
            let r = hh * dh..(hh + 1) * dh;
            let mut logits = vec![f64::NEG_INFINITY; n];
            let mut vals = vec![vec![0.0; dh]; n];
            for j in 0..n {
                let off = j as isize - i as isize;
                if off.abs() > k || key_valid.is_some_and(|kv| !kv[j]) {
                    continue;
                }
                let xp: Vec<f64> = x[j]
                    .iter()
                    .chain(&pos[(off + k) as usize])
                    .copied()
                    .collect();
                let mut kj: Vec<f64> = matvec(&wk_full, &xp)
                    .iter()
                    .zip(&bk)
                    .map(|(a, b)| a + b)
                    .collect();
                let vj: Vec<f64> = matvec(&wv_full, &xp)
                    .iter()
                    .zip(&bv)
                    .map(|(a, b)| a + b)
                    .collect();
                if let Some(dk) = dk {
                    for (c, v) in kj.iter_mut().zip(&dk[j]) {
                        *c += v;
                    }
                }
                logits[j] = q[r.clone()]
                    .iter()
                    .zip(&kj[r.clone()])
                    .map(|(a, b)| a * b)
                    .sum::<f64>()
                    / (dh as f64).sqrt();
                vals[j] = vj[r.clone()].to_vec();
            }
            let m = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = logits.iter().map(|l| (l - m).exp()).collect();
            let z: f64 = e.iter().sum();
            for j in 0..n {
                for (c, v) in vals[j].iter().enumerate() {
                    y[r.start + c] += e[j] / z * v;
                }
            }
        }
        out.push(
            matvec(&wo, &y)
                .iter()
                .zip(&bo)
                .map(|(a, b)| a + b)
                .collect(),
        );
    }
    out
}

fn check(n: usize, k: usize, d: usize, heads: usize, with_dk: bool, with_mask: bool, seed: u64) {
    let p = 5;
    let a = make_attention(d, heads, k, p, seed);
    let mut rng = SeededRng::new(seed + 100);
    let b = 2;
    let x = rand_tensor(&mut rng, &[b, n, d], 1.0);
    let dk = rand_tensor(&mut rng, &[b, n, d], 0.5);
    let valid: Vec<Vec<bool>> = (0..b)
        .map(|bi| (0..n).map(|j| !(with_mask && (j + bi) % 3 == 1)).collect())
        .collect();
    let km: Vec<f32> = valid.iter().flatten().map(|&v| v as u8 as f32).collect();
    let km = Tensor::from_vec(km, (b, n), &Device::Cpu).unwrap();
    let zero = dk.zeros_like().unwrap();
    let sam = SamBias { dk: &dk, dv: &zero };
    let run = |a: &BandedAttention, plan: &BandPlan| {
        a.forward(&x, plan, with_dk.then_some(sam))
            .unwrap()
            .to_vec3::<f32>()
            .unwrap()
    };
    let plan = BandPlan::new(n, k, with_mask.then_some(&km), &Device::Cpu).unwrap();
    // The blocked composition (training's path, and any batch with a key mask).
    let y = run(&a, &plan);
    if !with_mask {
        // Sampling's path: q | k | v stacked and the fused band kernel, against the composition
        // here and (through it) the reference below.
        let mut fused = a.clone();
        fused.fuse_qkv().unwrap();
        let yf = run(&fused, &plan);
        let diff = y
            .iter()
            .flatten()
            .flatten()
            .zip(yf.iter().flatten().flatten())
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        assert!(diff <= 1e-5, "n={n} k={k}: fused vs composed {diff}");
    }
    let xs = x.to_vec3::<f32>().unwrap();
    let dks = dk.to_vec3::<f32>().unwrap();
    let mut worst = 0f64;
    for bi in 0..b {
        let xb: Vec<Vec<f64>> = xs[bi]
            .iter()
            .map(|r| r.iter().map(|&v| v as f64).collect())
            .collect();
        let dkb: Vec<Vec<f64>> = dks[bi]
            .iter()
            .map(|r| r.iter().map(|&v| v as f64).collect())
            .collect();
        let r = dense_reference(
            &a,
            &xb,
            with_dk.then_some(dkb.as_slice()),
            with_mask.then_some(valid[bi].as_slice()),
        );
        for (ri, yi) in r.iter().zip(&y[bi]) {
            for (u, v) in ri.iter().zip(yi) {
                worst = worst.max((u - *v as f64).abs());
            }
        }
    }
    assert!(
        worst <= 1e-5,
        "n={n} k={k}: banded vs dense max abs diff {worst}"
    );
}

#[test]
fn banded_equals_dense_concatenation_reference() {
    // Short (n < block), exact multiples, ragged ends, window wider than the sequence.
    for (n, k, seed) in [
        (1, 2, 1),
        (3, 2, 2),
        (8, 2, 3),
        (13, 3, 4),
        (40, 4, 5),
        (5, 8, 6),
        (37, 1, 7),
    ] {
        check(n, k, 8, 2, false, false, seed);
    }
}

#[test]
fn banded_equals_dense_with_key_bias_and_key_mask() {
    check(29, 3, 12, 3, true, false, 11);
    check(29, 3, 12, 3, true, true, 12);
    // Head width 32: the fused kernel's vector path (widths that are multiples of 16).
    check(21, 4, 64, 2, true, false, 13);
}

#[test]
fn gpe_is_one_at_the_ends_and_zero_inside() {
    let g = gpe(100, 0, 100, 8.0);
    assert_eq!(g[0], 1.0);
    assert_eq!(g[99], 1.0);
    assert!(g[4] > 0.0 && g[4] < 1.0);
    assert!(g[8..92].iter().all(|&v| v == 0.0));
    assert!(g.windows(2).take(8).all(|w| w[1] <= w[0]));
    // A slice of the sequence gets the same values as the full signal.
    assert_eq!(gpe(100, 90, 10, 8.0), g[90..].to_vec());
}
