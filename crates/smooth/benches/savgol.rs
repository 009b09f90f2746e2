//! Smoothing one minute of predicted motion (1200 frames × 45 features at 20 fps) with (9, 3).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let data: Vec<f64> = (0..1200 * 45)
        .map(|i| ((i * 37) % 101) as f64 / 101.0)
        .collect();
    let sg = smooth::SavitzkyGolay::new(9, 3).unwrap();
    c.bench_function("savgol_9_3_1200x45", |b| {
        b.iter(|| sg.filter_columns(black_box(&data), 45).unwrap())
    });
    c.bench_function("savgol_new_9_3", |b| {
        b.iter(|| smooth::SavitzkyGolay::new(black_box(9), black_box(3)).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
