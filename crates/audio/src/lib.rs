//! Audio features identical to FineMotion: WAV decoding, MFCC (python_speech_features 0.6
//! semantics), 20 fps alignment, context windows, streaming.
//!
//! ```no_run
//! let wav = audio::Wav::read("speech.wav")?;
//! let mfcc = audio::MfccExtractor::new(wav.sample_rate)?;
//! let features = mfcc.features_20fps(&wav.samples); // (N, 26), 20 fps
//! let windows = audio::context_windows(&features, audio::CONTEXT_HALF_WIDTH); // (N, 61, 26)
//! assert_eq!(windows.shape(), [features.frames, 61, 26]);
//! # Ok::<(), audio::AudioError>(())
//! ```

mod cmvn;
mod context;
mod error;
mod mfcc;
mod resample;
mod speech;
mod spill;
mod stream;
mod wav;

pub use cmvn::{CepstralNormalisation, CepstralStats, RunningCepstralStats};
pub use context::{
    CONTEXT_HALF_WIDTH, ContextWindowStream, ContextWindows, SILENCE_VECTOR, context_windows,
    context_windows_padded,
};
pub use error::{AudioError, Result};
pub use mfcc::{
    FEATURE_FPS, FRAMES_PER_FEATURE, Features, FileFeatures, MfccExtractor, NFFT, NUM_COEFFS,
    file_features,
};
pub use resample::{Resampled, SampleSource, StreamResampler, resample};
pub use speech::{
    ANALYSIS_FPS, ANALYSIS_RATE, SpeechAnalyser, SpeechAnalysis, SpeechSegments, Syllable,
};
pub use spill::{SPILL_LIMIT_VALUES, Spill};
pub use stream::{FeatureFrame, StreamingExtractor};
pub use wav::{Encoding, StereoMix, Wav, WavStream, mix_s16le};

/// Lowest sample rate accepted (Hz).
pub const MIN_SAMPLE_RATE: u32 = 8_000;
/// Highest sample rate accepted (Hz).
pub const MAX_SAMPLE_RATE: u32 = 192_000;
