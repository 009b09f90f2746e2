//! Per-sequence metric cost on a Trinity-size sequence: 60 s at 60 fps, 57 joints.
//! Run: `cargo bench -p gesturegen-eval --bench metrics`.

use criterion::{Criterion, criterion_group, criterion_main};
use eval::{Motion, beat, cca, fgd, kinematics, positional};

fn sequence(frames: usize, joints: usize, phase: f64) -> Motion {
    let data = (0..frames)
        .flat_map(|t| {
            (0..joints).map(move |j| {
                let x = t as f64 / 60.0 + j as f64 * 0.1 + phase;
                [
                    10.0 * (1.3 * x).sin(),
                    100.0 + 5.0 * (0.7 * x).cos(),
                    3.0 * (2.1 * x).sin() * x.cos(),
                ]
            })
        })
        .collect();
    Motion::new(60.0, joints, data).unwrap()
}

fn bench(c: &mut Criterion) {
    let gt = sequence(3600, 57, 0.0);
    let pred = sequence(3600, 57, 0.4);
    c.bench_function("jerk + acceleration, 3600x57", |b| {
        b.iter(|| {
            kinematics::average_jerk(&pred, "b").unwrap()
                + kinematics::average_acceleration(&pred, "b").unwrap()
        })
    });
    c.bench_function("speed histogram, 3600x55", |b| {
        b.iter(|| {
            let mut h = kinematics::Histogram::new(kinematics::bin_edges(1.0, 59.0), 55);
            h.add(&pred, 1, 2).unwrap();
            h
        })
    });
    c.bench_function("APE + MAE, 3600x57", |b| {
        b.iter(|| positional::ape(&gt, &pred).unwrap() + positional::mae(&gt, &pred).unwrap())
    });
    c.bench_function("CCA refit, 3600 x 171 dims", |b| {
        b.iter(|| cca::cca(&gt, &pred).unwrap())
    });
    let onsets: Vec<f64> = (0..150).map(|k| k as f64 * 0.4).collect();
    let mean = beat::mean_joint_speeds([&gt]);
    c.bench_function("beat consistency, 3600x57, 150 onsets", |b| {
        b.iter(|| beat::beat_consistency(&pred, &onsets, &mean, 2).unwrap())
    });
    let audio: Vec<f64> = (0..16000 * 60)
        .map(|i| ((i as f64) * 0.05).sin() * ((i / 4000) % 2) as f64)
        .collect();
    c.bench_function("onsets, 60 s at 16 kHz", |b| {
        b.iter(|| beat::onset_times(&audio, 16000))
    });
    let a: Vec<Vec<f64>> = (0..300)
        .map(|i| {
            (0..32)
                .map(|d| ((i * 7 + d * 13) % 17) as f64 * 0.1)
                .collect()
        })
        .collect();
    let bset: Vec<Vec<f64>> = a
        .iter()
        .map(|r| r.iter().map(|v| v * 1.1 + 0.2).collect())
        .collect();
    c.bench_function("Fréchet distance, 300 x 32", |b| {
        b.iter(|| fgd::frechet_distance(&a, &bset).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
