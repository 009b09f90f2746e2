//! Procedural, audio-driven gesture motion on the Trinity (GENEA 2020) skeleton: a rule-based
//! baseline, and the motion of gesturegen's demo corpus.
//!
//! The speaker rests with the hands low and a breathing sway in pauses; for each stretch of speech
//! the arms come up into gesture space before it starts, the hands sit higher the louder and wider
//! the higher-pitched the speech is, beats land on the accented syllables (found from loudness,
//! pitch and length by [`audio::SpeechAnalysis`]) and the arms go back to rest in pauses longer than
//! [`gesture::REST_PAUSE_S`]. Every transition follows a critically damped spring. Each recording
//! gets its own speaker habits from the seed. Only the 15 upper-body joints of FineMotion's
//! features move; every other channel keeps the template's value.
//!
//! ```
//! let template = bvh::features::trinity_template();
//! let wav = audio::Wav::mono(vec![0.0; 44_100], 44_100);
//! let motion = synth::synthesize(&wav, &template, &synth::SynthOptions::default()).unwrap();
//! assert_eq!(motion.num_frames(), 60);
//! ```

pub mod gesture;
pub mod pose;
pub mod spring;

use bvh::Bvh;

pub use pose::Rig;

/// Why motion could not be synthesised.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// The audio has no samples or no usable sample rate.
    #[error("the audio is empty ({samples} samples at {sample_rate} Hz)")]
    EmptyAudio {
        /// Number of samples.
        samples: usize,
        /// Sample rate.
        sample_rate: u32,
    },
    /// The requested frame rate is not a positive finite number of at most 1000.
    #[error("frame rate {0} is out of range (0, 1000]")]
    BadFps(f64),
    /// The audio could not be analysed (resampling failed).
    #[error(transparent)]
    Audio(#[from] audio::AudioError),
    /// The template is not a Trinity-style skeleton this generator can pose.
    #[error("template: {0}")]
    Template(String),
}

/// Settings of one synthesis run.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Seed of the speaker's habits and of every random choice.
    pub seed: u64,
    /// Output frames per second (the Trinity data: 60).
    pub fps: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions { seed: 0, fps: 60.0 }
    }
}

/// Motion for a speech recording: `template`'s skeleton, one frame per 1/fps of audio.
pub fn synthesize(
    wav: &audio::Wav,
    template: &Bvh,
    options: &SynthOptions,
) -> Result<Bvh, SynthError> {
    let fps = options.fps;
    if !(fps > 0.0 && fps <= 1000.0) {
        return Err(SynthError::BadFps(fps));
    }
    let num_frames = if wav.sample_rate == 0 {
        0
    } else {
        (wav.duration_seconds() * fps).round() as usize
    };
    if num_frames == 0 {
        return Err(SynthError::EmptyAudio {
            samples: wav.samples.len(),
            sample_rate: wav.sample_rate,
        });
    }
    let rig = Rig::new(template)?;
    let speech = audio::SpeechAnalysis::analyse(&wav.samples, wav.sample_rate)?;
    let plan = gesture::plan(&speech, fps, num_frames, options.seed);
    rig.animate(&plan, fps)
}
