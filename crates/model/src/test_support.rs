//! What the unit tests of the fused training operations share: seeded random tensors and the
//! error measure their gradients are held to against candle's autograd.

use candle_core::{DType, Device, Tensor};

/// A CPU tensor of `shape` with values uniform in [offset − scale, offset + scale), from `seed`.
pub(crate) fn random(shape: &[usize], seed: u64, scale: f32, offset: f32) -> Tensor {
    let mut r = rng::SplitMix64::new(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| (r.next_f32() * 2.0 - 1.0) * scale + offset)
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// The largest difference between `a` and the reference `b`, relative to the largest magnitude
/// of `b`.
pub(crate) fn max_rel(a: &Tensor, b: &Tensor) -> f64 {
    let values = |t: &Tensor| -> Vec<f64> {
        let t = t.to_dtype(DType::F64).unwrap();
        t.flatten_all().unwrap().to_vec1().unwrap()
    };
    let (a, b) = (values(a), values(b));
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-12);
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs() / scale)
        .fold(0f64, f64::max)
}
