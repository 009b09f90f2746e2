//! Live generation: audio in small blocks at the pace it would arrive, motion out frame by frame.
//!
//! The chain is the batch one, every stage in its streaming form: [`audio::StreamingExtractor`]
//! (20-fps MFCC frames as soon as their samples are in) → the bundle's cepstral normalisation →
//! [`audio::ContextWindowStream`] (a window once its 30 frames of look-ahead are in) →
//! [`model::StreamingPredictor`] (one 20-frame chunk at a time, the previous poses carried) →
//! [`smooth::StreamingSavGol`] (4 frames of delay) → de-normalisation → BVH channels. Each stage
//! equals its batch form bit for bit, so the motion of a file played live equals `generate`'s.
//!
//! Input is a WAV file played as if live (`--input`, paced at real time or `--speed N` times
//! faster), or raw PCM on standard input as it arrives (`--stdin s16le:RATE:CHANNELS`). A model with
//! per-recording normalisation gets, for a file, the statistics of the whole file, computed before
//! playback starts, as `generate` uses them; for standard input, the running statistics of the
//! frames so far, after a warm-up of 2 s whose frames are held and then normalised together.

use std::io::{BufWriter, Seek};
use std::path::Path;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::pipeline::Pipeline;
use output::{Overwrite, check_writable, persist, temp_file_beside};

/// Audio per block fed to the extractor (10 ms).
const BLOCK_SECONDS: f64 = 0.01;

/// How the input is played.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacing {
    /// 1 = real time; N = N times faster.
    pub speed: f64,
    /// Stop after this many seconds of the file (as a Ctrl-C would, without the end padding).
    pub until_s: Option<f64>,
}

/// What a live run measured.
#[derive(Debug, Clone, Serialize)]
pub struct LiveStats {
    /// The input file.
    pub input: String,
    /// Seconds of audio played.
    pub audio_seconds: f64,
    /// Wall time of the run.
    pub wall_seconds: f64,
    /// The pacing factor (1 for standard input, which arrives at its own pace).
    pub speed: f64,
    /// Pose frames produced (20 fps).
    pub frames: usize,
    /// Model chunks run.
    pub chunks: usize,
    /// Per pose frame: wall time from the arrival of the audio at the frame's end to the frame's
    /// output, in ms (p50, p95, max); it includes the chunking (1 s), the smoothing's 4 frames and,
    /// for models that read whole context windows, their 1.5 s of look-ahead, scaled by the pacing.
    pub latency_ms: Latency,
    /// Whether the run stopped before the input ended: a signal, `--until`, or the window closed.
    pub interrupted: bool,
    /// Notes for the user (resampling, wrapped stereo pairs), as `generate` gives them.
    pub notices: Vec<String>,
}

/// Latency percentiles (ms).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Latency {
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

/// A BVH written frame by frame into a temporary file beside the output, renamed into place by
/// [`Recorder::finish`] — the same bytes as writing the whole motion at once. Where the number of
/// frames is not known before ([`Recorder::new`]: live mode), the motion lines go to a first
/// temporary file and `finish` writes the header with the final count and copies the lines after
/// it; where it is ([`Recorder::with_frames`]), the header goes first and the lines straight after.
pub(crate) struct Recorder<'a> {
    path: &'a Path,
    overwrite: Overwrite,
    body: BufWriter<tempfile::NamedTempFile>,
    frames: usize,
    /// The frame count written in the header, when it was written first.
    declared: Option<usize>,
}

impl<'a> Recorder<'a> {
    pub(crate) fn new(path: &'a Path, overwrite: Overwrite) -> Result<Self> {
        check_writable(path, overwrite)?;
        Ok(Recorder {
            body: BufWriter::new(temp_file_beside(path)?),
            path,
            overwrite,
            frames: 0,
            declared: None,
        })
    }

    /// A recorder of exactly `frames` frames on `template`'s skeleton, whose header is written now.
    pub(crate) fn with_frames(
        path: &'a Path,
        overwrite: Overwrite,
        template: &bvh::Bvh,
        frames: usize,
    ) -> Result<Self> {
        let mut recorder = Recorder::new(path, overwrite)?;
        write_header(template, &mut recorder.body, frames)
            .with_context(|| format!("{}: writing failed", path.display()))?;
        recorder.declared = Some(frames);
        Ok(recorder)
    }

