//! Features for 10 minutes of synthesised 44.1 kHz stereo speech-like audio, on one thread.
//!
//! `cargo bench -p gesturegen-audio --bench features`. Target: ≤ 9 ms per minute of audio for the
//! feature computation (python_speech_features + 5-frame averaging: about 180 ms per minute).
//! Each figure is given as wall time and, because the development machine is shared, as the CPU
//! time of the benchmark thread (`/proc/thread-self/schedstat`; it ticks in 4 ms steps when the
//! thread is not descheduled, so single runs are ±4 ms). The "10 s pieces" figure runs the same
//! 10 minutes as 60 cache-sized pieces: the arithmetic without streaming 211 MB from memory.
//!
//! Measured on the shared 2-core development machine (Xeon with AVX-512, AVX2 and FMA; other virtual
//! machines share its memory bandwidth, so figures move by up to ±15 % from minute to minute), per
//! 10 minutes of audio, one frame at a time through rustfft (which picks AVX at run time) and the
//! filterbank, logs and DCT compiled for AVX2:
//!
//! | | AVX2 build | portable build (`GESTUREGEN_ISA=portable`) |
//! |---|---|---|
//! | `features_20fps`, wall | 126.1 ms (12.6 ms per minute) | 126.2 ms |
//! | `features_20fps`, thread CPU | 123.1 ms | 131.6 ms |
//! | the same in 10 s pieces, thread CPU | 115.5–122.4 ms (3 runs) | 121.1–130.0 ms (3 runs) |
//! | decode + `features_20fps`, thread CPU | 286 ms | 296 ms |
//!
//! Until December 2026 an AVX-512 kernel computed 8 frames at once in vector lanes (a hand-written
//! radix-8 FFT, about 1 000 lines of `unsafe` code): 71–85 ms here against the 114–124 ms of this
//! per-frame path, measured back to back before it was removed — 4 ms per minute of audio, on
//! AVX-512 CPUs only, which did not pay for its weight (the scale issue's targets need streaming
//! decode and both cores instead).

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
