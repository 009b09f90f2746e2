//! Helpers shared by the integration tests: fixture paths and `.npy` reading.

#![allow(dead_code)]

use std::path::PathBuf;

/// `tests/fixtures/parity/<case>/<file>`.
pub fn parity(case: &str, file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/parity")
        .join(case)
        .join(file)
}

/// A `.npy` array (float32, float64 or int64) as f64 values with its shape.
pub fn npy(path: &std::path::Path) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let fortran = npy.order() == npyz::Order::Fortran;
    let data = match npy.dtype().descr().trim_matches('\'') {
        "<f4" => npy
            .into_vec::<f32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect(),
        "<f8" => npy.into_vec::<f64>().unwrap(),
        "<i8" => npy
            .into_vec::<i64>()
            .unwrap()
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        other => panic!("{}: dtype {other}", path.display()),
    };
    if fortran {
        // column-major 2-D array (numpy's `.T` of a C array): reorder to row-major
        assert_eq!(
            shape.len(),
            2,
            "{}: Fortran order only handled for 2-D",
            path.display()
        );
        let (r, c) = (shape[0], shape[1]);
        let rows = (0..r * c).map(|k| data[(k % c) * r + k / c]).collect();
        return (shape, rows);
    }
    (shape, data)
}

/// A float `.npy` as an f32 candle tensor.
pub fn tensor(path: &std::path::Path) -> candle_core::Tensor {
    let (shape, data) = npy(path);
    let data: Vec<f32> = data.into_iter().map(|v| v as f32).collect();
    candle_core::Tensor::from_vec(data, shape, &candle_core::Device::Cpu).unwrap()
}

/// An int64 `.npy` of word ids as a u32 candle tensor.
pub fn ids(path: &std::path::Path) -> candle_core::Tensor {
    let (shape, data) = npy(path);
    let data: Vec<u32> = data.into_iter().map(|v| v as u32).collect();
    candle_core::Tensor::from_vec(data, shape, &candle_core::Device::Cpu).unwrap()
}

/// Max |a − b| over two equally long value lists.
pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length differs");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// A tensor's values as f64.
pub fn values(t: &candle_core::Tensor) -> Vec<f64> {
    t.flatten_all()
        .unwrap()
        .to_dtype(candle_core::DType::F64)
        .unwrap()
        .to_vec1::<f64>()
        .unwrap()
}

/// The three parity cases.
pub const CASES: [&str; 3] = ["context_seq2seq", "seq2seq_audio", "words_seq2seq"];
