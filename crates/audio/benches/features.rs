//! Features for 10 minutes of synthesised 44.1 kHz stereo speech-like audio, on one thread.
//!
//! `cargo bench -p gesturegen-audio --bench features`. Target: ≤ 9 ms per minute of audio for the
//! feature computation (python_speech_features + 5-frame averaging: about 180 ms per minute).
//! Each figure is given as wall time and, because the development machine is shared, as the CPU
//! time of the benchmark thread (`/proc/thread-self/schedstat`; it ticks in 4 ms steps when the
//! thread is not descheduled, so single runs are ±4 ms). The "10 s pieces" figure runs the same
//! 10 minutes as 60 cache-sized pieces: the arithmetic without streaming 211 MB from memory.
//!
//! Measured on the shared 2-core development machine (Xeon with AVX-512; other virtual machines
//! share its memory bandwidth, so figures move by up to ±15 % from minute to minute), per 10
//! minutes of audio: the range of criterion's estimates over 4 full runs at different moments
//! (and one run of `features_20fps` alone), back to back per kernel. `GESTUREGEN_ISA=avx2`
//! selects the per-frame rustfft kernel that AVX2-only CPUs run (and that every CPU ran before
//! the lanes kernel):
//!
//! | | per-frame kernel (AVX2) | lanes kernel (AVX-512) |
//! |---|---|---|
//! | `features_20fps`, wall | 111.9–136.4 ms | 70.7–88.5 ms (7.1–8.9 ms per minute) |
//! | `features_20fps`, thread CPU | 110.6–142.7 ms | 79.6–82.3 ms |
//! | the same in 10 s pieces, thread CPU | 107.8–133.1 ms | 76.5–82.7 ms |
//! | decode + `features_20fps`, thread CPU | 202–238 ms | 173–192 ms |
//!
//! Decoding alone (`decode_wav`) is 87–105 ms. Per 44.1 kHz frame the lanes kernel spends
//! (rdtsc, 8-frame batches, best case) ≈ 270 cycles on the pre-emphasis, ≈ 900 on the transposes
//! and the first FFT pass, ≈ 700 on the other two passes, ≈ 250 on the filterbank and ≈ 250 on
//! the logs and DCT, and ≈ 600 on the split into the power spectrum while it still walked
//! chained, filtered ranges; a precomputed step table took the whole extraction from ≈ 85 to
//! ≈ 70 ms (A/B of the two builds, median of 25 runs each, three times).

use std::hint::black_box;
use std::io::Cursor;
use std::path::Path;
use std::time::Duration;

use audio::{MfccExtractor, StereoMix, Wav};
use criterion::{Criterion, criterion_group, criterion_main};

const RATE: u32 = 44100;
const MINUTES: usize = 10;

/// Interleaved int16 stereo: a voiced-like harmonic tone with a syllable-rate envelope plus noise.
fn synth_stereo() -> Vec<i16> {
    let n = RATE as usize * 60 * MINUTES;
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut out = Vec::with_capacity(2 * n);
    for i in 0..n {
        let t = i as f64 / f64::from(RATE);
        let f0 = 120.0 + 30.0 * (2.0 * std::f64::consts::PI * 0.7 * t).sin();
        let voiced: f64 = (1..8)
            .map(|h| (2.0 * std::f64::consts::PI * f0 * h as f64 * t).sin() / h as f64)
            .sum();
        let envelope = (2.0 * std::f64::consts::PI * 4.0 * t).sin().abs();
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let noise = (rng >> 40) as f64 / (1u64 << 24) as f64 - 0.5;
        let s = 9000.0 * envelope * voiced + 600.0 * noise;
        out.push(s as i16);
        out.push((0.8 * s) as i16);
    }
    out
}

fn wav_bytes(samples: &[i16]) -> Vec<u8> {
    let spec = hound::WavSpec {
        channels: 2,
        sample_rate: RATE,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut bytes = Vec::new();
    let mut w = hound::WavWriter::new(Cursor::new(&mut bytes), spec).unwrap();
    for &s in samples {
        w.write_sample(s).unwrap();
    }
    w.finalize().unwrap();
    bytes
}

/// CPU time of the calling thread (Linux `schedstat`, ns resolution). The development machines
/// are shared by parallel builds; this excludes the time the benchmark waits for a core.
fn thread_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(Duration::from_nanos(
        stat.split_whitespace().next()?.parse().ok()?,
    ))
}

fn bench(c: &mut Criterion) {
    let bytes = wav_bytes(&synth_stereo());
    let wav = Wav::decode(&bytes, Path::new("synth.wav"), StereoMix::Wrap).unwrap();
    let mfcc = MfccExtractor::new(RATE).unwrap();
    let mut group = c.benchmark_group("10 min 44.1 kHz stereo");
    group.sample_size(10);
    group.bench_function("features_20fps", |b| {
        b.iter(|| black_box(mfcc.features_20fps(black_box(&wav.samples))))
    });
    if thread_cpu_time().is_some() {
        group.bench_function("features_20fps (thread CPU time)", |b| {
            b.iter_custom(|iters| {
                let start = thread_cpu_time().unwrap();
                for _ in 0..iters {
                    black_box(mfcc.features_20fps(black_box(&wav.samples)));
                }
                thread_cpu_time().unwrap() - start
            })
        });
    }
    if thread_cpu_time().is_some() {
        // The same 10 minutes as 60 pieces of 10 s: each piece (3.5 MB) stays in the cache, so
        // this is the arithmetic alone, without streaming the 211 MB from memory.
        let piece = wav.samples.len() / 60;
        group.bench_function("features_20fps in 10 s pieces (thread CPU time)", |b| {
            b.iter_custom(|iters| {
                let start = thread_cpu_time().unwrap();
                for _ in 0..iters {
                    for _ in 0..60 {
                        black_box(mfcc.features_20fps(black_box(&wav.samples[..piece])));
                    }
                }
                thread_cpu_time().unwrap() - start
            })
        });
    }
    if thread_cpu_time().is_some() {
        // The whole path of `gesturegen features`: decode + stereo mix + MFCC + 20-fps averaging.
        group.bench_function("decode + features_20fps (thread CPU time)", |b| {
            b.iter_custom(|iters| {
                let start = thread_cpu_time().unwrap();
                for _ in 0..iters {
                    let wav =
                        Wav::decode(black_box(&bytes), Path::new("synth.wav"), StereoMix::Wrap)
                            .unwrap();
                    black_box(mfcc.features_20fps(&wav.samples));
                }
                thread_cpu_time().unwrap() - start
            })
        });
    }
    group.bench_function("decode_wav", |b| {
        b.iter(|| {
            black_box(
                Wav::decode(black_box(&bytes), Path::new("synth.wav"), StereoMix::Wrap).unwrap(),
            )
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
