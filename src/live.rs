//! Live generation: audio in small blocks at the pace it would arrive, motion out frame by frame.
//!
//! The chain is the batch one, every stage in its streaming form: [`audio::StreamingExtractor`]
//! (20-fps MFCC frames as soon as their samples are in) → the bundle's cepstral normalisation →
//! [`audio::ContextWindowStream`] (a window once its 30 frames of look-ahead are in) →
//! [`model::StreamingPredictor`] (one 20-frame chunk at a time, the previous poses carried) →
//! [`smooth::StreamingSavGol`] (4 frames of delay) → de-normalisation → BVH channels. Each stage
//! equals its batch form bit for bit, so the motion of a file played live equals `generate`'s.
//!
//! Input here is a WAV file played as if live (`--input`, paced at real time or `--speed N` times
//! faster). A model with per-recording normalisation gets the statistics of the whole file, computed
//! before playback starts, as `generate` uses them (a live source would need a running estimate).

use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::output::{Overwrite, check_writable, persist, temp_file_beside};
use crate::pipeline::Pipeline;

/// Audio per block fed to the extractor (10 ms).
const BLOCK_SECONDS: f64 = 0.01;

/// How the input is played.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacing {
    /// 1 = real time; N = N times faster.
    pub speed: f64,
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
    /// The pacing factor.
    pub speed: f64,
    /// Pose frames produced (20 fps).
    pub frames: usize,
    /// Model chunks run.
    pub chunks: usize,
    /// Per pose frame: wall time from the arrival of the audio at the frame's end to the frame's
    /// output, in ms (p50, p95, max); it includes the chunking (1 s), the smoothing's 4 frames and,
    /// for models that read whole context windows, their 1.5 s of look-ahead, scaled by the pacing.
    pub latency_ms: Latency,
    /// Whether the run was stopped by a signal before the input ended.
    pub interrupted: bool,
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

/// A BVH written frame by frame: the motion lines go to a temporary file beside the output, and
/// [`Recorder::finish`] writes the header with the final frame count, the lines after it, and
/// renames the result into place — the same bytes as writing the whole motion at once.
struct Recorder<'a> {
    path: &'a Path,
    overwrite: Overwrite,
    body: BufWriter<tempfile::NamedTempFile>,
    frames: usize,
}

impl<'a> Recorder<'a> {
    fn new(path: &'a Path, overwrite: Overwrite) -> Result<Self> {
        check_writable(path, overwrite)?;
        Ok(Recorder {
            body: BufWriter::new(temp_file_beside(path)?),
            path,
            overwrite,
            frames: 0,
        })
    }

    fn append(&mut self, motion: &[f64], channels: usize) -> Result<()> {
        bvh::write_frames(&mut self.body, motion, channels)
            .with_context(|| format!("{}: writing failed", self.path.display()))?;
        self.frames += motion.len() / channels.max(1);
        Ok(())
    }

    fn finish(self, template: &bvh::Bvh) -> Result<()> {
        let what = || format!("{}: writing failed", self.path.display());
        let mut body = self
            .body
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(what)?;
        body.rewind().with_context(what)?;
        let (file, tmp) = temp_file_beside(self.path)?.into_parts();
        let mut out = BufWriter::new(file);
        template
            .write_header(&mut out, self.frames, 1.0 / f64::from(audio::FEATURE_FPS))
            .with_context(what)?;
        std::io::copy(&mut body, &mut out).with_context(what)?;
        let file = out
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(what)?;
        file.sync_all().with_context(what)?;
        persist(tmp, self.path, self.overwrite)
    }
}

/// Everything after the features: windows, chunks, smoothing, BVH channels.
struct MotionStream<'p> {
    pipeline: &'p Pipeline,
    windows: audio::ContextWindowStream,
    predictor: model::StreamingPredictor<'p>,
    smoother: smooth::StreamingSavGol,
    /// Context windows waiting for a full chunk (f32, as the model takes them).
    pending: Vec<f32>,
    norm: bvh::Normalisation,
    chunks: usize,
}

