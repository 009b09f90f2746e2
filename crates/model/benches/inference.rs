//! Inference on 60 s of audio (1200 frames, 60 chunks) per model kind, random weights, one thread
//! (`RAYON_NUM_THREADS=1 CANDLE_NUM_THREADS=1`, the default here), model inference only: context
//! windows in, normalised poses out. Run with `cargo bench -p gesturegen-model --bench inference`.
//!
//! Each kind is timed twice: wall time, and the calling thread's CPU time (`/proc/thread-self/
//! schedstat`, Linux), which leaves out the time the benchmark waits for a core on a shared
//! machine; the fastest single run's CPU time is printed too (on a virtual machine even thread CPU
//! time includes time the host gave the core to others).
//!
//! Figures (Xeon, AVX-512, shared 2-core VM; mean wall / mean thread CPU / fastest thread CPU),
//! CPU kernels of `model::kernels`: ContextSeq2Seq 231 / 229 / 224 ms, audio-only Seq2Seq
//! 16.2 / 16.2 / 12.0 ms, Seq2Seq `--with_context` 220 / 224 / 216 ms, WordsSeq2Seq with context
//! 49 / 44 / 40 ms. Before them (candle operations, same machine): 1066 / 963 ms, 40.6 / 39.1 ms,
//! 1371 / 989 ms and 146 ms (wall). ContextSeq2Seq is ≈ 14 G multiply-adds per minute, 13.1 G of
//! them in the context encoder (61 context positions × 1200 frames × two 150-wide highway layers
//! and a GRU(150); the first highway layer runs once per frame); one core's FMA peak here is
//! ≈ 107 G/s, so ≈ 130 ms is the floor for the float32 maths, which the kernels run at ≈ 63 G/s.

use std::hint::black_box;
use std::time::Duration;

use candle_core::Device;
use criterion::{Criterion, criterion_group};
use model::{ChunkWords, Generator, Hparams, ModelKind, Tail};

const FRAMES: usize = 1200;

/// Context windows (N, 61, 26) as the audio crate builds them: frame i's window holds frames
/// i−30 … i+30 of one MFCC sequence, silence frames beyond its ends (spec §2).
fn windows() -> Vec<f32> {
    let mut silence = [0f32; 26];
    silence[0] = f64::EPSILON.ln() as f32;
    let mfcc: Vec<f32> = (0..FRAMES * 26)
        .map(|i| ((i * 7919 % 1000) as f32 / 50.0) - 10.0)
        .collect();
    let frame = |k: isize| -> &[f32] {
        if k < 0 || k >= FRAMES as isize {
            &silence
        } else {
            &mfcc[k as usize * 26..(k as usize + 1) * 26]
        }
    };
    (0..FRAMES as isize)
        .flat_map(|i| (i - 30..=i + 30).flat_map(move |k| frame(k).iter().copied()))
        .collect()
}

fn words(kind: ModelKind) -> Option<ChunkWords> {
    let chunks = FRAMES / 20;
    match kind {
        ModelKind::Context => Some(ChunkWords::PerFrame(
            (0..chunks)
                .map(|c| {
                    (0..20)
                        .map(|t| {
                            (0..6 + c % 4)
                                .map(|k| ((c * 31 + t * 7 + k) % 1000) as i64)
                                .collect()
                        })
                        .collect()
                })
                .collect(),
        )),
        ModelKind::Words | ModelKind::WordsContext => Some(ChunkWords::PerChunk(
            (0..chunks)
                .map(|c| {
                    (0..12 + c % 5)
                        .map(|k| ((c * 13 + k) % 1000) as i64)
                        .collect()
                })
                .collect(),
        )),
        ModelKind::Seq2Seq | ModelKind::Seq2SeqContext => None,
    }
}

/// CPU time of the calling thread (Linux `schedstat`, ns resolution). The development machines
/// are shared by parallel builds; this excludes the time the benchmark waits for a core. With one
/// thread (the target) all of the inference runs on the calling thread.
fn thread_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(Duration::from_nanos(
        stat.split_whitespace().next()?.parse().ok()?,
    ))
}

fn bench(c: &mut Criterion) {
    let x = windows();
    let mut group = c.benchmark_group("predict_60s");
    group.sample_size(10);
    for kind in [
        ModelKind::Context,
        ModelKind::Seq2Seq,
        ModelKind::Seq2SeqContext,
        ModelKind::WordsContext,
    ] {
        let hp = Hparams {
            kind,
            vocab_size: if kind.uses_words() { 1000 } else { 0 },
            predicted_poses: 20,
            previous_poses: 10,
        };
        let weights = Generator::random_weights(&hp, 1).unwrap();
        let generator = Generator::from_weights(&hp, &weights, &Device::Cpu).unwrap();
        let w = words(kind);
        let run = || black_box(generator.predict(&x, w.as_ref(), Tail::Drop).unwrap());
        group.bench_function(kind.name(), |b| b.iter(run));
        if thread_cpu_time().is_some() {
            // the fastest single run too: on a shared (virtual) machine even thread CPU time
            // includes time the host lent the core to others, the minimum is the robust figure
            let mut fastest = Duration::MAX;
            group.bench_function(format!("{} (thread CPU time)", kind.name()), |b| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        let start = thread_cpu_time().unwrap();
                        run();
                        let took = thread_cpu_time().unwrap() - start;
                        fastest = fastest.min(took);
                        total += took;
                    }
                    total
                })
            });
            if fastest < Duration::MAX {
                println!(
                    "predict_60s/{}: fastest run {:.2} ms thread CPU time",
                    kind.name(),
                    fastest.as_secs_f64() * 1e3
                );
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);

fn main() {
    for var in ["RAYON_NUM_THREADS", "CANDLE_NUM_THREADS"] {
        if std::env::var_os(var).is_none() {
            // SAFETY: set before any other thread exists; the target is single-thread inference.
            unsafe { std::env::set_var(var, "1") };
        }
    }
    benches();
    criterion::Criterion::default()
        .configure_from_args()
        .final_summary();
}