    pub(crate) fn append(&mut self, motion: &[f64], channels: usize) -> Result<()> {
        bvh::write_frames(&mut self.body, motion, channels)
            .with_context(|| format!("{}: writing failed", self.path.display()))?;
        self.frames += motion.len() / channels.max(1);
        Ok(())
    }

    pub(crate) fn finish(self, template: &bvh::Bvh) -> Result<()> {
        let what = || format!("{}: writing failed", self.path.display());
        let body = self
            .body
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(what)?;
        let (file, tmp) = match self.declared {
            Some(declared) => {
                if declared != self.frames {
                    bail!(
                        "{}: {} frames were written where the header says {declared}",
                        self.path.display(),
                        self.frames
                    );
                }
                body.into_parts()
            }
            None => {
                let mut body = body;
                body.rewind().with_context(what)?;
                let (file, tmp) = temp_file_beside(self.path)?.into_parts();
                let mut out = BufWriter::new(file);
                write_header(template, &mut out, self.frames).with_context(what)?;
                std::io::copy(&mut body, &mut out).with_context(what)?;
                let file = out
                    .into_inner()
                    .map_err(|e| e.into_error())
                    .with_context(what)?;
                (file, tmp)
            }
        };
        file.sync_all().with_context(what)?;
        Ok(persist(tmp, self.path, self.overwrite)?)
    }
}

/// The header of a 20-fps motion of `frames` frames on `template`'s skeleton.
fn write_header(
    template: &bvh::Bvh,
    out: &mut impl std::io::Write,
    frames: usize,
) -> std::io::Result<()> {
    template.write_header(out, frames, 1.0 / f64::from(audio::FEATURE_FPS))
}

/// Everything after the features: windows, chunks, smoothing, BVH channels.
pub(crate) struct MotionStream<'p> {
    /// The context windows, for a model that reads them; `None` for one that reads only their
    /// centre frames, which then go to it as they are.
    windows: Option<audio::ContextWindowStream>,
    chunks: ChunkStage<'p>,
}

/// Windows → chunks of poses → smoothing → BVH channel rows.
struct ChunkStage<'p> {
    predictor: model::StreamingPredictor<'p>,
    smoother: smooth::StreamingSavGol,
    /// Context windows, or centre frames, waiting for a full chunk (f32, as the model takes
    /// them).
    pending: Vec<f32>,
    /// The silence padding of the windows, past the end of the centre frames.
    padding: [f32; audio::NUM_COEFFS],
    /// Chunks run together (their encoders in parallel): one in live mode, for the least latency.
    batch: usize,
    /// The word ids of every chunk of the sequence, for the text models (from a transcript).
    words: Option<model::ChunkWords>,
    /// `None` where the smoothed poses go out as they are (see [`MotionStream::new`]).
    rows: Option<RowStage<'p>>,
    chunks: usize,
}

/// Smoothed normalised poses → held in pauses (where the bundle says so) → de-normalised
/// exp-maps → the template's channel rows.
pub(crate) struct RowStage<'p> {
    norm: &'p bvh::Normalisation,
    decoder: bvh::features::Decoder<'p>,
    /// The pause hold and the speech flag of every frame, and the frames through it so far.
    hold: Option<(smooth::PauseHoldState, Vec<bool>)>,
    frames: usize,
}

impl<'p> MotionStream<'p> {
    /// The motion chain, ending in `rows` ([`RowStage::new`]: the BVH channel rows), or in the
    /// smoothed normalised poses (45 a frame) where `rows` is `None`, for a [`RowStage`] elsewhere
    /// (on another thread: the pause hold's speech flags may come later); `words`, the word ids of
    /// every chunk, for a text model.
    pub(crate) fn new(
        pipeline: &'p Pipeline,
        padding: [f64; audio::NUM_COEFFS],
        rows: Option<RowStage<'p>>,
        words: Option<model::ChunkWords>,
    ) -> Result<Self> {
        Ok(MotionStream {
            // A model that reads only the centre frames needs no look-ahead, nor the windows.
            windows: pipeline
                .generator()
                .reads_windows()
                .then(|| audio::ContextWindowStream::new(audio::CONTEXT_HALF_WIDTH, padding)),
            chunks: ChunkStage {
                predictor: model::StreamingPredictor::new(
                    pipeline.generator(),
                    pipeline.bundle().info.prev_pose,
                )?,
                smoother: smooth::StreamingSavGol::new(
                    pipeline.smoother().clone(),
                    bvh::features::NUM_FEATURES,
                ),
                pending: Vec::new(),
                padding: padding.map(|v| v as f32),
                batch: 1,
                words,
                rows,
                chunks: 0,
            },
        })
    }

