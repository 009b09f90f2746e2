//! The whole speech → motion job of `gesturegen generate` as reusable functions: WAV (+ transcript)
//! → MFCC context windows (+ word ids) → chunked model inference → Savitzky–Golay smoothing →
//! de-normalisation → a full-skeleton BVH at 20 fps, with the time each stage took.
//!
//! ```no_run
//! use gesturegen::pipeline::{Options, Pipeline};
//! let pipeline = Pipeline::load(Some("model.safetensors".as_ref()), None, Options::default())?;
//! let mut motion = pipeline.generate("speech.wav".as_ref(), Some("speech.json".as_ref()))?;
//! motion.write("speech.bvh".as_ref(), None, output::Overwrite::Refuse)?;
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! This is FineMotion's `predict.py` followed by `create_bvh.py --smooth` (spec §8–§9), with one
//! deliberate difference by default: the last N mod 20 frames, which the original never predicts,
//! are predicted too, so the motion lasts as long as the speech. [`Options::original_length`]
//! drops them as the original does.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use candle_core::Device;
use model::{ChunkWords, Generator, ModelBundle, ModelKind, Tail};

use output::{Overwrite, write_atomic};

/// The default model bundle (`assets/default.safetensors`), built into the binary so that it works
/// wherever the binary is copied or installed.
pub const DEFAULT_MODEL: &[u8] = include_bytes!("../assets/default.safetensors");

/// How [`DEFAULT_MODEL`] is named in messages.
pub const DEFAULT_MODEL_NAME: &str = "default model (built in)";

/// spec §9: `savgol_filter(col, 9, 3)` per feature column.
pub const SMOOTH_WINDOW: usize = 9;
/// spec §9: polynomial order of the smoothing filter.
pub const SMOOTH_ORDER: usize = 3;

/// How far (seconds) a transcript's last word may end after the audio before it is reported: word
/// timings of speech recognisers are rounded to 0.1 s.
const TRANSCRIPT_SLACK_S: f64 = 0.1;

/// How a pipeline turns speech into motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Stereo to mono mix of the input WAVs; `None`: the mix the bundle's model was trained with.
    pub stereo_mix: Option<audio::StereoMix>,
    /// Apply the original's Savitzky–Golay (9, 3) smoothing (`create_bvh.py --smooth`).
    pub smooth: bool,
    /// Drop the last N mod 20 audio frames before smoothing, as the original (spec §8 step 1),
    /// instead of predicting them.
    pub original_length: bool,
    /// Hold the motion still in pauses where the bundle's recipe says so
    /// ([`model::PauseHoldRecipe`]); false: the model's motion as it comes.
    pub pause_hold: bool,
    /// How many numbers the streaming path keeps in memory of each of a recording's 20-fps
    /// features (26 a frame) and its speech analysis (3 a 10-ms frame) before it moves them to an
    /// anonymous temporary file ([`audio::Spill`]); the output is the same either way.
    pub spill_after: usize,
}

impl Default for Options {
    /// The model's own stereo mix, the original's smoothing, motion as long as the audio.
    fn default() -> Self {
        Options {
            stereo_mix: None,
            smooth: true,
            original_length: false,
            pause_hold: true,
            spill_after: audio::SPILL_LIMIT_VALUES,
        }
    }
}

/// Wall time of each stage of one file.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    /// Reading and decoding the WAV.
    pub decode: Duration,
    /// Resampling to the model's training rate (zero when the rates agree).
    pub resample: Duration,
    /// MFCC, context windows and, for text models, reading the transcript and the word ids.
    pub features: Duration,
    /// Chunked model inference.
    pub model: Duration,
    /// Savitzky–Golay smoothing and de-normalisation.
    pub smooth: Duration,
    /// Features → BVH motion on the template skeleton.
    pub bvh: Duration,
    /// Serialising and writing the outputs.
    pub write: Duration,
}

