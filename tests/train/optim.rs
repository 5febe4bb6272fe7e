//! The in-place AdamW (`train::optim`) against candle-nn's: the same parameters after several steps
//! with weight decay and a learning rate that changes, on parameters large enough to be split over
//! rayon's threads and small ones, one of them without a gradient.

use candle_core::{Device, Tensor, Var};
use candle_nn::{Optimizer, ParamsAdamW};

fn vars(seed: u64) -> Vec<Var> {
    let mut rng = flexmogen::model::SeededRng::new(seed);
    [vec![300_000], vec![256, 33], vec![7], vec![5]]
        .into_iter()
        .map(|shape: Vec<usize>| {
            let n: usize = shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu).unwrap()).unwrap()
        })
        .collect()
}

/// A loss whose gradient differs per element and per step: `Σ w ⊙ θ²` over all but the last
/// variable (which gets no gradient and must stay as it is).
fn loss(vs: &[Var], ws: &[Tensor]) -> Tensor {
    let mut total = Tensor::zeros((), candle_core::DType::F32, &Device::Cpu).unwrap();
    for (v, w) in vs[..vs.len() - 1].iter().zip(ws) {
        let term = (v.as_tensor().sqr().unwrap() * w)
            .unwrap()
            .sum_all()
            .unwrap();
        total = (total + term).unwrap();
    }
    total
}

#[test]
fn in_place_adamw_takes_candles_steps() {
    let params = ParamsAdamW {
        lr: 3e-3,
        weight_decay: 0.01,
        ..Default::default()
    };
    let (ours, theirs) = (vars(5), vars(5));
    let mut a = flexmogen::train::optim::AdamW::new(ours.clone(), params.clone()).unwrap();
    let mut b = candle_nn::AdamW::new(theirs.clone(), params).unwrap();
    let before: Vec<f32> = ours[3].as_tensor().to_vec1().unwrap();
    for step in 0..5 {
        a.set_learning_rate(3e-3 / (1.0 + step as f64));
        b.set_learning_rate(3e-3 / (1.0 + step as f64));
        let ws: Vec<Tensor> = ours
            .iter()
            .map(|v| {
                (Tensor::rand(0f32, 1., v.shape(), &Device::Cpu).unwrap() + step as f64).unwrap()
            })
            .collect();
        a.step(&loss(&ours, &ws).backward().unwrap()).unwrap();
        b.step(&loss(&theirs, &ws).backward().unwrap()).unwrap();
    }
    for (i, (o, t)) in ours.iter().zip(&theirs).enumerate() {
        let d = flexmogen::inference::max_abs_diff(o.as_tensor(), t.as_tensor()).unwrap();
        assert!(d < 1e-6, "parameter {i}: {d} from candle-nn's AdamW");
    }
    let moved =
        flexmogen::inference::max_abs_diff(ours[0].as_tensor(), &vars(5)[0].as_tensor().clone())
            .unwrap();
    assert!(moved > 1e-3, "the large parameter moved by only {moved}");
    let after: Vec<f32> = ours[3].as_tensor().to_vec1().unwrap();
    assert_eq!(before, after, "a parameter without a gradient was changed");
}