    /// Run as many chunks together as keep every thread busy (their encoders in parallel), where
    /// all of the input is at hand and latency does not matter: the same rows, in bigger steps.
    pub(crate) fn in_batches(mut self) -> Self {
        self.chunks.batch = self.chunks.predictor.parallel_chunks();
        self
    }

    /// A normalised feature frame in; the BVH channel rows (or smoothed poses) it completes out.
    pub(crate) fn push(&mut self, frame: &[f64; audio::NUM_COEFFS]) -> Result<Vec<f64>> {
        match &mut self.windows {
            Some(windows) => {
                let windows = windows.push(frame);
                self.chunks.windows_in(&windows, false)
            }
            None => self.chunks.windows_in(frame, false),
        }
    }

    /// End of input: the rest of the motion, and the number of chunks run.
    pub(crate) fn finish(self) -> Result<(Vec<f64>, usize)> {
        let MotionStream {
            windows,
            mut chunks,
        } = self;
        let rest = windows.map(audio::ContextWindowStream::finish);
        let mut rows = chunks.windows_in(rest.as_deref().unwrap_or_default(), true)?;
        let ChunkStage {
            smoother,
            rows: mut row_stage,
            chunks,
            ..
        } = chunks;
        rows.extend(RowStage::out(row_stage.as_mut(), smoother.finish())?);
        Ok((rows, chunks))
    }
}

impl ChunkStage<'_> {
    /// The next context windows (or centre frames) in: the rows of the chunks they complete (of
    /// every chunk left where this is the `last` call).
    fn windows_in(&mut self, windows: &[f64], last: bool) -> Result<Vec<f64>> {
        self.pending.extend(windows.iter().map(|&v| v as f32));
        let chunk = self.predictor.chunk_frames() * self.predictor.frame_width();
        let batch = chunk * self.batch;
        let mut rows = Vec::new();
        while self.pending.len() >= batch || (last && !self.pending.is_empty()) {
            let take = batch.min(self.pending.len());
            let count = take.div_ceil(chunk);
            let words = self.words.as_ref().map(|w| w.range(self.chunks, count));
            let input = self
                .predictor
                .frame_input(&self.pending[..take], &self.padding);
            let poses = self.predictor.push_frames(input, words.as_ref())?;
            self.pending.drain(..take);
            self.chunks += count;
            let mut smoothed = Vec::new();
            let mut row = [0.0; bvh::features::NUM_FEATURES];
            for pose in poses.chunks_exact(bvh::features::NUM_FEATURES) {
                for (r, &v) in row.iter_mut().zip(pose) {
                    *r = f64::from(v);
                }
                smoothed.extend(self.smoother.push(&row));
            }
            rows.extend(RowStage::out(self.rows.as_mut(), smoothed)?);
        }
        Ok(rows)
    }
}

impl<'p> RowStage<'p> {
    /// The rows of `pipeline`'s skeleton; `speech` (one flag per 20-fps frame) where it holds the
    /// motion in pauses ([`Pipeline::pause_hold`]).
    pub(crate) fn new(pipeline: &'p Pipeline, speech: Option<Vec<bool>>) -> Result<Self> {
        Ok(RowStage {
            norm: pipeline.denormalisation(),
            decoder: bvh::features::Decoder::new(pipeline.template())?,
            hold: pipeline
                .pause_hold()
                .zip(speech)
                .map(|(h, s)| (h.start(bvh::features::NUM_FEATURES), s)),
            frames: 0,
        })
    }

    /// What a motion chain ending in `stage` gives out for smoothed poses: their channel rows,
    /// or the poses themselves where it has no row stage.
    fn out(stage: Option<&mut Self>, smoothed: Vec<f64>) -> Result<Vec<f64>> {
        match stage {
            Some(stage) => stage.channels(smoothed),
            None => Ok(smoothed),
        }
    }