impl Timings {
    /// The stages with their names, in pipeline order.
    pub fn stages(&self) -> [(&'static str, Duration); 7] {
        [
            ("decode", self.decode),
            ("resample", self.resample),
            ("features", self.features),
            ("model", self.model),
            ("smooth", self.smooth),
            ("bvh", self.bvh),
            ("write", self.write),
        ]
    }

    /// Sum of all stages.
    pub fn total(&self) -> Duration {
        self.stages().iter().map(|(_, d)| *d).sum()
    }
}

impl std::ops::AddAssign for Timings {
    /// Stage by stage, e.g. to sum the files of a batch.
    fn add_assign(&mut self, other: Timings) {
        self.decode += other.decode;
        self.resample += other.resample;
        self.features += other.features;
        self.model += other.model;
        self.smooth += other.smooth;
        self.bvh += other.bvh;
        self.write += other.write;
    }
}

/// The motion generated for one recording.
#[derive(Debug, Clone)]
pub struct GeneratedMotion {
    /// The final (N, 45) exp-map features, smoothed and de-normalised, in the original's column
    /// order (what the original pipeline writes).
    pub features: bvh::ExpMapFeatures,
    /// The motion on the template skeleton at 20 fps, one frame per feature row.
    pub bvh: bvh::Bvh,
    /// 20-fps frames of the audio (the original predicts only `20·⌊audio_frames/20⌋` of them).
    pub audio_frames: usize,
    /// Length of the recording in seconds.
    pub duration_s: f64,
    /// One-line notices for the user (resampling, wrapped stereo samples, a transcript that does
    /// not fit the audio, very short audio).
    pub notices: Vec<String>,
    /// Time per stage.
    pub timings: Timings,
}

impl GeneratedMotion {
    /// Write the BVH and, if asked, the features as `.npy`, each through a temporary file renamed
    /// into place; adds the time taken to [`Timings::write`].
    pub fn write(
        &mut self,
        bvh_path: &Path,
        features_path: Option<&Path>,
        overwrite: Overwrite,
    ) -> Result<()> {
        let t = Instant::now();
        // Refuse before writing anything, so a refused features file leaves no new BVH behind.
        output::check_writable(bvh_path, overwrite)?;
        if let Some(f) = features_path {
            output::check_writable(f, overwrite)?;
        }
        write_atomic(bvh_path, overwrite, |w| Ok(self.bvh.write_to(w)?))?;
        if let Some(f) = features_path {
            crate::npy::write(
                f,
                &self.features.shape(),
                self.features.as_slice(),
                overwrite,
            )?;
        }
        self.timings.write += t.elapsed();
        Ok(())
    }
}

/// What [`Pipeline::generate_streamed`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamedMotion {
    /// Frames written (20 fps).
    pub frames: usize,
    /// Seconds of audio.
    pub duration_s: f64,
    /// Notes for the user, as [`GeneratedMotion::notices`].
    pub notices: Vec<String>,
}

/// A loaded model bundle with its output skeleton, ready to turn recordings into motion. Loading
/// is done once; [`Pipeline::generate`] takes `&self` and may run on many threads at once.
pub struct Pipeline {
    bundle: ModelBundle,
    generator: Generator,
    vocab: Option<text::Vocab>,
    template: bvh::Bvh,
    smoother: smooth::SavitzkyGolay,
    options: Options,
    pause_hold: Option<smooth::PauseHold>,
}

impl Pipeline {
    /// Load a model bundle — the file `model`, or the built-in [`DEFAULT_MODEL`] — and the output
    /// skeleton: `template` if given, else the bundle's own skeleton template, else the shipped
    /// Trinity template. The skeleton must be the Trinity one
    /// ([`bvh::features::check_trinity_skeleton`]).
    pub fn load(
        model: Option<&Path>,
        template: Option<&Path>,
        options: Options,
    ) -> Result<Pipeline> {
        let bundle = match model {
            Some(path) => ModelBundle::load(path)?,
            None => ModelBundle::from_bytes(DEFAULT_MODEL, Path::new(DEFAULT_MODEL_NAME))?,
        };
        let model_name = model.map_or(DEFAULT_MODEL_NAME.to_string(), |p| p.display().to_string());
        let skeleton = match template {
            Some(p) => crate::input::read_bvh(p)?,
            None => match &bundle.skeleton_template {
                Some(text) => bvh::Bvh::from_str(text)
                    .with_context(|| format!("{model_name}: the bundle's skeleton template"))?,
                None => bvh::features::trinity_template(),
            },
        };
        // Check the skeleton now (Trinity, a frame of fill values), not once per file.
        let empty = bvh::ExpMapFeatures::new(Vec::new())?;
        bvh::features::decode(&empty, &skeleton).with_context(|| match template {
            Some(p) => format!("--template {}", p.display()),
            None if bundle.skeleton_template.is_some() => {
                format!("{model_name}: the bundle's skeleton template")
            }
            None => "the shipped Trinity template".to_string(),
        })?;
        Self::from_bundle(bundle, skeleton, options)
    }

