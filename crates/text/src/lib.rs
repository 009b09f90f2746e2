//! Transcripts (GENEA / Google-ASR JSON), GloVe vocabularies and word↔frame alignment as FineMotion
//! does it (spec §3).
//!
//! ```
//! use text::{Transcript, Vocab, VocabKind};
//!
//! let transcript = Transcript::from_json_str(
//!     r#"[{"alternatives": [{"words": [
//!         {"start_time": "0.400s", "end_time": "0.800s", "word": "Deep"},
//!         {"start_time": "0.800s", "end_time": "1.300s", "word": "learning."}]}]}]"#,
//! )?;
//! // The model bundle stores the GloVe token list, so inference needs no GloVe file.
//! let vocab = Vocab::from_words(VocabKind::Context, vec!["the".into(), "deep".into(), "learning".into()]);
//! let rows = text::context_chunk_ids(&transcript, &vocab, 0, 20);
//! assert_eq!(rows.len(), 20);
//! assert_eq!(rows[0], vec![3, 4]); // <PAD>=0, <UNK>=1, then GloVe lines from id 2
//! let flat = text::words_chunk_ids(&transcript, &Vocab::from_words(VocabKind::Words, vocab.words().to_vec()), 0, 20);
//! assert_eq!(flat, vec![1, 0]); // "learning." keeps its dot for WordsSeq2Seq, so it is unknown → 0
//! # Ok::<(), text::TextError>(())
//! ```
//!
//! Plain-text transcripts are refused with [`TextError::NoTimings`]: without word timings the words
//! cannot be placed on frames honestly (that needs a forced aligner), so a word-timed JSON is needed.

use std::path::PathBuf;

mod align;
mod glove;
mod transcript;
mod vocab;

pub use align::{
    CONTEXT_HALF_WINDOW, FPS, WORDS_MARGIN_S, context_chunk_ids, context_frame_ids, words_chunk_ids,
};
pub use glove::{Glove, parse_glove, read_glove};
pub use transcript::{TimedWord, Transcript};
pub use vocab::{Vocab, VocabKind};

/// Why a transcript or GloVe file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TextError {
    /// The file could not be opened or read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The transcript is not JSON of the expected shape (the message carries line and column).
    #[error("{origin}: not a word-timed transcript: {message}")]
    Json {
        /// The file (or "transcript" for in-memory text).
        origin: String,
        /// What is wrong and where.
        message: String,
    },
    /// One word of the transcript has an unusable field.
    #[error("{origin}: segment {segment}, word {index} ({word:?}): {what}")]
    Word {
        /// The file (or "transcript" for in-memory text).
        origin: String,
        /// Index of the result segment in the top-level list.
        segment: usize,
        /// Index of the word within `alternatives[0].words`.
        index: usize,
        /// The word text.
        word: String,
        /// What is wrong.
        what: String,
    },
    /// The transcript is plain text, which has no word timings.
    #[error(
        "{origin}: plain text has no word timings and cannot be aligned to the audio; \
         give a word-timed JSON transcript (Google Speech-to-Text / GENEA 2020 format: \
         [{{\"alternatives\": [{{\"words\": [{{\"word\": \"hello\", \"start_time\": \"0.400s\", \
         \"end_time\": \"0.800s\"}}, …]}}]}}, …])"
    )]
    NoTimings {
        /// The file (or "transcript" for in-memory text).
        origin: String,
    },
    /// A GloVe line is malformed.
    #[error("{origin}, line {line}: {what}")]
    Glove {
        /// The file.
        origin: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        what: String,
    },
}