    /// The channel rows of smoothed normalised poses (45 a frame), the next frames of the motion.
    pub(crate) fn channels(&mut self, mut poses: Vec<f64>) -> Result<Vec<f64>> {
        let mut rows = Vec::new();
        if poses.is_empty() {
            return Ok(rows);
        }
        for pose in poses.chunks_exact_mut(bvh::features::NUM_FEATURES) {
            if let Some((state, speech)) = &mut self.hold {
                state.push(pose, speech.get(self.frames).copied().unwrap_or(false));
            }
            self.frames += 1;
        }
        self.norm.denormalise(&mut poses)?;
        self.decoder
            .rows(&bvh::ExpMapFeatures::new(poses)?, &mut rows);
        Ok(rows)
    }
}

/// Raw PCM on standard input: `s16le:RATE:CHANNELS` (signed 16-bit little-endian, interleaved).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFormat {
    /// Sample rate (Hz).
    pub rate: u32,
    /// Interleaved channels, mixed to mono by their average.
    pub channels: u16,
}

impl std::str::FromStr for RawFormat {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let bad = || format!("{s:?}: expected s16le:RATE:CHANNELS, e.g. s16le:44100:1");
        match parts.as_slice() {
            ["s16le", rate, channels] => {
                let rate: u32 = rate.parse().map_err(|_| bad())?;
                let channels: u16 = channels.parse().map_err(|_| bad())?;
                if channels == 0
                    || !(audio::MIN_SAMPLE_RATE..=audio::MAX_SAMPLE_RATE).contains(&rate)
                {
                    return Err(format!(
                        "{s:?}: the rate must be {} to {} Hz and there must be at least one channel",
                        audio::MIN_SAMPLE_RATE,
                        audio::MAX_SAMPLE_RATE
                    ));
                }
                Ok(RawFormat { rate, channels })
            }
            [format, _, _] => Err(format!("{s:?}: only s16le is read, not {format}")),
            _ => Err(bad()),
        }
    }
}

/// Where the audio comes from.
pub enum Input<'a> {
    /// A WAV file played as if live.
    File {
        /// The file.
        path: &'a Path,
        /// Its pacing.
        pacing: Pacing,
    },
    /// Raw PCM read from standard input as it arrives.
    Stdin(RawFormat),
    /// Blocks of interleaved samples (full scale ±1) as a device delivers them (the microphone);
    /// the input ends when the sender is dropped.
    Blocks(Arriving),
}

/// A source that delivers blocks of interleaved float samples as they are recorded.
pub struct Arriving {
    /// What to call it in messages.
    pub name: String,
    /// Sample rate (Hz).
    pub rate: u32,
    /// Interleaved channels, averaged to mono.
    pub channels: u16,
    /// The blocks.
    pub blocks: std::sync::mpsc::Receiver<Vec<f32>>,
}

/// Frames before a running cepstral normalisation starts (2 s): the first frames are held until
/// then and normalised with the statistics of all of them.
const WARM_UP_FRAMES: usize = 40;

/// What a source that delivers audio as it is spoken gave the chain.
enum Arrival {
    /// Mono samples on the int16 scale, and when they arrived.
    Samples(Vec<f64>, Instant),
    /// Nothing yet (a wait timed out, a read was interrupted).
    Nothing,
    /// The source ended.
    End,
}

/// The live chain from audio blocks to BVH rows.
struct Chain<'p, 'r> {
    /// Standard input at another rate than the model's: converted as it arrives.
    resampler: Option<audio::StreamResampler>,
    extractor: audio::StreamingExtractor,
    frames: FrameSink<'p, 'r>,
}

/// Feature frames → normalisation → motion → [`Output`].
struct FrameSink<'p, 'r> {
    pipeline: &'p Pipeline,
    normalisation: Normalisation,
    motion: Option<MotionStream<'p>>,
    /// Frames held during a running normalisation's warm-up.
    held: Vec<[f64; audio::NUM_COEFFS]>,
    out: Output<'r>,
}

enum Normalisation {
    /// Raw MFCCs.
    None,
    /// The statistics of the whole recording (a file).
    Fixed(audio::CepstralStats),
    /// The statistics of the frames so far (a live source).
    Running(audio::RunningCepstralStats),
}