    /// A pipeline over an already loaded bundle and skeleton.
    pub fn from_bundle(
        bundle: ModelBundle,
        template: bvh::Bvh,
        options: Options,
    ) -> Result<Pipeline> {
        let generator = bundle.generator(&Device::Cpu)?;
        let vocab = match (bundle.info.hparams.kind, &bundle.vocabulary) {
            (ModelKind::Context, Some(words)) => Some(text::Vocab::from_words(
                text::VocabKind::Context,
                words.clone(),
            )),
            (ModelKind::Words | ModelKind::WordsContext, Some(words)) => Some(
                text::Vocab::from_words(text::VocabKind::Words, words.clone()),
            ),
            _ => None,
        };
        let smoother = smooth::SavitzkyGolay::new(SMOOTH_WINDOW, SMOOTH_ORDER)?;
        let pause_hold = match bundle.info.pause_hold {
            Some(recipe) if options.pause_hold => {
                let hold = recipe.filter();
                if !hold.is_valid() {
                    bail!(
                        "the bundle's pause hold {recipe:?} has a parameter outside [0, 1] \
                         (--no-pause-hold runs the model without it)"
                    );
                }
                Some(hold)
            }
            _ => None,
        };
        Ok(Pipeline {
            bundle,
            generator,
            vocab,
            template,
            smoother,
            options,
            pause_hold,
        })
    }

    /// The pause hold the motion goes through, if the bundle has one and it is not turned off.
    pub fn pause_hold(&self) -> Option<smooth::PauseHold> {
        self.pause_hold
    }

    /// Where the recording (mono, at `rate`, int16 scale) is speech, one flag per 20-fps frame,
    /// for the pause hold; `None` without one. The flags end with the speech analysis (its 10-ms
    /// frames, five to a motion frame); frames past them count as pause.
    pub fn speech_mask(&self, samples: &[f64], rate: u32) -> Result<Option<Vec<bool>>> {
        if self.pause_hold.is_none() {
            return Ok(None);
        }
        Ok(Some(speech_flags(
            &audio::SpeechAnalysis::analyse(samples, rate)?.speech_segments(),
        )))
    }

    /// The loaded bundle.
    pub fn bundle(&self) -> &ModelBundle {
        &self.bundle
    }

    /// The model.
    pub fn generator(&self) -> &Generator {
        &self.generator
    }

    /// The output skeleton.
    pub fn template(&self) -> &bvh::Bvh {
        &self.template
    }

    /// The de-normalisation of the model's output (the bundle's `max_val` / `mean_pose`, spec §5).
    pub fn denormalisation(&self) -> &bvh::Normalisation {
        &self.bundle.normalisation
    }

    /// The Savitzky–Golay (9, 3) filter of the output (spec §9).
    pub fn smoother(&self) -> &smooth::SavitzkyGolay {
        &self.smoother
    }

    /// The model kind.
    pub fn kind(&self) -> ModelKind {
        self.bundle.info.hparams.kind
    }

    /// Whether the model reads a transcript.
    pub fn needs_transcript(&self) -> bool {
        self.kind().uses_words()
    }

    /// The options this pipeline runs with.
    pub fn options(&self) -> Options {
        self.options
    }

    /// The stereo mix used: `--stereo-mix`, else the one the model was trained with.
    pub fn stereo_mix(&self) -> audio::StereoMix {
        self.options
            .stereo_mix
            .unwrap_or(self.bundle.info.feature_recipe.stereo_mix)
    }

