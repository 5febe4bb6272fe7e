//! The conv1d gradients the evaluation classifiers train with, against finite differences.
//!
//! candle-core 0.11.1 multiplied by a strided kernel as if it were contiguous, and the kernel's
//! gradient is computed with the transposed (strided) output gradient as the kernel: every conv1d
//! weight gradient with batch > 1 was wrong. vendor/candle-core carries the fix (FLEXMOGEN_PATCH.md).

use candle_core::{DType, Device, Tensor, Var};

fn check(batch: usize, len: usize, stride: usize) -> (f64, f64) {
    let dev = Device::Cpu;
    let randn = |shape: (usize, usize, usize)| {
        Tensor::randn(0f32, 1., shape, &dev)
            .and_then(|t| t.to_dtype(DType::F64))
            .unwrap()
    };
    let x = Var::from_tensor(&randn((batch, 3, len))).unwrap();
    let k = Var::from_tensor(&randn((4, 3, 5))).unwrap();
    let y = x
        .as_tensor()
        .conv1d(k.as_tensor(), 2, stride, 1, 1)
        .unwrap();
    let (b, c, l) = y.dims3().unwrap();
    let w = randn((b, c, l));
    let f = |xx: &Tensor, kk: &Tensor| -> f64 {
        (xx.conv1d(kk, 2, stride, 1, 1).unwrap() * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    };
    let grads = (y * &w).unwrap().sum_all().unwrap().backward().unwrap();
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f64>().unwrap();
    let max_err = |var: &Var, other: &Tensor, first: bool| {
        let g = flat(grads.get(var.as_tensor()).unwrap());
        let v = flat(var.as_tensor());
        let eps = 1e-5;
        let mut err = 0f64;
        for i in 0..v.len() {
            let moved = |d: f64| {
                let mut m = v.clone();
                m[i] += d;
                let t = Tensor::from_vec(m, var.as_tensor().shape(), &dev).unwrap();
                if first {
                    f(&t, other)
                } else {
                    f(other, &t)
                }
            };
            err = err.max(((moved(eps) - moved(-eps)) / (2.0 * eps) - g[i]).abs());
        }
        err
    };
    (
        max_err(&x, k.as_tensor(), true),
        max_err(&k, x.as_tensor(), false),
    )
}

#[test]
fn conv1d_input_and_kernel_gradients_match_finite_differences() {
    for &(batch, len, stride) in &[(1, 12, 1), (2, 12, 1), (3, 13, 2), (2, 16, 2)] {
        let (dx, dk) = check(batch, len, stride);
        assert!(
            dx < 1e-6 && dk < 1e-6,
            "batch {batch}, length {len}, stride {stride}: input error {dx:.2e}, kernel error {dk:.2e}"
        );
    }
}

#[test]
fn conv1d_with_a_strided_kernel_equals_the_contiguous_kernel() {
    let dev = Device::Cpu;
    let x = Tensor::randn(0f32, 1., (2, 3, 12), &dev).unwrap();
    let g = Tensor::randn(0f32, 1., (2, 4, 12), &dev).unwrap();
    let strided = x
        .transpose(0, 1)
        .unwrap()
        .conv1d(&g.transpose(0, 1).unwrap(), 2, 1, 1, 1);
    let contiguous = x.transpose(0, 1).unwrap().conv1d(
        &g.transpose(0, 1).unwrap().contiguous().unwrap(),
        2,
        1,
        1,
        1,
    );
    let diff = (strided.unwrap() - contiguous.unwrap())
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert_eq!(diff, 0.0);
}
