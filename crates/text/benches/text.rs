//! GloVe reading (a synthetic 50 000-line, 100-d file in glove.6B's number format; the real
//! glove.6B.100d has 400 000 lines) and the word windows of one minute of speech for both models.

use std::hint::black_box;
use std::io::Write;

use criterion::{Criterion, criterion_group, criterion_main};
use text::{
    TimedWord, Transcript, Vocab, VocabKind, context_chunk_ids, read_glove, words_chunk_ids,
};

const LINES: usize = 50_000;

fn synthetic_glove() -> tempfile::NamedTempFile {
    let mut file = tempfile::NamedTempFile::new().unwrap();
    let mut out = std::io::BufWriter::new(file.as_file_mut());
    let mut state = 12345u64;
    for line in 0..LINES {
        write!(out, "w{line}").unwrap();
        for _ in 0..100 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let v = ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 2.0;
            write!(out, " {v:.6}").unwrap();
        }
        writeln!(out).unwrap();
    }
    drop(out);
    file
}

/// 150 words over 60 s, like conversational speech (2.5 words/s).
fn minute_of_speech() -> Transcript {
    Transcript {
        words: (0..150)
            .map(|i| TimedWord {
                word: format!("W{}", (i * 7919) % (LINES + 100)),
                start: i as f64 * 0.4,
                end: i as f64 * 0.4 + 0.3,
            })
            .collect(),
    }
}

fn bench(c: &mut Criterion) {
    let file = synthetic_glove();
    let mut group = c.benchmark_group("glove_50k_lines_100d");
    group.sample_size(10);
    group.bench_function("tokens_only", |b| {
        b.iter(|| read_glove(black_box(file.path()), false).unwrap())
    });
    group.bench_function("with_vectors", |b| {
        b.iter(|| read_glove(black_box(file.path()), true).unwrap())
    });
    let tokens = read_glove(file.path(), false).unwrap().tokens;
    group.bench_function("vocab_from_words", |b| {
        b.iter(|| Vocab::from_words(VocabKind::Context, black_box(tokens.clone())))
    });
    group.finish();

    let transcript = minute_of_speech();
    let context = Vocab::from_words(VocabKind::Context, tokens.clone());
    let words = Vocab::from_words(VocabKind::Words, tokens);
    c.bench_function("context_ids_60s_60_chunks", |b| {
        b.iter(|| {
            (0..60)
                .map(|k| context_chunk_ids(black_box(&transcript), &context, k * 20, 20))
                .collect::<Vec<_>>()
        })
    });
    c.bench_function("words_ids_60s_60_chunks", |b| {
        b.iter(|| {
            (0..60)
                .map(|k| words_chunk_ids(black_box(&transcript), &words, k * 20, 20))
                .collect::<Vec<_>>()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