impl<'p> MotionStream<'p> {
    fn new(pipeline: &'p Pipeline, padding: [f64; audio::NUM_COEFFS]) -> Result<Self> {
        let norm = &pipeline.bundle().normalisation;
        Ok(MotionStream {
            // A model that reads only the centre frames needs no look-ahead.
            windows: if pipeline.generator().reads_windows() {
                audio::ContextWindowStream::new(audio::CONTEXT_HALF_WIDTH, padding)
            } else {
                audio::ContextWindowStream::centre_only(audio::CONTEXT_HALF_WIDTH, padding)
            },
            predictor: model::StreamingPredictor::new(
                pipeline.generator(),
                pipeline.bundle().info.prev_pose,
            )?,
            smoother: smooth::StreamingSavGol::new(
                pipeline.smoother().clone(),
                bvh::features::NUM_FEATURES,
            ),
            pending: Vec::new(),
            norm: bvh::Normalisation {
                max_val: norm.max_val.clone(),
                mean_pose: norm.mean_pose.clone(),
            },
            chunks: 0,
            pipeline,
        })
    }

    /// A normalised feature frame in; the BVH channel rows it completes out.
    fn push(&mut self, frame: &[f64; audio::NUM_COEFFS]) -> Result<Vec<f64>> {
        let windows = self.windows.push(frame);
        self.windows_in(&windows, false)
    }

    /// End of input: the rest of the motion.
    fn finish(mut self) -> Result<(Vec<f64>, usize)> {
        let windows = std::mem::replace(
            &mut self.windows,
            audio::ContextWindowStream::new(0, [0.0; audio::NUM_COEFFS]),
        )
        .finish();
        let mut rows = self.windows_in(&windows, true)?;
        let smoother = std::mem::replace(
            &mut self.smoother,
            smooth::StreamingSavGol::new(self.pipeline.smoother().clone(), 1),
        );
        rows.extend(self.channels(smoother.finish())?);
        Ok((rows, self.chunks))
    }

    fn windows_in(&mut self, windows: &[f64], last: bool) -> Result<Vec<f64>> {
        self.pending.extend(windows.iter().map(|&v| v as f32));
        let w = (2 * audio::CONTEXT_HALF_WIDTH + 1) * audio::NUM_COEFFS;
        let chunk = self.predictor.chunk_frames() * w;
        let mut rows = Vec::new();
        while self.pending.len() >= chunk || (last && !self.pending.is_empty()) {
            let take = chunk.min(self.pending.len());
            let poses = self.predictor.push_chunk(&self.pending[..take], None)?;
            self.pending.drain(..take);
            self.chunks += 1;
            let mut smoothed = Vec::new();
            for pose in poses.chunks_exact(bvh::features::NUM_FEATURES) {
                let row: Vec<f64> = pose.iter().map(|&v| f64::from(v)).collect();
                smoothed.extend(self.smoother.push(&row));
            }
            rows.extend(self.channels(smoothed)?);
        }
        Ok(rows)
    }

    /// Smoothed normalised poses → de-normalised exp-maps → the template's channel rows.
    fn channels(&self, mut poses: Vec<f64>) -> Result<Vec<f64>> {
        if poses.is_empty() {
            return Ok(poses);
        }
        self.norm.denormalise(&mut poses)?;
        let features = bvh::ExpMapFeatures::new(poses)?;
        let motion = bvh::features::decode(&features, self.pipeline.template())?;
        Ok(motion.motion().to_vec())
    }
}

/// Where produced rows go: the recorder, and the latency of each frame.
struct Output<'a, 'r, F: Fn(usize) -> Instant> {
    frames: usize,
    latencies: Vec<f64>,
    recorder: Option<Recorder<'r>>,
    channels: usize,
    rate: u32,
    arrival: &'a F,
}

impl<F: Fn(usize) -> Instant> Output<'_, '_, F> {
    fn emit(&mut self, rows: Vec<f64>) -> Result<()> {
        let now = Instant::now();
        let n = rows.len() / self.channels.max(1);
        for k in 0..n {
            // The audio at the frame's end, (frame + 1) / 20 s, arrived at:
            let end = (self.frames + k + 1) as f64 / f64::from(audio::FEATURE_FPS);
            let due = (self.arrival)((end * f64::from(self.rate)) as usize);
            self.latencies
                .push(now.saturating_duration_since(due).as_secs_f64() * 1e3);
        }
        self.frames += n;
        if let Some(r) = self.recorder.as_mut() {
            r.append(&rows, self.channels)?;
        }
        Ok(())
    }
}

