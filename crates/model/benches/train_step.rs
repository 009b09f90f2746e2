//! One training step (train-mode forward, the loss, backward, Adam) with a batch of 50 windows, for
//! the three models of the training-speed issue: the audio-only Seq2Seq, Seq2Seq with the context
//! encoder (`seq2seq-context`) and ContextSeq2Seq (`context`, a 1000-word vocabulary), random
//! weights and inputs, once with the fused CPU training operations (the default of `gesturegen
//! train`) and once with candle's autograd alone, with `train`'s allocator setting
//! (`model::train::keep_freed_memory`). Prints the median and the fastest timed step.
//!
//! ```text
//! RAYON_NUM_THREADS=1 cargo bench -p gesturegen-model --bench train_step
//! RAYON_NUM_THREADS=2 cargo bench -p gesturegen-model --bench train_step
//! ```
//! The thread count comes from `RAYON_NUM_THREADS` (default 1); candle's products and the fused
//! training kernels both follow it. Candle's own pool for its element-wise operations runs on the
//! calling thread, as in `gesturegen train`, unless `CANDLE_NUM_THREADS` is set. `GESTUREGEN_ISA=avx2` measures the AVX2
//! path on an AVX-512 machine. `TRAIN_STEP_STEPS=N` sets the number of timed steps (default 5);
//! `TRAIN_STEP_MODELS=seq2seq,context` picks models (`words`, WordsSeq2Seq on centre frames, runs
//! only when named) and `TRAIN_STEP_CANDLE=0` skips the (slow) candle-autograd runs.

use std::time::{Duration, Instant};

use candle_core::{Device, Tensor};
use model::ModelKind;
use model::dataset::Batch;
use model::train::{TrainConfig, Trainer};

const BATCH: usize = 50;
const VOCAB: usize = 1000;
const WORD_SLOTS: usize = 8;

fn uniform(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut r = rng::SplitMix64::new(seed);
    (0..n).map(|_| (r.next_f32() * 2.0 - 1.0) * scale).collect()
}

fn batch(kind: ModelKind) -> Batch {
    let dev = Device::Cpu;
    let x = if kind.uses_context_windows() {
        Tensor::from_vec(
            uniform(20 * BATCH * 61 * 26, 1, 3.0),
            (20, BATCH, 61, 26),
            &dev,
        )
    } else {
        Tensor::from_vec(uniform(20 * BATCH * 26, 1, 3.0), (20, BATCH, 26), &dev)
    }
    .unwrap();
    let p = Tensor::from_vec(uniform(10 * BATCH * 45, 2, 0.5), (10, BATCH, 45), &dev).unwrap();
    let y = Tensor::from_vec(uniform(20 * BATCH * 45, 3, 0.5), (20, BATCH, 45), &dev).unwrap();
    let w = kind.uses_words().then(|| {
        let ids: Vec<u32> = (0..20 * BATCH * WORD_SLOTS)
            .map(|i| (i * 7919 % VOCAB) as u32)
            .collect();
        if kind.uses_context_windows() {
            // ContextSeq2Seq: the words of every frame, (T, B, W)
            Tensor::from_vec(ids, (20, BATCH, WORD_SLOTS), &dev).unwrap()
        } else {
            // WordsSeq2Seq: the words of each chunk, (L, B)
            Tensor::from_vec(ids[..20 * BATCH].to_vec(), (20, BATCH), &dev).unwrap()
        }
    });
    Batch { w, x, p, y }
}

fn main() {
    // `cargo bench` passes `--bench`; there is nothing to filter
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "1".into());
    // SAFETY: set before any other thread of this process exists.
    unsafe {
        std::env::set_var("RAYON_NUM_THREADS", &threads);
        // as `gesturegen train`: candle's element-wise pool on the calling thread unless set
        if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
            std::env::set_var("CANDLE_NUM_THREADS", "1");
        }
    }
    // as `gesturegen train` does
    model::train::keep_freed_memory();
    let steps: usize = std::env::var("TRAIN_STEP_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    println!(
        "train_step: batch {BATCH}, {threads} thread(s), instruction set {:?}, {steps} timed steps after one warm-up",
        isa::Isa::detect()
    );
    let models = std::env::var("TRAIN_STEP_MODELS").ok();
    let with_candle = std::env::var("TRAIN_STEP_CANDLE").map_or(true, |v| v != "0");
    // the three models of the training-speed issue, and `words` when it is named
    for (kind, candle) in [
        ModelKind::Seq2Seq,
        ModelKind::Seq2SeqContext,
        ModelKind::Context,
        ModelKind::Words,
    ]
    .into_iter()
    .filter(|k| match models.as_deref() {
        Some(m) => m.split(',').any(|name| name == k.name()),
        None => *k != ModelKind::Words,
    })
    .flat_map(|k| [(k, false), (k, true)])
    .filter(|&(_, candle)| with_candle || !candle)
    {
        let table = kind.uses_words().then(|| uniform(VOCAB * 100, 4, 0.5));
        let mut trainer = Trainer::new(kind, 0, TrainConfig::default(), table.as_deref()).unwrap();
        let b = batch(kind);
        let mut step = || {
            if candle {
                model::cpu::with_candle_autograd(|| trainer.train_step(&b).unwrap());
            } else {
                trainer.train_step(&b).unwrap();
            }
        };
        step();
        let mut cpu = Vec::new();
        let mut times: Vec<Duration> = (0..steps)
            .map(|_| {
                let (t, c) = (Instant::now(), process_cpu_seconds());
                step();
                cpu.push(process_cpu_seconds() - c);
                t.elapsed()
            })
            .collect();
        times.sort();
        cpu.sort_by(f64::total_cmp);
        println!(
            "train_step/{:16} {:22} median {:8.1} ms   fastest {:8.1} ms   CPU time (all threads) median {:8.1} ms",
            kind.name(),
            if candle {
                "(candle autograd)"
            } else {
                "(fused CPU operations)"
            },
            times[times.len() / 2].as_secs_f64() * 1e3,
            times[0].as_secs_f64() * 1e3,
            cpu[cpu.len() / 2] * 1e3
        );
    }
}

/// CPU time of the whole process so far (every thread), in seconds: less disturbed than the wall
/// time by other work on a shared machine.
fn process_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}