    /// [`Pipeline::generate`] and [`GeneratedMotion::write`] without the BVH in memory: the
    /// recording is read a block at a time ([`audio::WavStream`]), its 20-fps features are kept
    /// (26 values per frame, 15 MB per hour), and the motion goes through the streaming chain of
    /// `live` straight into `bvh_path` — the same bytes (tested), in memory that does not grow
    /// with the audio but for those features; audio at another rate than the model's is resampled
    /// as it is read; a text model's word ids come from `transcript`. `Ok(None)` where it does
    /// not apply (a WAV that [`audio::WavStream::open`] does not stream, `original_length`, no
    /// smoothing): then use [`Pipeline::generate`].
    pub fn generate_streamed(
        &self,
        wav_path: &Path,
        transcript: Option<&Path>,
        bvh_path: &Path,
        overwrite: Overwrite,
    ) -> Result<Option<StreamedMotion>> {
        if self.options.original_length || !self.options.smooth {
            return Ok(None);
        }
        let Some(mut stream) = audio::WavStream::open(wav_path, self.stereo_mix())? else {
            return Ok(None);
        };
        let file_rate = stream.sample_rate;
        output::check_writable(bvh_path, overwrite)?;
        let mut notices = Vec::new();
        // A missing or unreadable transcript is reported before the audio is read.
        let transcript = self.read_transcript(wav_path, transcript, &mut notices)?;
        // Another rate than the model's is resampled as it is read, to the samples the in-memory
        // path resamples the whole signal to.
        let rate = match self.bundle.info.training_sample_rate {
            Some(to) if to != file_rate => {
                notices.push(self.resampling_notice(wav_path, file_rate, to));
                to
            }
            _ => file_rate,
        };
        let mfcc =
            audio::MfccExtractor::new(rate).with_context(|| wav_path.display().to_string())?;
        // The 20-fps features (26 values a frame, 15 MB per hour) go to a temporary file beyond
        // ten minutes, and the normalisation and the model read them back from there.
        let spilled = |source| audio::AudioError::Spill {
            path: wav_path.to_path_buf(),
            source,
        };
        let mut features = audio::Spill::with_limit(audio::NUM_COEFFS, self.options.spill_after);
        // For the pause hold, three numbers per 10-ms frame of the speech analysis (to a
        // temporary file beyond a quarter of an hour).
        let analyser = match self.pause_hold {
            Some(_) => Some(
                audio::SpeechAnalyser::new(rate)
                    .with_context(|| wav_path.display().to_string())?
                    .spill_after(self.options.spill_after),
            ),
            None => None,
        };
        // The speech analysis runs on a thread of its own, fed a copy of each block as it is read,
        // so that neither reading nor the MFCC waits for it; the model does not wait for it
        // either: the rows are made and written on another thread, which takes the analysis when
        // it is done (the pause hold needs it whole) and so also runs beside the decoder.
        std::thread::scope(|scope| {
            let (to_analysis, analysis) = match analyser {
                Some(mut analyser) => {
                    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<f64>>(4);
                    let thread = scope.spawn(move || {
                        for block in rx {
                            analyser.push(&block)?;
                        }
                        analyser.finish_speech()
                    });
                    (Some(tx), Some(thread))
                }
                None => (None, None),
            };
            let mut keep = |block: &[f64]| features.push(block).map_err(spilled);
            let read = if rate == file_rate {
                mfcc.features_20fps_streamed_into(
                    &mut Analysed {
                        inner: &mut stream,
                        to_analysis,
                    },
                    &mut keep,
                )
                .map_err(anyhow::Error::from)
            } else {
                audio::Resampled::new(&mut stream, file_rate, rate)
                    .with_context(|| wav_path.display().to_string())
                    .and_then(|source| {
                        Ok(mfcc.features_20fps_streamed_into(
                            &mut Analysed {
                                inner: source,
                                to_analysis,
                            },
                            &mut keep,
                        )?)
                    })
            };
            // The sender went with the source: the analysis has had every block. The audio
            // errors name the file themselves.
            let (frames, samples) = read?;
            let duration_s = samples as f64 / f64::from(rate);
            if stream.wrapped_pairs() > 0 {
                notices.push(self.wrapped_notice(wav_path, stream.wrapped_pairs()));
            }
            let (padding, stats) = self
                .bundle
                .info
                .feature_recipe
                .cepstral_normalisation
                .of_spill(&mut features)
                .map_err(spilled)?;
            if frames == 0 {
                notices.push(no_frame_notice(wav_path, duration_s));
            }
            let words = self.chunk_words(
                wav_path,
                transcript.as_ref(),
                frames,
                duration_s,
                Tail::Predict,
                &mut notices,
            );
            let mut recorder =
                crate::live::Recorder::with_frames(bvh_path, overwrite, &self.template, frames)?;
            let channels = self.template.num_channels();
            let (to_writer, poses) = std::sync::mpsc::sync_channel::<Vec<f64>>(4);
            let writer = scope.spawn(move || {
                let speech = analysis
                    .map(|t| t.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .transpose()
                    .with_context(|| wav_path.display().to_string())?
                    .as_ref()
                    .map(speech_flags);
                let mut rows = crate::live::RowStage::new(self, speech)?;
                for smoothed in poses {
                    recorder.append(&rows.channels(smoothed)?, channels)?;
                }
                anyhow::Ok(recorder)
            });
            let produced = (|| {
                // the smoothed poses out: the writer makes the rows
                let mut motion =
                    crate::live::MotionStream::new(self, padding, None, words)?.in_batches();
                let mut i = 0usize;
                let pass = features.for_each_row(|row| {
                    // After a SIGINT / SIGTERM the output is abandoned (its temporary file
                    // removed).
                    if i.is_multiple_of(200) {
                        crate::interrupt::check().map_err(anyhow::Error::from)?;
                    }
                    i += 1;
                    let mut frame: audio::FeatureFrame = row.try_into().expect("whole frames");
                    if let Some(stats) = &stats {
                        stats.normalise(&mut frame);
                    }
                    let smoothed = motion.push(&frame)?;
                    // A send fails only where the writer stopped, with an error of its own.
                    if !smoothed.is_empty() && to_writer.send(smoothed).is_err() {
                        return Err(Stop::WriterGone);
                    }
                    Ok(())
                });
                match pass {
                    Err(Stop::WriterGone) => return Ok(()),
                    Err(Stop::Spill(e)) => return Err(spilled(e).into()),
                    Err(Stop::Failed(e)) => return Err(e),
                    Ok(()) => {}
                }
                let (smoothed, _) = motion.finish()?;
                crate::interrupt::check()?;
                let _ = to_writer.send(smoothed);
                anyhow::Ok(())
            })();
            drop(to_writer);
            let written = writer
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p));
            produced?;
            written?.finish(&self.template)?;
            Ok(Some(StreamedMotion {
                frames,
                duration_s,
                notices,
            }))
        })
    }

    /// The bundle's cepstral normalisation of `features` (returning the context windows' padding),
    /// with a note when there is no frame at all.
    fn normalise(
        &self,
        features: &mut audio::Features,
        wav_path: &Path,
        duration_s: f64,
        notices: &mut Vec<String>,
    ) -> [f64; audio::NUM_COEFFS] {
        let padding = self
            .bundle
            .info
            .feature_recipe
            .cepstral_normalisation
            .apply(features);
        if features.frames == 0 {
            notices.push(no_frame_notice(wav_path, duration_s));
        }
        padding
    }

    /// The note that the recording is resampled to the model's rate.
    fn resampling_notice(&self, wav_path: &Path, from: u32, to: u32) -> String {
        format!(
            "{}: resampling {from} Hz to the model's training rate of {to} Hz",
            wav_path.display()
        )
    }

    /// The note for `n` stereo pairs whose int16 sum wrapped in the mix.
    fn wrapped_notice(&self, wav_path: &Path, n: u64) -> String {
        let why = if self.options.stereo_mix.is_some() {
            "--stereo-mix wrap"
        } else {
            "the original's mix, which this model was trained with"
        };
        let s = if n == 1 { "" } else { "s" };
        format!(
            "{}: {n} stereo sample pair{s} overflowed in the int16 mix and wrapped around \
             ({why}); --stereo-mix average takes the true average",
            wav_path.display(),
        )
    }

    /// The recording as the model takes it: decoded with the model's stereo mix and resampled to
    /// its training rate (with notes for both); returns the samples, their rate and the seconds of
    /// audio.
    pub(crate) fn read_audio(
        &self,
        wav_path: &Path,
        notices: &mut Vec<String>,
        timings: &mut Timings,
    ) -> Result<(Vec<f64>, u32, f64)> {
        let t = Instant::now();
        // A file that streams is read through the stream, which holds no copy of its bytes.
        let wav = match audio::WavStream::open(wav_path, self.stereo_mix())? {
            Some(stream) => stream.read_all()?,
            None => audio::Wav::read_with(wav_path, self.stereo_mix())?,
        };
        timings.decode = t.elapsed();
        let duration_s = wav.duration_seconds();
        if wav.wrapped_pairs > 0 {
            notices.push(self.wrapped_notice(wav_path, wav.wrapped_pairs));
        }
        let t = Instant::now();
        let (samples, rate) = match self.bundle.info.training_sample_rate {
            Some(to) if to != wav.sample_rate => {
                notices.push(self.resampling_notice(wav_path, wav.sample_rate, to));
                let resampled = audio::resample(&wav.samples, wav.sample_rate, to)
                    .with_context(|| wav_path.display().to_string())?;
                (resampled, to)
            }
            _ => (wav.samples, wav.sample_rate),
        };
        timings.resample = t.elapsed();
        Ok((samples, rate, duration_s))
    }

    /// Turn one recording (and, for text models, its word-timed transcript) into motion.
    pub fn generate(&self, wav_path: &Path, transcript: Option<&Path>) -> Result<GeneratedMotion> {
        let mut timings = Timings::default();
        let mut notices = Vec::new();

        let transcript = self.read_transcript(wav_path, transcript, &mut notices)?;
        let (samples, rate, duration_s) = self.read_audio(wav_path, &mut notices, &mut timings)?;

        let t = Instant::now();
        let speech = self
            .speech_mask(&samples, rate)
            .with_context(|| wav_path.display().to_string())?;
        let mfcc =
            audio::MfccExtractor::new(rate).with_context(|| wav_path.display().to_string())?;
        let mut features = mfcc.features_20fps(&samples);
        drop(samples);
        let padding = self.normalise(&mut features, wav_path, duration_s, &mut notices);
        let audio_frames = features.frames;
        // The model computes in f32, as the original (spec §8); the f64 windows are freed at once.
        // A model that reads only their centre frames gets only those.
        let reads_windows = self.generator.reads_windows();
        let values: Vec<f32> = if reads_windows {
            audio::context_windows_padded(&features, audio::CONTEXT_HALF_WIDTH, &padding)
                .data
                .into_iter()
                .map(|v| v as f32)
                .collect()
        } else {
            features.data.iter().map(|&v| v as f32).collect()
        };
        let padding = padding.map(|v| v as f32);
        let input = model::FrameInput::of(reads_windows, &values, &padding);
        let tail = if self.options.original_length {
            Tail::Drop
        } else {
            Tail::Predict
        };
        let words = self.chunk_words(
            wav_path,
            transcript.as_ref(),
            audio_frames,
            duration_s,
            tail,
            &mut notices,
        );
        timings.features = t.elapsed();

        let t = Instant::now();
        let prediction = self
            .generator
            .predict_frames(input, words.as_ref(), tail, self.bundle.info.prev_pose)
            .with_context(|| format!("{}: inference failed", wav_path.display()))?;
        timings.model = t.elapsed();

        let t = Instant::now();
        let normalised: Vec<f64> = prediction.poses.iter().map(|&v| f64::from(v)).collect();
        // spec §9: smoothing runs on the normalised prediction of the whole file, then denormalise.
        let mut poses = if self.options.smooth {
            self.smoother
                .filter_columns(&normalised, bvh::features::NUM_FEATURES)?
        } else {
            normalised
        };
        if let (Some(hold), Some(speech)) = (self.pause_hold, &speech) {
            hold.apply(&mut poses, bvh::features::NUM_FEATURES, speech);
        }
        self.bundle.normalisation.denormalise(&mut poses)?;
        let features = bvh::ExpMapFeatures::new(poses).with_context(|| {
            format!("{}: the model produced unusable motion", wav_path.display())
        })?;
        timings.smooth = t.elapsed();

        let t = Instant::now();
        let bvh = bvh::features::decode(&features, &self.template)?;
        timings.bvh = t.elapsed();

        Ok(GeneratedMotion {
            features,
            bvh,
            audio_frames,
            duration_s,
            notices,
            timings,
        })
    }

    /// The transcript at `path` for a text model (an error naming `wav_path` where it has none);
    /// `None` for an audio-only model, which ignores it (with a notice).
    fn read_transcript(
        &self,
        wav_path: &Path,
        path: Option<&Path>,
        notices: &mut Vec<String>,
    ) -> Result<Option<(PathBuf, text::Transcript)>> {
        if self.vocab.is_none() {
            if let Some(t) = path {
                notices.push(format!(
                    "{}: the {} model is audio-only; the transcript is ignored",
                    t.display(),
                    self.kind()
                ));
            }
            return Ok(None);
        }
        let Some(path) = path else {
            bail!(
                "{}: the {} model also reads the words: pass the word-timed JSON transcript with --transcript T.json",
                wav_path.display(),
                self.kind()
            );
        };
        Ok(Some((
            path.to_path_buf(),
            text::Transcript::from_path(path)?,
        )))
    }

    /// The word ids of every chunk the model will run (spec §3.3) from the transcript
    /// [`Pipeline::read_transcript`] read, or `None` for audio-only models; notices when the
    /// transcript has no words or runs past the end of the audio.
    fn chunk_words(
        &self,
        wav_path: &Path,
        transcript: Option<&(PathBuf, text::Transcript)>,
        frames: usize,
        duration_s: f64,
        tail: Tail,
        notices: &mut Vec<String>,
    ) -> Option<ChunkWords> {
        let (Some(vocab), Some((transcript_path, transcript))) = (&self.vocab, transcript) else {
            return None;
        };
        if transcript.words.is_empty() {
            notices.push(format!(
                "{}: the transcript has no words; the model sees only padding for the text",
                transcript_path.display()
            ));
        } else if transcript.end_time() > duration_s + TRANSCRIPT_SLACK_S {
            notices.push(format!(
                "{}: the words run to {:.2} s, past the end of the audio at {duration_s:.2} s ({}): \
                 is it this recording's transcript?",
                transcript_path.display(),
                transcript.end_time(),
                wav_path.display()
            ));
        }
        let chunk = self.bundle.info.hparams.predicted_poses;
        let chunks = if tail == Tail::Drop {
            frames / chunk
        } else {
            frames.div_ceil(chunk)
        };
        // The tail chunk reads the words of a whole chunk, as the audio it is given is padded to one.
        Some(match vocab.kind() {
            text::VocabKind::Context => ChunkWords::PerFrame(
                (0..chunks)
                    .map(|k| text::context_chunk_ids(transcript, vocab, k * chunk, chunk))
                    .collect(),
            ),
            text::VocabKind::Words => ChunkWords::PerChunk(
                (0..chunks)
                    .map(|k| text::words_chunk_ids(transcript, vocab, k * chunk, chunk))
                    .collect(),
            ),
        })
    }
}