/// Play `wav_path` through the live chain at `pacing`; every BVH channel row goes to `record`
/// (when given) as it is produced. A SIGINT / SIGTERM stops the playback; what was produced is
/// still recorded as a complete file, and the stats say `interrupted`.
pub fn run_file(
    pipeline: &Pipeline,
    wav_path: &Path,
    pacing: Pacing,
    record: Option<(&Path, Overwrite)>,
) -> Result<LiveStats> {
    if pipeline.needs_transcript() {
        bail!(
            "{}: live mode runs audio-only models; the {} model also reads word timings",
            wav_path.display(),
            pipeline.kind()
        );
    }
    if !(pacing.speed.is_finite() && pacing.speed > 0.0) {
        bail!("--speed {}: must be a positive number", pacing.speed);
    }
    let recorder = match record {
        Some((path, overwrite)) => Some(Recorder::new(path, overwrite)?),
        None => None,
    };
    let wav = audio::Wav::read_with(wav_path, pipeline.stereo_mix())?;
    let (samples, rate) = match pipeline.bundle().info.training_sample_rate {
        Some(to) if to != wav.sample_rate => (
            audio::resample(&wav.samples, wav.sample_rate, to)
                .with_context(|| wav_path.display().to_string())?,
            to,
        ),
        _ => (wav.samples, wav.sample_rate),
    };
    let mfcc = audio::MfccExtractor::new(rate).with_context(|| wav_path.display().to_string())?;
    // The normalisation `generate` applies: per recording, from the whole file, before playback.
    let recipe = pipeline.bundle().info.feature_recipe.cepstral_normalisation;
    let (stats, padding) = match recipe {
        audio::CepstralNormalisation::None => (None, audio::SILENCE_VECTOR),
        audio::CepstralNormalisation::PerRecording => {
            let mut all = mfcc.features_20fps(&samples);
            let stats = audio::CepstralStats::of(&all);
            let padding = recipe.apply(&mut all);
            (Some(stats), padding)
        }
    };
    let mut extractor = audio::StreamingExtractor::with_extractor(mfcc);
    let mut motion = MotionStream::new(pipeline, padding)?;
    let channels = pipeline.template().num_channels();

    let block = ((f64::from(rate) * BLOCK_SECONDS).round() as usize).max(1);
    let start = Instant::now();
    // Wall time at which the audio up to sample n has arrived.
    let arrival =
        |n: usize| start + Duration::from_secs_f64(n as f64 / f64::from(rate) / pacing.speed);
    let mut out = Output {
        frames: 0,
        latencies: Vec::new(),
        recorder,
        channels,
        rate,
        arrival: &arrival,
    };
    let mut interrupted = false;
    let mut fed = 0usize;
    let mut frames = Vec::new();
    for piece in samples.chunks(block) {
        if crate::interrupt::received().is_some() {
            interrupted = true;
            break;
        }
        let due = arrival(fed + piece.len());
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        fed += piece.len();
        frames.clear();
        extractor.push(piece, &mut frames);
        for f in &mut frames {
            if let Some(s) = &stats {
                s.normalise(f);
            }
            out.emit(motion.push(f)?)?;
        }
    }
    if !interrupted {
        frames.clear();
        extractor.finish(&mut frames);
        for f in &mut frames {
            if let Some(s) = &stats {
                s.normalise(f);
            }
            out.emit(motion.push(f)?)?;
        }
    }
    let (rows, chunks) = motion.finish()?;
    out.emit(rows)?;
    if let Some(r) = out.recorder.take() {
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
        input: wav_path.display().to_string(),
        audio_seconds: fed as f64 / f64::from(rate),
        wall_seconds: start.elapsed().as_secs_f64(),
        speed: pacing.speed,
        frames: frames_out,
        chunks,
        latency_ms: Latency {
            p50: pick(0.5),
            p95: pick(0.95),
            max: latencies.last().copied().unwrap_or(0.0),
        },
        interrupted,
    })
}

/// Write `stats` as JSON to `path` (atomically).
pub fn write_stats(stats: &LiveStats, path: &Path, overwrite: Overwrite) -> Result<()> {
    let mut text = serde_json::to_string_pretty(stats).context("JSON encoding")?;
    text.push('\n');
    crate::output::write_bytes_atomic(path, overwrite, text.as_bytes())?;
    let _ = std::io::stdout().flush();
    Ok(())
}