impl<'p, 'r> Chain<'p, 'r> {
    /// The chain for audio that arrives as it is spoken (standard input, a device) at `rate`:
    /// resampled to the model's rate as it comes, normalised with running statistics.
    fn arriving(
        pipeline: &'p Pipeline,
        name: &str,
        rate: u32,
        recorder: Option<Recorder<'r>>,
        tap: Option<Sender<viewer::LiveUpdate>>,
        notices: &mut Vec<String>,
    ) -> Result<Self> {
        let model_rate = pipeline.bundle().info.training_sample_rate.unwrap_or(rate);
        let resampler = if model_rate == rate {
            None
        } else {
            notices.push(format!(
                "{name}: resampling {rate} Hz to the model's training rate of {model_rate} Hz as it arrives"
            ));
            Some(audio::StreamResampler::new(rate, model_rate)?)
        };
        if pipeline.pause_hold().is_some() {
            notices.push(format!(
                "{name}: no pause hold (it needs the speech analysis of the whole recording); \
                 the motion is the model's as it comes"
            ));
        }
        let recipe = pipeline.bundle().info.feature_recipe.cepstral_normalisation;
        Ok(Chain {
            resampler,
            extractor: audio::StreamingExtractor::new(model_rate)?,
            frames: FrameSink {
                pipeline,
                normalisation: match recipe {
                    audio::CepstralNormalisation::None => Normalisation::None,
                    audio::CepstralNormalisation::PerRecording => {
                        Normalisation::Running(audio::RunningCepstralStats::default())
                    }
                },
                motion: None,
                held: Vec::new(),
                out: Output::new(recorder, pipeline.template().num_channels(), rate, tap),
            },
        })
    }

    /// Run the chain on a source that delivers audio as it is spoken, `next` waiting for each
    /// piece, until it ends or the run is stopped; returns the output, the chunks run, the mono
    /// samples fed and whether the run was stopped.
    fn run_arriving(
        mut self,
        mut next: impl FnMut() -> Result<Arrival>,
    ) -> Result<(Output<'r>, usize, usize, bool)> {
        let mut fed = 0usize;
        let mut interrupted = false;
        loop {
            if self.stopped() {
                interrupted = true;
                break;
            }
            match next()? {
                Arrival::Samples(mono, arrived) => {
                    fed += mono.len();
                    self.push(&mono, arrived)?;
                }
                Arrival::Nothing => {}
                Arrival::End => break,
            }
        }
        let (out, chunks) = self.finish(!interrupted)?;
        Ok((out, chunks, fed, interrupted))
    }

    /// Whether the run is to stop: a signal, or the window was closed.
    fn stopped(&self) -> bool {
        crate::interrupt::received().is_some() || self.frames.out.closed
    }

    /// Feed mono samples that arrived at `arrived` (latency counts from the arrival of the input
    /// samples, before any resampling).
    fn push(&mut self, block: &[f64], arrived: Instant) -> Result<()> {
        self.frames.out.arrived(block, arrived);
        let mut frames = Vec::new();
        match self.resampler.as_mut() {
            Some(r) => self.extractor.push(&r.push(block)?, &mut frames),
            None => self.extractor.push(block, &mut frames),
        };
        frames.into_iter().try_for_each(|f| self.frames.frame(f))
    }

    /// End of input (`padded`: also the frames that reach into the end-of-file padding).
    fn finish(self, padded: bool) -> Result<(Output<'r>, usize)> {
        let Chain {
            resampler,
            mut extractor,
            frames: mut sink,
        } = self;
        let mut frames = Vec::new();
        // the samples that arrived and wait in the resampler's block
        if let Some(r) = resampler {
            extractor.push(&r.finish()?, &mut frames);
        }
        if padded {
            extractor.finish(&mut frames);
        }
        frames.into_iter().try_for_each(|f| sink.frame(f))?;
        sink.finish()
    }
}