/// Why the streamed model loop over the spilled features ended early.
enum Stop {
    /// The features could not be read back.
    Spill(std::io::Error),
    /// The model, or an interrupt.
    Failed(anyhow::Error),
    /// The writer stopped, with an error of its own.
    WriterGone,
}

impl From<std::io::Error> for Stop {
    fn from(e: std::io::Error) -> Self {
        Stop::Spill(e)
    }
}

impl From<anyhow::Error> for Stop {
    fn from(e: anyhow::Error) -> Self {
        Stop::Failed(e)
    }
}

/// The note that a recording is too short for one feature frame.
fn no_frame_notice(wav_path: &Path, duration_s: f64) -> String {
    format!(
        "{}: {duration_s:.3} s of audio is shorter than one 20-fps feature frame; the motion has 0 frames",
        wav_path.display()
    )
}

/// The speech flags of the pause hold: one per 20-fps frame, from the analysis's 10-ms frames.
fn speech_flags(speech: &audio::SpeechSegments) -> Vec<bool> {
    let per_frame = (audio::ANALYSIS_FPS / f64::from(audio::FEATURE_FPS)).round() as usize;
    speech.speech_at(
        f64::from(audio::FEATURE_FPS),
        speech.frames.div_ceil(per_frame),
    )
}

/// A sample source whose samples also go, a copy of each block, to a speech analysis thread.
struct Analysed<S> {
    inner: S,
    to_analysis: Option<std::sync::mpsc::SyncSender<Vec<f64>>>,
}

impl<S: audio::SampleSource> audio::SampleSource for Analysed<S> {
    fn declared_frames(&self) -> u64 {
        self.inner.declared_frames()
    }
    fn available_frames(&self) -> u64 {
        self.inner.available_frames()
    }
    fn next_block(&mut self, frames: usize) -> audio::Result<Vec<f64>> {
        let block = self.inner.next_block(frames)?;
        if let Some(tx) = &self.to_analysis
            && !block.is_empty()
            // A failed analysis has stopped taking blocks; its error comes when it is joined.
            && tx.send(block.clone()).is_err()
        {
            self.to_analysis = None;
        }
        Ok(block)
    }
}
