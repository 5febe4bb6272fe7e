#[test]
#[ignore]
fn time_strided() {
    use flexmogen::model::amx::{self, Strided};
    use std::time::Instant;
    let (m, k, n) = (640usize, 256usize, 768usize);
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut out = vec![0f32; m * n];
    for (name, sa, sb) in [
        ("rowrow", Strided { v: &a, rs: k, cs: 1 }, Strided { v: &b, rs: n, cs: 1 }),
        ("row,bT", Strided { v: &a, rs: k, cs: 1 }, Strided { v: &b, rs: 1, cs: k }),
        ("aT,row", Strided { v: &a, rs: 1, cs: m }, Strided { v: &b, rs: n, cs: 1 }),
    ] {
        for three in [true, false] {
            let t = Instant::now();
            for _ in 0..20 {
                amx::matmul_strided(m, n, k, sa, sb, three, &mut out);
            }
            eprintln!("{name} three {three}: {:.3} ms", t.elapsed().as_secs_f64() * 1000.0 / 20.0);
        }
    }
    let ta = candle_core::Tensor::from_vec(a.clone(), (m, k), &candle_core::Device::Cpu).unwrap();
    let tb = candle_core::Tensor::from_vec(b.clone(), (k, n), &candle_core::Device::Cpu).unwrap();
    let t = Instant::now();
    for _ in 0..20 {
        let _ = ta.matmul(&tb).unwrap();
    }
    eprintln!("gemm: {:.3} ms", t.elapsed().as_secs_f64() * 1000.0 / 20.0);
}
