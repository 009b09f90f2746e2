//! Errors of the audio crate: each names the file (where there is one) and what is wrong with it.

use std::io;
use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong while decoding a WAV or computing features.
#[derive(Debug, Error)]
pub enum AudioError {
    /// The file could not be opened or read.
    #[error("{}: cannot read the file: {source}", path.display())]
    Io {
        /// The WAV file.
        path: PathBuf,
        /// What the operating system said.
        source: io::Error,
    },
    /// What is kept of a long recording could not go to the temporary file it spills to.
    #[error("{}: cannot keep what is computed of it: {source}", path.display())]
    Spill {
        /// The recording.
        path: PathBuf,
        /// What the operating system said (it names the temporary directory).
        source: io::Error,
    },
    /// The speech analysis's temporary file could not be written or read back.
    #[error("cannot keep the speech analysis: {source}")]
    Scratch {
        /// What the operating system said (it names the temporary directory).
        source: io::Error,
    },
    /// The file does not start with a RIFF/WAVE header.
    #[error("{}: not a WAV file (it does not start with a RIFF/WAVE header)", path.display())]
    NotWav {
        /// The offending file.
        path: PathBuf,
    },
    /// The file ends inside the header, before the audio data starts.
    #[error("{}: truncated header: the file ends after {len} bytes, before the audio data starts", path.display())]
    TruncatedHeader {
        /// The offending file.
        path: PathBuf,
        /// Its size in bytes.
        len: usize,
    },
    /// The header is present but inconsistent.
    #[error("{}: invalid WAV header: {reason}", path.display())]
    InvalidHeader {
        /// The offending file.
        path: PathBuf,
        /// What the WAV reader found wrong.
        reason: String,
    },
    /// The samples are stored in an encoding this crate does not decode.
    #[error(
        "{}: unsupported encoding: {encoding} (supported: PCM integer 8/16/24/32-bit, IEEE float 32-bit)",
        path.display()
    )]
    UnsupportedEncoding {
        /// The offending file.
        path: PathBuf,
        /// The encoding found.
        encoding: String,
    },
    /// The sample rate is outside the supported range.
    #[error("{}: unsupported sample rate {rate} Hz (supported: {} to {} Hz)", path.display(), crate::MIN_SAMPLE_RATE, crate::MAX_SAMPLE_RATE)]
    UnsupportedSampleRate {
        /// The offending file.
        path: PathBuf,
        /// The sample rate it declares.
        rate: u32,
    },
    /// The data chunk holds fewer sample frames than its header declares.
    #[error(
        "{}: data chunk is shorter than its header says: {declared} sample frames declared, only {found} present",
        path.display()
    )]
    ShortData {
        /// The offending file.
        path: PathBuf,
        /// Sample frames the data chunk header declares.
        declared: u64,
        /// Complete sample frames actually present.
        found: u64,
    },
    /// The data chunk is empty.
    #[error("{}: the file contains no audio samples", path.display())]
    NoSamples {
        /// The offending file.
        path: PathBuf,
    },
    /// A float sample is NaN or infinite.
    #[error(
        "{}: sample frame {frame} (channel {channel}, at {seconds:.3} s) is not a finite number: {value}",
        path.display()
    )]
    NonFiniteSample {
        /// The offending file.
        path: PathBuf,
        /// Index of the sample frame (0-based).
        frame: u64,
        /// Channel index (0-based).
        channel: u16,
        /// Time of the frame in seconds.
        seconds: f64,
        /// The value found.
        value: f32,
    },
    /// A sample rate given to the feature extractor or resampler is out of range.
    #[error(
        "unsupported sample rate {rate} Hz (supported: {} to {} Hz)",
        crate::MIN_SAMPLE_RATE,
        crate::MAX_SAMPLE_RATE
    )]
    SampleRate {
        /// The rate asked for.
        rate: u32,
    },
    /// The resampler refused to run.
    #[error("cannot resample from {from_hz} Hz to {to_hz} Hz: {reason}")]
    Resample {
        /// Input rate.
        from_hz: u32,
        /// Output rate.
        to_hz: u32,
        /// What rubato said.
        reason: String,
    },
}

/// Result alias of the audio crate.
pub type Result<T, E = AudioError> = std::result::Result<T, E>;