impl<'p, 'r> FrameSink<'p, 'r> {
    fn frame(&mut self, mut f: [f64; audio::NUM_COEFFS]) -> Result<()> {
        match &mut self.normalisation {
            Normalisation::None => {}
            Normalisation::Fixed(stats) => stats.normalise(&mut f),
            Normalisation::Running(running) => {
                running.push(&f);
                if self.motion.is_none() {
                    self.held.push(f);
                    if self.held.len() >= WARM_UP_FRAMES {
                        self.start_running()?;
                    }
                    return Ok(());
                }
                running.current().normalise(&mut f);
            }
        }
        let motion = match &mut self.motion {
            Some(m) => m,
            None => self.motion.insert(MotionStream::new(
                self.pipeline,
                audio::SILENCE_VECTOR,
                Some(RowStage::new(self.pipeline, None)?),
                None,
            )?),
        };
        let rows = motion.push(&f)?;
        self.out.emit(rows)
    }

    /// End of a running normalisation's warm-up: the held frames are normalised with the
    /// statistics of all of them; windows before the audio are padded with the quietest of them.
    fn start_running(&mut self) -> Result<()> {
        let Normalisation::Running(running) = &self.normalisation else {
            return Ok(());
        };
        let stats = running.current();
        let mut held = std::mem::take(&mut self.held);
        for f in &mut held {
            stats.normalise(f);
        }
        let padding = held
            .iter()
            .min_by(|a, b| a[0].total_cmp(&b[0]))
            .copied()
            .unwrap_or(audio::SILENCE_VECTOR);
        let rows = RowStage::new(self.pipeline, None)?;
        let mut motion = MotionStream::new(self.pipeline, padding, Some(rows), None)?;
        for f in &held {
            let rows = motion.push(f)?;
            self.out.emit(rows)?;
        }
        self.motion = Some(motion);
        Ok(())
    }

    fn finish(mut self) -> Result<(Output<'r>, usize)> {
        if self.motion.is_none() {
            self.start_running()?;
        }
        let chunks = match self.motion.take() {
            Some(m) => {
                let (rows, chunks) = m.finish()?;
                self.out.emit(rows)?;
                chunks
            }
            None => 0,
        };
        Ok((self.out, chunks))
    }
}

/// Where produced rows go: the recorder, and the latency of each frame.
struct Output<'r> {
    frames: usize,
    latencies: Vec<f64>,
    /// The largest of `latencies` (the live readout's, without a scan per chunk).
    max_latency: f64,
    recorder: Option<Recorder<'r>>,
    channels: usize,
    rate: u32,
    /// (samples arrived in all, when) per block.
    arrivals: Vec<(usize, Instant)>,
    /// Where the live window gets what arrives and what is produced.
    tap: Option<Sender<viewer::LiveUpdate>>,
    /// The window was closed (its end of `tap` is gone): the run stops.
    closed: bool,
    /// Where poses go to an avatar as they are produced (`--vmc`).
    vmc: Option<&'r vmc::Playout>,
}

impl<'r> Output<'r> {
    fn new(
        recorder: Option<Recorder<'r>>,
        channels: usize,
        rate: u32,
        tap: Option<Sender<viewer::LiveUpdate>>,
    ) -> Self {
        Output {
            frames: 0,
            latencies: Vec::new(),
            max_latency: 0.0,
            recorder,
            channels,
            rate,
            arrivals: Vec::new(),
            tap,
            closed: false,
            vmc: None,
        }
    }

    fn arrived(&mut self, block: &[f64], at: Instant) {
        let total = self.arrivals.last().map_or(0, |a| a.0) + block.len();
        self.arrivals.push((total, at));
        if let Some(tap) = &self.tap {
            let samples = block.iter().map(|&v| (v / 32768.0) as f32).collect();
            self.closed |= tap
                .send(viewer::LiveUpdate::Samples(samples, self.rate))
                .is_err();
        }
    }

