//! Which words a model sees at which frame (spec §3.3), at FineMotion's 20 fps.

use crate::{Transcript, Vocab};

/// Frame rate the word windows are defined at.
pub const FPS: usize = 20;
/// ContextSeq2Seq looks this many frames to each side of a frame (`window_size // 2`, ±1.5 s).
pub const CONTEXT_HALF_WINDOW: usize = 30;
/// WordsSeq2Seq widens a chunk by this many seconds on each side.
pub const WORDS_MARGIN_S: f64 = 2.0;

// spec §3.3: `frame_time = 1. / fps`, the window bounds are integer frame counts times it.
const FRAME_TIME: f64 = 1.0 / FPS as f64;

fn context_bounds(frame: usize) -> (f64, f64) {
    let start = frame.saturating_sub(CONTEXT_HALF_WINDOW) as f64 * FRAME_TIME;
    let end = (frame + CONTEXT_HALF_WINDOW) as f64 * FRAME_TIME;
    (start, end)
}

/// ContextSeq2Seq's word ids of one frame: the words lying wholly within ±1.5 s of it (left edge
/// clamped at 0 s), in transcript order; possibly empty.
pub fn context_frame_ids(transcript: &Transcript, vocab: &Vocab, frame: usize) -> Vec<i64> {
    let (lo, hi) = context_bounds(frame);
    transcript
        .words
        .iter()
        .filter(|w| w.start >= lo && w.end <= hi)
        .map(|w| vocab.id(&w.word))
        .collect()
}

/// ContextSeq2Seq's `(chunk_len, W)` word ids of the chunk of frames `chunk_start..chunk_start +
/// chunk_len`, as the original dataset item: an empty frame becomes `[PAD]`, and every row is
/// right-padded with [`Vocab::PAD`] to the chunk's longest row (the model reads slot `W − 1`, so
/// this per-chunk padding changes its output; spec §3.3).
pub fn context_chunk_ids(
    transcript: &Transcript,
    vocab: &Vocab,
    chunk_start: usize,
    chunk_len: usize,
) -> Vec<Vec<i64>> {
    if chunk_len == 0 {
        return Vec::new();
    }
    // Bounds grow with the frame, so only the words inside the first frame's lower bound and the
    // last frame's upper bound can appear; look those up once.
    let (lo, _) = context_bounds(chunk_start);
    let (_, hi) = context_bounds(chunk_start + chunk_len - 1);
    let candidates: Vec<(f64, f64, i64)> = transcript
        .words
        .iter()
        .filter(|w| w.start >= lo && w.end <= hi)
        .map(|w| (w.start, w.end, vocab.id(&w.word)))
        .collect();
    let mut rows: Vec<Vec<i64>> = (chunk_start..chunk_start + chunk_len)
        .map(|frame| {
            let (lo, hi) = context_bounds(frame);
            let ids: Vec<i64> = candidates
                .iter()
                .filter(|(start, end, _)| *start >= lo && *end <= hi)
                .map(|&(_, _, id)| id)
                .collect();
            if ids.is_empty() {
                vec![Vocab::PAD]
            } else {
                ids
            }
        })
        .collect();
    let width = rows.iter().map(Vec::len).max().unwrap_or(1);
    for row in &mut rows {
        row.resize(width, Vocab::PAD);
    }
    rows
}

/// WordsSeq2Seq's flat word ids of the chunk starting at frame `chunk_start`: the words lying wholly
/// within `[chunk_start/20 − 2, (chunk_start + chunk_len)/20 + 2]` seconds, in transcript order.
///
/// A chunk without such words yields `[PAD]` (one id 0). The original keeps the list empty: in
/// batched training `pad_sequence` turns it into all-padding of the batch length, which is what one
/// padding id also becomes there, and in its batch-1 inference the empty sequence crashes PyTorch
/// (spec §3.3), so this is the value the trained model has seen for "no words".
pub fn words_chunk_ids(
    transcript: &Transcript,
    vocab: &Vocab,
    chunk_start: usize,
    chunk_len: usize,
) -> Vec<i64> {
    // spec §3.3: `(i*stride)/20 - 2` and `(i*stride + predicted_poses)/20 + 2` in float64.
    let lo = chunk_start as f64 / FPS as f64 - WORDS_MARGIN_S;
    let hi = (chunk_start + chunk_len) as f64 / FPS as f64 + WORDS_MARGIN_S;
    let ids: Vec<i64> = transcript
        .words
        .iter()
        .filter(|w| w.start >= lo && w.end <= hi)
        .map(|w| vocab.id(&w.word))
        .collect();
    if ids.is_empty() {
        vec![Vocab::PAD]
    } else {
        ids
    }
}