    fn emit(&mut self, rows: Vec<f64>) -> Result<()> {
        let now = Instant::now();
        let n = rows.len() / self.channels.max(1);
        for k in 0..n {
            // The audio at the frame's end, (frame + 1) / 20 s, arrived with the block holding it
            // (frames reaching into the end padding count from the last block).
            let end = (self.frames + k + 1) as f64 / f64::from(audio::FEATURE_FPS);
            let sample = (end * f64::from(self.rate)) as usize;
            let i = self.arrivals.partition_point(|a| a.0 < sample);
            if let Some(&(_, at)) = self.arrivals.get(i).or(self.arrivals.last()) {
                let ms = now.saturating_duration_since(at).as_secs_f64() * 1e3;
                self.max_latency = self.max_latency.max(ms);
                self.latencies.push(ms);
            }
            // Later frames end later: the blocks before this one are not looked up again.
            self.arrivals
                .drain(..i.min(self.arrivals.len().saturating_sub(1)));
        }
        self.frames += n;
        if let Some(vmc) = self.vmc {
            for row in rows.chunks_exact(self.channels) {
                vmc.push(row.to_vec());
            }
        }
        if let Some(r) = self.recorder.as_mut() {
            r.append(&rows, self.channels)?;
        }
        if let Some(tap) = &self.tap
            && n > 0
        {
            let last = self.latencies.last().copied().unwrap_or(0.0);
            let max = self.max_latency;
            let seconds = self.frames as f64 / f64::from(audio::FEATURE_FPS);
            let readout =
                format!("live: {seconds:.1} s of motion, latency {last:.0} ms (max {max:.0} ms)");
            self.closed |= tap.send(viewer::LiveUpdate::Readout(readout)).is_err()
                || tap.send(viewer::LiveUpdate::Rows(rows)).is_err();
        }
        Ok(())
    }
}

/// Run the live chain on `input`; every BVH channel row goes to `record` (when given) and to
/// `vmc` (when given) as it is produced. A SIGINT / SIGTERM stops the input; what was produced is
/// still recorded as a complete file, and the stats say `interrupted`.
pub fn run(
    pipeline: &Pipeline,
    input: Input<'_>,
    record: Option<(&Path, Overwrite)>,
    mut tap: Option<Sender<viewer::LiveUpdate>>,
    vmc: Option<&vmc::Playout>,
) -> Result<LiveStats> {
    let name = match &input {
        Input::File { path, .. } => path.display().to_string(),
        Input::Stdin(_) => "standard input".to_string(),
        Input::Blocks(source) => source.name.clone(),
    };
    if pipeline.needs_transcript() {
        bail!(
            "{name}: live mode runs audio-only models; the {} model also reads word timings",
            pipeline.kind()
        );
    }
    if let Input::File { pacing, .. } = &input
        && !(pacing.speed.is_finite() && pacing.speed > 0.0)
    {
        bail!("--speed {}: must be a positive number", pacing.speed);
    }
    let recorder = match record {
        Some((path, overwrite)) => Some(Recorder::new(path, overwrite)?),
        None => None,
    };
    let recipe = pipeline.bundle().info.feature_recipe.cepstral_normalisation;
    let channels = pipeline.template().num_channels();
    let speed = match &input {
        Input::File { pacing, .. } => pacing.speed,
        Input::Stdin(_) | Input::Blocks(_) => 1.0,
    };
    let mut notices = Vec::new();
    let start = Instant::now();
    let (out, chunks, fed, rate, interrupted) = match input {
        Input::File { path, pacing } => {
            let (samples, rate, _) = pipeline.read_audio(
                path,
                &mut notices,
                &mut crate::pipeline::Timings::default(),
            )?;
            let mfcc =
                audio::MfccExtractor::new(rate).with_context(|| path.display().to_string())?;
            // The normalisation `generate` applies: per recording, from the whole file.
            let (normalisation, padding) = match recipe {
                audio::CepstralNormalisation::None => (Normalisation::None, audio::SILENCE_VECTOR),
                audio::CepstralNormalisation::PerRecording => {
                    let (padding, stats) =
                        recipe.apply_with_stats(&mut mfcc.features_20fps(&samples));
                    (
                        stats.map_or(Normalisation::None, Normalisation::Fixed),
                        padding,
                    )
                }
            };
            // The pause hold `generate` applies: pauses from the speech activity of the file.
            let speech = pipeline
                .speech_mask(&samples, rate)
                .with_context(|| path.display().to_string())?;
            let mut chain = Chain {
                resampler: None,
                extractor: audio::StreamingExtractor::with_extractor(mfcc),
                frames: FrameSink {
                    pipeline,
                    normalisation,
                    motion: Some(MotionStream::new(
                        pipeline,
                        padding,
                        Some(RowStage::new(pipeline, speech)?),
                        None,
                    )?),
                    held: Vec::new(),
                    out: Output::new(recorder, channels, rate, tap.take()),
                },
            };
            chain.frames.out.vmc = vmc;
            let block = ((f64::from(rate) * BLOCK_SECONDS).round() as usize).max(1);
            let mut fed = 0usize;
            let mut interrupted = false;
            let until = pacing
                .until_s
                .map_or(usize::MAX, |s| (s.max(0.0) * f64::from(rate)) as usize);
            for piece in samples.chunks(block) {
                if chain.stopped() || fed >= until {
                    interrupted = true;
                    break;
                }
                // This block has arrived once the audio up to its end would have been spoken.
                let due = start
                    + Duration::from_secs_f64(
                        (fed + piece.len()) as f64 / f64::from(rate) / pacing.speed,
                    );
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                fed += piece.len();
                chain.push(piece, due)?;
            }
            let (out, chunks) = chain.finish(!interrupted)?;
            (out, chunks, fed, rate, interrupted)
        }
        Input::Stdin(format) => {
            let mut chain = Chain::arriving(
                pipeline,
                "standard input",
                format.rate,
                recorder,
                tap.take(),
                &mut notices,
            )?;
            chain.frames.out.vmc = vmc;
            let frame_bytes = 2 * usize::from(format.channels);
            let block =
                ((f64::from(format.rate) * BLOCK_SECONDS).round() as usize).max(1) * frame_bytes;
            let mut stdin = std::io::stdin().lock();
            let mut buf = vec![0u8; block];
            let mut carry: Vec<u8> = Vec::new();
            let (out, chunks, fed, interrupted) = chain.run_arriving(|| {
                let n = match std::io::Read::read(&mut stdin, &mut buf) {
                    Ok(0) => return Ok(Arrival::End),
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {
                        return Ok(Arrival::Nothing);
                    }
                    Err(e) => return Err(e).context("reading standard input"),
                };
                let arrived = Instant::now();
                carry.extend_from_slice(&buf[..n]);
                let whole = carry.len() / frame_bytes * frame_bytes;
                // Mixed as the model's WAVs are (its stereo mix).
                let (mono, _) =
                    audio::mix_s16le(&carry[..whole], format.channels, pipeline.stereo_mix());
                carry.drain(..whole);
                Ok(Arrival::Samples(mono, arrived))
            })?;
            (out, chunks, fed, format.rate, interrupted)
        }
        Input::Blocks(source) => {
            let mut chain = Chain::arriving(
                pipeline,
                &source.name,
                source.rate,
                recorder,
                tap.take(),
                &mut notices,
            )?;
            chain.frames.out.vmc = vmc;
            let channels = usize::from(source.channels.max(1));
            let (out, chunks, fed, interrupted) = chain.run_arriving(|| {
                let (block, arrived) = match source.blocks.recv_timeout(Duration::from_millis(100))
                {
                    Ok(block) => (block, Instant::now()),
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => return Ok(Arrival::Nothing),
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                        return Ok(Arrival::End);
                    }
                };
                // on the int16 scale the model's WAVs are read on, channels averaged
                Ok(Arrival::Samples(
                    block
                        .chunks_exact(channels)
                        .map(|c| {
                            c.iter().map(|&v| f64::from(v)).sum::<f64>() * 32768.0 / channels as f64
                        })
                        .collect(),
                    arrived,
                ))
            })?;
            (out, chunks, fed, source.rate, interrupted)
        }
    };
    if let Some(r) = out.recorder {
        r.finish(pipeline.template())?;
    }
    let frames_out = out.frames;
    let mut latencies = out.latencies;
    latencies.sort_by(f64::total_cmp);
    let pick = |q: f64| {
        latencies
            .get(((latencies.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    Ok(LiveStats {
        input: name,
        audio_seconds: fed as f64 / f64::from(rate),
        wall_seconds: start.elapsed().as_secs_f64(),
        speed,
        frames: frames_out,
        chunks,
        latency_ms: Latency {
            p50: pick(0.5),
            p95: pick(0.95),
            max: latencies.last().copied().unwrap_or(0.0),
        },
        interrupted,
        notices,
    })
}

/// Write `stats` as JSON to `path` (atomically).
pub fn write_stats(stats: &LiveStats, path: &Path, overwrite: Overwrite) -> Result<()> {
    let mut text = serde_json::to_string_pretty(stats).context("JSON encoding")?;
    text.push('\n');
    Ok(output::write_bytes_atomic(
        path,
        overwrite,
        text.as_bytes(),
    )?)
}
