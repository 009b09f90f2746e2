//! Where the speech is in a recording and how it is stressed: speech activity that holds with room
//! noise, breath and reverberation, a pitch track, and syllable nuclei with a prominence score from
//! loudness, pitch and length. This is what gesture timing follows (`gesturegen synth`, the motion
//! checks); the model features are the MFCCs of [`crate::MfccExtractor`], not these.
//!
//! ```
//! // one second of silence, then a 150 Hz vowel-like buzz for one second
//! let rate = 16_000;
//! let samples: Vec<f64> = (0..2 * rate)
//!     .map(|i| {
//!         let t = i as f64 / f64::from(rate);
//!         if t < 1.0 { 0.0 } else { 8000.0 * (std::f64::consts::TAU * 150.0 * t).sin().signum() }
//!     })
//!     .collect();
//! let a = audio::SpeechAnalysis::analyse(&samples, rate)?;
//! assert!(!a.is_speech(0.5) && a.is_speech(1.5));
//! assert!((a.f0_hz[150] - 150.0).abs() < 3.0);
//! # Ok::<(), audio::AudioError>(())
//! ```
//!
//! Everything runs at [`ANALYSIS_FPS`] on the signal resampled to [`ANALYSIS_RATE`] (telephone band:
//! all of it is there in 8 kHz recordings too).
//!
//! - **Level**: the power of the 150–3800 Hz band of a 32-ms Hann window, in dB relative to full scale.
//! - **Voicing and pitch**: YIN (de Cheveigné & Kawahara 2002) over 30 ms, 55–400 Hz.
//! - **Speech**: frames louder than the recording's noise floor by a margin that grows with its
//!   dynamic range, grouped into segments; a segment is speech only if it holds enough voiced frames
//!   (breath, clicks and noise bursts hold none), and gaps shorter than [`BRIDGE_S`] are bridged.
//!   The floor follows the quietest stretches of the recording (a low percentile over
//!   [`FLOOR_WINDOW_S`]), so a steady room noise, hum or hiss raises it instead of reading as speech.
//! - **Syllables**: peaks of the level inside speech with at least [`SYLLABLE_DIP_DB`] of dip on
//!   both sides; each gets a prominence from its loudness, pitch height and pitch movement and
//!   length against the syllables around it.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

use crate::Spill;
use crate::error::{AudioError, Result};
use crate::mfcc::Kernel;

mod activity;

/// Sample rate the analysis runs at, Hz.
pub const ANALYSIS_RATE: u32 = 8_000;
/// Frames per second of every per-frame vector.
pub const ANALYSIS_FPS: f64 = 100.0;
/// Gaps in speech shorter than this are bridged (stop closures, gaps between words), seconds.
pub const BRIDGE_S: f64 = 0.25;
/// Length of the window over which the noise floor is a low percentile of the level, seconds.
pub const FLOOR_WINDOW_S: f64 = 10.0;
/// The lowest the noise floor goes, dBFS (digital silence would otherwise put it at −140 dB).
pub const FLOOR_LIMIT_DB: f64 = -95.0;
/// Dip in level on both sides of a syllable nucleus, dB.
pub const SYLLABLE_DIP_DB: f64 = 2.0;

const HOP: usize = 80; // 10 ms at 8 kHz
const LEVEL_WINDOW: usize = 256; // 32 ms
const LEVEL_FFT: usize = 256;
const BAND_HZ: (f64, f64) = (150.0, 3800.0);
const YIN_WINDOW: usize = 240; // 30 ms
/// Hops in YIN's window.
const YIN_HOPS: usize = YIN_WINDOW / HOP;
const MIN_F0_HZ: f64 = 55.0;
const MAX_F0_HZ: f64 = 400.0;
/// YIN's absolute threshold on the cumulative mean normalised difference.
const YIN_THRESHOLD: f64 = 0.2;
/// A frame is voiced when YIN's dip is this deep (periodicity = 1 − dip).
const VOICED_PERIODICITY: f64 = 0.6;
/// Levels below this are silence whatever the recording's range, dBFS.
const ABSOLUTE_GATE_DB: f64 = -85.0;
/// Speech must rise at least this far above the floor, dB, and this fraction of the way from the
/// floor to the recording's loud speech.
const MIN_MARGIN_DB: f64 = 3.0;
const MARGIN_FRACTION: f64 = 0.2;
/// A recording whose loud frames are not this far above its floor holds no speech (steady noise,
/// a tone).
const MIN_RANGE_DB: f64 = 10.0;
/// A segment needs this much voiced time to be speech, seconds.
const MIN_VOICED_S: f64 = 0.06;
/// Speech shorter than this is dropped, seconds.
const MIN_SPEECH_S: f64 = 0.1;
/// Syllable nuclei are at least this far apart, seconds (English runs at 4–6 syllables a second).
const MIN_SYLLABLE_GAP_S: f64 = 0.1;
/// Half-width of the neighbourhood that a syllable's prominence is measured against, seconds: a
/// phrase's few neighbouring words, what a listener compares an accent with.
const PROMINENCE_SPAN_S: f64 = 0.6;

/// One syllable nucleus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Syllable {
    /// Analysis frame of the level peak.
    pub peak: usize,
    /// First and last frame of the syllable (the dips around the peak).
    pub start: usize,
    /// Frame after the syllable.
    pub end: usize,
    /// Level at the peak, dBFS.
    pub level_db: f64,
    /// Median pitch over its voiced frames, Hz (0 if none is voiced).
    pub f0_hz: f64,
    /// Pitch movement across it, semitones (last voiced minus first voiced).
    pub pitch_move_st: f64,
    /// Loudness, pitch height and movement, and length against the syllables within ±0.6 s, as a
    /// weighted sum of z-scores: about 0 for an ordinary syllable, above 1 for an accented one.
    pub prominence: f64,
}

/// The analysis of one recording.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeechAnalysis {
    /// Band level per frame, dBFS.
    pub level_db: Vec<f64>,
    /// Noise floor per frame, dBFS.
    pub floor_db: Vec<f64>,
    /// Periodicity per frame in [0, 1] (1 − YIN's dip).
    pub periodicity: Vec<f64>,
    /// Pitch per frame, Hz; 0 where the frame is not voiced.
    pub f0_hz: Vec<f64>,
    /// Whether the frame is inside speech (gaps under [`BRIDGE_S`] bridged).
    pub speech: Vec<bool>,
    /// Syllable nuclei in time order.
    pub syllables: Vec<Syllable>,
    /// The speaker's median pitch over voiced speech frames, Hz (0 without voiced speech).
    pub median_f0_hz: f64,
    /// The level of loud speech (95th percentile of speech frames), dBFS.
    pub speech_level_db: f64,
}

impl SpeechAnalysis {
    /// Analyse mono samples on the int16 scale (full scale ±32768, as [`crate::Wav`] holds them).
    pub fn analyse(samples: &[f64], sample_rate: u32) -> Result<SpeechAnalysis> {
        // Scaled and resampled a block at a time (the resampler gives the same samples however
        // its input is cut), so that no scaled copy of the whole signal is held.
        let mut resampler = crate::StreamResampler::new(sample_rate, ANALYSIS_RATE)?;
        let mut x = Vec::with_capacity(
            usize::try_from(resampler.resampled_len(samples.len() as u64)).unwrap_or(0),
        );
        let mut block = Vec::new();
        for piece in samples.chunks(1 << 16) {
            block.clear();
            block.extend(piece.iter().map(|&s| scale(s)));
            x.extend(resampler.push(&block)?);
        }
        x.extend(resampler.finish()?);
        let frames = x.len().div_ceil(HOP);
        let mut analysers = Vec::new();
        let level_db = per_frame(&mut analysers, 0..frames, |fa, k| {
            fa.level(&x, 0, x.len(), k)
        });
        // Frames far below the recording's loud frames are not searched for a pitch.
        let gate = pitch_gate(percentile(&level_db, 0.95));
        let (periodicity, f0_hz) = per_frame(&mut analysers, 0..frames, |fa, k| {
            if level_db[k] < gate {
                (0.0, 0.0)
            } else {
                fa.yin(&x, 0, x.len(), k)
            }
        })
        .into_iter()
        .unzip();
        Ok(SpeechAnalysis::from_frames(level_db, periodicity, f0_hz))
    }

    /// The rest of the analysis from the per-frame measurements.
    fn from_frames(level_db: Vec<f64>, periodicity: Vec<f64>, f0_hz: Vec<f64>) -> SpeechAnalysis {
        let frames = level_db.len();
        let floor_db = noise_floor(&level_db);
        let speech = speech_frames(&level_db, &floor_db, &periodicity);
        let voiced_speech: Vec<f64> = (0..frames)
            .filter(|&i| speech[i] && f0_hz[i] > 0.0)
            .map(|i| f0_hz[i])
            .collect();
        let median_f0_hz = percentile(&voiced_speech, 0.5).unwrap_or(0.0);
        let speech_levels: Vec<f64> = (0..frames)
            .filter(|&i| speech[i])
            .map(|i| level_db[i])
            .collect();
        let speech_level_db = percentile(&speech_levels, 0.95).unwrap_or(ABSOLUTE_GATE_DB);
        let syllables = syllables(&level_db, &speech, &f0_hz, median_f0_hz);
        SpeechAnalysis {
            level_db,
            floor_db,
            periodicity,
            f0_hz,
            speech,
            syllables,
            median_f0_hz,
            speech_level_db,
        }
    }

    /// Number of analysis frames.
    pub fn len(&self) -> usize {
        self.level_db.len()
    }

    /// True for an empty recording.
    pub fn is_empty(&self) -> bool {
        self.level_db.is_empty()
    }

    /// Length in seconds.
    pub fn duration(&self) -> f64 {
        self.len() as f64 / ANALYSIS_FPS
    }

    /// The analysis frame holding time `t` (seconds), clamped to the recording.
    pub fn frame_at(&self, t: f64) -> usize {
        ((t * ANALYSIS_FPS).floor().max(0.0) as usize).min(self.len().saturating_sub(1))
    }

    /// Whether time `t` (seconds) is inside speech.
    pub fn is_speech(&self, t: f64) -> bool {
        !self.is_empty() && self.speech[self.frame_at(t)]
    }

    /// The speech mask resampled to `fps` frames (nearest analysis frame of each frame's time).
    pub fn speech_at(&self, fps: f64, frames: usize) -> Vec<bool> {
        self.speech_segments().speech_at(fps, frames)
    }

    /// Stretches of speech as (first frame, frame after), in time order.
    pub fn segments(&self) -> Vec<(usize, usize)> {
        runs(&self.speech)
    }

    /// The stretches of speech and the recording's length in frames.
    pub fn speech_segments(&self) -> SpeechSegments {
        SpeechSegments {
            segments: self.segments(),
            frames: self.len(),
        }
    }

    /// Loudness of frame `i` in [0, 1]: 0 at the noise floor, 1 at loud speech.
    pub fn loudness(&self, i: usize) -> f64 {
        let floor = self.floor_db[i];
        let range = (self.speech_level_db - floor).max(MIN_RANGE_DB);
        ((self.level_db[i] - floor) / range).clamp(0.0, 1.0)
    }
}

/// Level of the speech band of each 10-ms frame (window centred on the frame's middle), dBFS: a
/// full-scale sine in the band reads −3 dB.
/// The per-frame measurements (band level, YIN) of any frame, from the 8-kHz signal or a window
/// of it: `x[0]` is sample `offset` of a signal of `len` samples, zeros outside it.
struct FrameAnalyser {
    level_fft: std::sync::Arc<dyn rustfft::Fft<f64>>,
    window: Vec<f64>,
    energy: f64,
    band: (usize, usize),
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    min_lag: usize,
    max_lag: usize,
    seg: Vec<f64>,
    /// r(τ) for τ = 0..=max_lag.
    lags: Vec<f64>,
    /// The lag products of the last hops of samples YIN's windows were cut into, by the hop's
    /// first sample (a window is three hops, so consecutive frames share two).
    hops: [(isize, Vec<f64>); YIN_HOPS],
    /// A hop's samples and the lags after it (zero outside the signal).
    hop_seg: Vec<f64>,
    kernel: Kernel,
    diff: Vec<f64>,
    prefix: Vec<f64>,
    running: Vec<f64>,
    cmnd: Vec<f64>,
}

/// Samples before a frame's centre that its measurements read (the level window's half).
const FRAME_BEFORE: usize = LEVEL_WINDOW / 2;

impl FrameAnalyser {
    fn new() -> FrameAnalyser {
        let mut planner = FftPlanner::<f64>::new();
        let level_fft = planner.plan_fft_forward(LEVEL_FFT);
        let window = hann(LEVEL_WINDOW);
        let energy: f64 = window.iter().map(|w| w * w).sum();
        let bin = |hz: f64| (hz * LEVEL_FFT as f64 / f64::from(ANALYSIS_RATE)).round() as usize;
        let band = (bin(BAND_HZ.0), bin(BAND_HZ.1).min(LEVEL_FFT / 2));
        let scratch = vec![Complex::new(0.0, 0.0); level_fft.get_inplace_scratch_len()];
        let rate = f64::from(ANALYSIS_RATE);
        let min_lag = (rate / MAX_F0_HZ).floor() as usize;
        let max_lag = Self::max_lag();
        FrameAnalyser {
            level_fft,
            window,
            energy,
            band,
            buf: vec![Complex::new(0.0, 0.0); LEVEL_FFT],
            scratch,
            min_lag,
            max_lag,
            seg: vec![0.0; YIN_WINDOW + max_lag],
            lags: vec![0.0; max_lag + 1],
            hops: std::array::from_fn(|_| (isize::MIN, vec![0.0; max_lag + 1])),
            hop_seg: vec![0.0; HOP + max_lag],
            kernel: Kernel::detect(),
            diff: vec![0.0; max_lag + 1],
            prefix: vec![0.0; YIN_WINDOW + max_lag + 1],
            running: vec![0.0; max_lag + 1],
            cmnd: vec![1.0; max_lag + 1],
        }
    }

    /// YIN's largest lag, in samples (the period of [`MIN_F0_HZ`]).
    fn max_lag() -> usize {
        (f64::from(ANALYSIS_RATE) / MIN_F0_HZ).ceil() as usize
    }

    /// Samples after a frame's centre that its measurements read (YIN's window and lags).
    fn frame_after() -> usize {
        YIN_WINDOW + Self::max_lag() - YIN_WINDOW / 2
    }

    /// Band level of frame `k`, dBFS.
    fn level(&mut self, x: &[f64], offset: usize, len: usize, k: usize) -> f64 {
        let centre = k * HOP + HOP / 2;
        let first = centre as isize - (LEVEL_WINDOW / 2) as isize;
        self.buf.fill(Complex::new(0.0, 0.0));
        if let Some((inside, samples)) = signal_slice(x, offset, len, first, LEVEL_WINDOW) {
            for ((b, &s), &w) in self.buf[inside.clone()]
                .iter_mut()
                .zip(samples)
                .zip(&self.window[inside])
            {
                *b = Complex::new(s * w, 0.0);
            }
        }
        self.level_fft
            .process_with_scratch(&mut self.buf, &mut self.scratch);
        let (lo, hi) = self.band;
        let band: f64 = self.buf[lo..=hi].iter().map(Complex::norm_sqr).sum();
        // Parseval over the positive half: mean square of the windowed band signal.
        let mean_square = 2.0 * band / (LEVEL_FFT as f64 * self.energy);
        10.0 * (mean_square + 1e-14).log10()
    }

    /// YIN on frame `k`: (periodicity in [0, 1], pitch in Hz or 0 when not voiced).
    fn yin(&mut self, x: &[f64], offset: usize, len: usize, k: usize) -> (f64, f64) {
        let rate = f64::from(ANALYSIS_RATE);
        let (min_lag, max_lag) = (self.min_lag, self.max_lag);
        let first = (k * HOP + HOP / 2) as isize - (YIN_WINDOW / 2) as isize;
        copy_signal(x, offset, len, first, &mut self.seg);
        // The two energies by prefix sums.
        let mut sum = 0.0;
        for (p, s) in self.prefix[1..].iter_mut().zip(&self.seg) {
            sum += s * s;
            *p = sum;
        }
        let e0 = self.prefix[YIN_WINDOW];
        if e0 <= 1e-12 {
            return (0.0, 0.0);
        }
        // r(τ) = Σ_{j<W} s[j]·s[j+τ], summed over the window's three hops: each hop's products are
        // computed once and kept for the next two frames.
        self.lags.fill(0.0);
        for h in 0..YIN_HOPS {
            let start = first + (h * HOP) as isize;
            let slot = match self.hops.iter().position(|(s, _)| *s == start) {
                Some(slot) => slot,
                None => {
                    // The slot of the hop furthest back.
                    let slot = (0..YIN_HOPS).min_by_key(|&i| self.hops[i].0).expect("hops");
                    copy_signal(x, offset, len, start, &mut self.hop_seg);
                    self.hops[slot].0 = start;
                    lag_products(self.kernel, &self.hop_seg, HOP, &mut self.hops[slot].1);
                    slot
                }
            };
            for (r, p) in self.lags.iter_mut().zip(&self.hops[slot].1) {
                *r += p;
            }
        }
        for (tau, d) in self.diff.iter_mut().enumerate() {
            let r = self.lags[tau];
            let et = self.prefix[tau + YIN_WINDOW] - self.prefix[tau];
            *d = (e0 + et - 2.0 * r).max(0.0);
        }
        // Cumulative mean normalised difference d(τ)·τ / Σ_{1≤j≤τ} d(j), then the first dip
        // under the threshold. The running sums are made for every lag; the quotients only as
        // the search reaches them (all of them only where no dip is under the threshold).
        let running = &mut self.running;
        let mut sum = 0.0;
        for (r, &d) in running.iter_mut().zip(&self.diff).skip(1) {
            sum += d;
            *r = sum;
        }
        let (diff, cmnd) = (&self.diff, &mut self.cmnd);
        let mut quotient = |tau: usize| {
            let r = running[tau];
            let c = if r > 0.0 {
                diff[tau] * tau as f64 / r
            } else {
                1.0
            };
            cmnd[tau] = c;
            c
        };
        let mut best = None;
        let mut tau = min_lag;
        while tau <= max_lag {
            let c = quotient(tau);
            if c < YIN_THRESHOLD {
                // down to the dip's bottom; the quotient after it is made for the interpolation
                let mut at = c;
                while tau < max_lag {
                    let next = quotient(tau + 1);
                    if next < at {
                        (tau, at) = (tau + 1, next);
                    } else {
                        break;
                    }
                }
                best = Some(tau);
                break;
            }
            tau += 1;
        }
        let cmnd = &self.cmnd;
        let tau = best.unwrap_or_else(|| {
            (min_lag..=max_lag)
                .min_by(|&p, &q| cmnd[p].total_cmp(&cmnd[q]))
                .unwrap_or(min_lag)
        });
        let p = (1.0 - cmnd[tau]).clamp(0.0, 1.0);
        let mut f0 = 0.0;
        if p >= VOICED_PERIODICITY {
            // Parabolic interpolation of the dip for a sub-sample period.
            let shift = if tau > min_lag && tau < max_lag {
                let (l, c, r) = (cmnd[tau - 1], cmnd[tau], cmnd[tau + 1]);
                let denom = l - 2.0 * c + r;
                if denom.abs() > 1e-12 {
                    (0.5 * (l - r) / denom).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            } else {
                0.0
            };
            f0 = rate / (tau as f64 + shift);
        }
        (p, f0)
    }
}

/// Frames per piece of work at least: a piece measures its frames one after the other with its own
/// analyser (the FFT plans and buffers of [`FrameAnalyser`]).
const MIN_FRAMES_PER_PIECE: usize = 64;

/// `measure(analyser, k)` for every frame k of `frames`, in order: the frames are cut into one
/// contiguous piece per rayon thread (fewer for few frames), each measured with an analyser of
/// `analysers` (made as needed and kept for the next call). Every frame's measurement depends on
/// the signal alone, so the values are those of one analyser going through all the frames.
fn per_frame<T: Send>(
    analysers: &mut Vec<FrameAnalyser>,
    frames: std::ops::Range<usize>,
    measure: impl Fn(&mut FrameAnalyser, usize) -> T + Sync,
) -> Vec<T> {
    use rayon::prelude::*;
    let n = frames.len();
    let pieces = rayon::current_num_threads()
        .min(n.div_ceil(MIN_FRAMES_PER_PIECE))
        .max(1);
    while analysers.len() < pieces {
        analysers.push(FrameAnalyser::new());
    }
    if pieces == 1 {
        // a few frames (live mode's blocks): here, without a trip through the thread pool
        return frames.map(|k| measure(&mut analysers[0], k)).collect();
    }
    let size = n.div_ceil(pieces);
    let parts: Vec<Vec<T>> = analysers[..pieces]
        .par_iter_mut()
        .enumerate()
        .map(|(p, fa)| {
            let start = (frames.start + p * size).min(frames.end);
            let end = (start + size).min(frames.end);
            (start..end).map(|k| measure(fa, k)).collect()
        })
        .collect();
    parts.into_iter().flatten().collect()
}

/// `out[τ] = Σ_{j < window} x[j]·x[j + τ]` for every τ of `out` (`x` holds `window + out.len() − 1`
/// samples or more), each sum in the order of j, in `kernel`'s build (the same bits in both).
fn lag_products(kernel: Kernel, x: &[f64], window: usize, out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx2 {
        // SAFETY: `Kernel::detect` chose `Avx2` only on a CPU with AVX2.
        return unsafe { lag_products_avx2(x, window, out) };
    }
    let _ = kernel;
    lag_products_body(x, window, out);
}

/// [`lag_products_body`] compiled for AVX2: Rust never fuses or reorders floating-point
/// operations, so only the vector width differs from the portable build.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lag_products_avx2(x: &[f64], window: usize, out: &mut [f64]) {
    lag_products_body(x, window, out);
}

/// The body of [`lag_products`]: a tile of lags at a time, every sample of the window multiplied
/// into the tile's running sums, which the compiler keeps in vector registers.
#[inline(always)]
fn lag_products_body(x: &[f64], window: usize, out: &mut [f64]) {
    const TILE: usize = 24;
    let lags = out.len();
    assert!(
        x.len() + 1 >= window + lags,
        "lag_products: too few samples"
    );
    // Whole tiles whose last lag's samples are all in `x`.
    let full = (lags / TILE).min((x.len() + 1 - window) / TILE);
    for (t, tile) in out[..full * TILE].chunks_exact_mut(TILE).enumerate() {
        let mut acc = [0.0f64; TILE];
        for (j, &v) in x[..window].iter().enumerate() {
            let lagged: &[f64; TILE] = x[j + t * TILE..][..TILE].try_into().expect("a tile");
            for l in 0..TILE {
                acc[l] += v * lagged[l];
            }
        }
        tile.copy_from_slice(&acc);
    }
    for (tau, r) in out.iter_mut().enumerate().skip(full * TILE) {
        let mut sum = 0.0;
        for j in 0..window {
            sum += x[j] * x[j + tau];
        }
        *r = sum;
    }
}

/// The positions j of a `count`-sample window starting at signal sample `first` (negative before
/// the start) whose samples `first + j` lie in the signal's `len` samples.
fn signal_span(first: isize, count: usize, len: usize) -> std::ops::Range<usize> {
    let start = first.clamp(0, len as isize);
    let end = (first + count as isize).clamp(start, len as isize);
    (start - first) as usize..(end - first) as usize
}

/// [`signal_span`] and its samples (None where there are none); `x` holds the signal's samples
/// from `offset` on.
fn signal_slice(
    x: &[f64],
    offset: usize,
    len: usize,
    first: isize,
    count: usize,
) -> Option<(std::ops::Range<usize>, &[f64])> {
    let inside = signal_span(first, count, len);
    (!inside.is_empty()).then(|| {
        let from = (first + inside.start as isize) as usize - offset;
        (inside.clone(), &x[from..from + inside.len()])
    })
}

/// `dst[j]` = signal sample `first + j`, 0 outside the signal's `len` samples; `x` holds the
/// samples from `offset` on.
fn copy_signal(x: &[f64], offset: usize, len: usize, first: isize, dst: &mut [f64]) {
    dst.fill(0.0);
    if let Some((inside, samples)) = signal_slice(x, offset, len, first, dst.len()) {
        dst[inside].copy_from_slice(samples);
    }
}

fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * (i as f64 + 0.5) / n as f64).cos())
        .collect()
}

/// The level under which YIN does not search a frame: 45 dB below the recording's loud frames.
/// `loud95` is the 95th percentile of the levels (`None` without frames).
fn pitch_gate(loud95: Option<f64>) -> f64 {
    (loud95.unwrap_or(ABSOLUTE_GATE_DB) - 45.0).max(ABSOLUTE_GATE_DB)
}

/// [`SpeechAnalysis::analyse`] for a signal that arrives in pieces (a file read a block at a
/// time): [`push`](Self::push) the samples as they come, [`finish`](Self::finish) at the end. It
/// keeps the last few hundred samples of the 8-kHz signal and three numbers per 10-ms frame (in a
/// [`Spill`]: in a temporary file beyond a quarter of an hour), and gives the analysis of the whole signal bit
/// for bit, however it was cut. [`finish_speech`](Self::finish_speech) gives only where the speech
/// is, in passes over those numbers, with the same memory for any length.
pub struct SpeechAnalyser {
    /// Taken at the end of the signal.
    resampler: Option<crate::StreamResampler>,
    /// 8-kHz samples from `offset` on (full scale ±1).
    buf: Vec<f64>,
    offset: usize,
    received: usize,
    /// Level (dBFS), periodicity and pitch (Hz) of each frame measured so far.
    measured: Spill,
    /// The frame analysers of [`per_frame`]'s pieces.
    frames: Vec<FrameAnalyser>,
}

/// Numbers of a frame in [`SpeechAnalyser`]'s spill.
const MEASURED: usize = 3;

impl SpeechAnalyser {
    /// An analyser for mono samples at `sample_rate` on the int16 scale.
    pub fn new(sample_rate: u32) -> Result<SpeechAnalyser> {
        Ok(SpeechAnalyser {
            resampler: Some(crate::StreamResampler::new(sample_rate, ANALYSIS_RATE)?),
            buf: Vec::new(),
            offset: 0,
            received: 0,
            measured: Spill::new(MEASURED),
            frames: Vec::new(),
        })
    }

    /// Keep at most `values` numbers (three a 10-ms frame) in memory, the rest in a temporary
    /// file, instead of [`crate::SPILL_LIMIT_VALUES`]; for a new analyser (the result is the same).
    pub fn spill_after(mut self, values: usize) -> SpeechAnalyser {
        assert_eq!(
            self.measured.rows(),
            0,
            "spill_after before the first samples"
        );
        self.measured = Spill::with_limit(MEASURED, values);
        self
    }

    /// The next samples.
    pub fn push(&mut self, samples: &[f64]) -> Result<()> {
        let x: Vec<f64> = samples.iter().map(|&s| scale(s)).collect();
        let y = self
            .resampler
            .as_mut()
            .expect("the analyser is not finished")
            .push(&x)?;
        self.take(&y, None)
    }

    /// End of the signal: the analysis.
    pub fn finish(mut self) -> Result<SpeechAnalysis> {
        self.end()?;
        let rows = self.measured.to_vec().map_err(scratch)?;
        let level_db: Vec<f64> = rows.iter().step_by(MEASURED).copied().collect();
        let gate = pitch_gate(percentile(&level_db, 0.95));
        let gated = |k: usize, v: f64| if level_db[k] < gate { 0.0 } else { v };
        let periodicity = (0..level_db.len())
            .map(|k| gated(k, rows[MEASURED * k + 1]))
            .collect();
        let f0_hz = (0..level_db.len())
            .map(|k| gated(k, rows[MEASURED * k + 2]))
            .collect();
        drop(rows);
        Ok(SpeechAnalysis::from_frames(level_db, periodicity, f0_hz))
    }

    /// End of the signal: where the speech is — [`SpeechAnalysis::speech_segments`] of the
    /// analysis [`finish`](Self::finish) gives — without the rest of the analysis, and with
    /// memory that does not grow with the length: the percentiles are found and the noise floor
    /// and the segments made in a few passes over the measured frames.
    pub fn finish_speech(mut self) -> Result<SpeechSegments> {
        self.end()?;
        let mut measured = self.measured;
        let n = measured.rows();
        let [loud95, loud97] =
            activity::percentiles_in_passes(n, &[0.95, 0.97], |f| measured.read_rows(|r| f(r[0])))
                .map_err(scratch)?[..]
        else {
            unreachable!("two percentiles")
        };
        let gate = pitch_gate(loud95);
        // Each frame's level, floor and gated periodicity, in a spill of their own: the floor of
        // a frame comes some seconds after its level, so the frames wait for it.
        let mut framed = Spill::with_limit(MEASURED, measured.limit());
        let mut waiting = std::collections::VecDeque::new();
        let mut floor = activity::NoiseFloor::default();
        let mut ready = Vec::new();
        let mut frame_out = |waiting: &mut std::collections::VecDeque<(f64, f64)>,
                             ready: &mut Vec<f64>| {
            for f in ready.drain(..) {
                let (level, p) = waiting.pop_front().expect("a frame for each floor");
                framed.push(&[level, f, p])?;
            }
            Ok::<(), std::io::Error>(())
        };
        measured
            .for_each_row(|r| {
                waiting.push_back((r[0], if r[0] < gate { 0.0 } else { r[1] }));
                floor.push(r[0], &mut |f| ready.push(f));
                frame_out(&mut waiting, &mut ready)
            })
            .map_err(scratch)?;
        floor.finish(&mut |f| ready.push(f));
        frame_out(&mut waiting, &mut ready).map_err(scratch)?;
        drop(measured);
        let floor_typ =
            activity::percentiles_in_passes(n, &[0.5], |f| framed.read_rows(|r| f(r[1])))
                .map_err(scratch)?[0]
                .unwrap_or(ABSOLUTE_GATE_DB);
        let mut runs = activity::SpeechRuns::new(floor_typ, loud97.unwrap_or(ABSOLUTE_GATE_DB));
        framed
            .read_rows(|r| runs.push(r[0], r[1], r[2]))
            .map_err(scratch)?;
        Ok(SpeechSegments {
            segments: runs.finish(),
            frames: n,
        })
    }

    /// The samples the resampler still holds, and the frames they complete.
    fn end(&mut self) -> Result<()> {
        let y = match self.resampler.take() {
            Some(r) => r.finish()?,
            None => Vec::new(),
        };
        let total = self.received + y.len();
        self.take(&y, Some(total))
    }

    /// Append 8-kHz samples and measure every frame they complete (all of them at the end, when
    /// `total` is the signal's length).
    fn take(&mut self, y: &[f64], total: Option<usize>) -> Result<()> {
        self.buf.extend_from_slice(y);
        self.received += y.len();
        let after = FrameAnalyser::frame_after();
        let first = self.measured.rows();
        // Frames whose samples are all in: those with k·HOP + HOP/2 + after ≤ received.
        let end = match total {
            Some(t) => t.div_ceil(HOP),
            None => (self.received + HOP).saturating_sub(HOP / 2 + after) / HOP,
        };
        let len = total.unwrap_or(self.received);
        let (buf, offset) = (&self.buf, self.offset);
        let measured = per_frame(&mut self.frames, first..end.max(first), |fa, k| {
            let level = fa.level(buf, offset, len, k);
            // the pitch gate is known only at the end, but never lies below the absolute gate
            let (p, f0) = if level < ABSOLUTE_GATE_DB {
                (0.0, 0.0)
            } else {
                fa.yin(buf, offset, len, k)
            };
            [level, p, f0]
        });
        self.measured
            .push(measured.as_flattened())
            .map_err(scratch)?;
        // what the next frame reads starts FRAME_BEFORE samples before its centre
        let next_first = (self.measured.rows() * HOP + HOP / 2).saturating_sub(FRAME_BEFORE);
        if next_first > self.offset + 4096 {
            let drop = next_first - self.offset;
            self.buf.drain(..drop);
            self.offset = next_first;
        }
        Ok(())
    }
}

/// An error of the analyser's temporary file.
fn scratch(source: std::io::Error) -> AudioError {
    AudioError::Scratch { source }
}

/// Where a recording is speech: its stretches of speech in 10-ms analysis frames
/// ([`SpeechAnalysis::speech_segments`], [`SpeechAnalyser::finish_speech`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpeechSegments {
    /// Stretches of speech as (first frame, frame after), in time order.
    pub segments: Vec<(usize, usize)>,
    /// Analysis frames of the recording.
    pub frames: usize,
}

impl SpeechSegments {
    /// The speech mask resampled to `fps` frames: for each, whether the analysis frame holding
    /// its middle (clamped to the recording) is speech; all false for an empty recording.
    pub fn speech_at(&self, fps: f64, frames: usize) -> Vec<bool> {
        let mut segments = self.segments.iter().peekable();
        (0..frames)
            .map(|i| {
                if self.frames == 0 {
                    return false;
                }
                let t = (i as f64 + 0.5) / fps;
                let k = ((t * ANALYSIS_FPS).floor().max(0.0) as usize).min(self.frames - 1);
                // the frames k only grow: segments that end before k are done with
                while segments.next_if(|&&(_, b)| b <= k).is_some() {}
                segments.peek().is_some_and(|&&(a, _)| a <= k)
            })
            .collect()
    }
}

/// A sample on the int16 scale at full scale ±1 (non-finite values as silence).
fn scale(s: f64) -> f64 {
    if s.is_finite() { s / 32768.0 } else { 0.0 }
}

/// The noise floor per frame: the 10th percentile of the level (smoothed over 50 ms) within
/// ±[`FLOOR_WINDOW_S`] / 2 of the frame, so that it follows slow changes of the background (a fan
/// switching on, a new room) but not the speech, which has dips between its syllables and words at
/// least that often. Digital silence does not pull it below [`FLOOR_LIMIT_DB`].
fn noise_floor(level_db: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(level_db.len());
    let mut floor = activity::NoiseFloor::default();
    for &level in level_db {
        floor.push(level, &mut |f| out.push(f));
    }
    floor.finish(&mut |f| out.push(f));
    out
}

/// Speech frames: above the floor by the margin, in segments with enough voicing, gaps bridged.
fn speech_frames(level_db: &[f64], floor_db: &[f64], periodicity: &[f64]) -> Vec<bool> {
    let floor_typ = percentile(floor_db, 0.5).unwrap_or(ABSOLUTE_GATE_DB);
    let loud = percentile(level_db, 0.97).unwrap_or(ABSOLUTE_GATE_DB);
    let mut runs = activity::SpeechRuns::new(floor_typ, loud);
    for ((&level, &floor), &p) in level_db.iter().zip(floor_db).zip(periodicity) {
        runs.push(level, floor, p);
    }
    activity::mask_of(&runs.finish(), level_db.len())
}

/// Syllable nuclei: level peaks inside speech with a dip on both sides, and their prominence.
fn syllables(level_db: &[f64], speech: &[bool], f0_hz: &[f64], median_f0: f64) -> Vec<Syllable> {
    let n = level_db.len();
    let smooth = moving_mean(level_db, 3);
    let min_gap = frames_of(MIN_SYLLABLE_GAP_S);
    let mut peaks: Vec<usize> = Vec::new();
    for i in 1..n.saturating_sub(1) {
        if !speech[i] || smooth[i] < smooth[i - 1] || smooth[i] < smooth[i + 1] {
            continue;
        }
        // The dips to the nearest higher ground on each side, within 0.25 s.
        let reach = frames_of(0.25);
        let left = (i.saturating_sub(reach)..i)
            .rev()
            .take_while(|&j| smooth[j] <= smooth[i])
            .map(|j| smooth[j])
            .fold(smooth[i], f64::min);
        let right = (i + 1..(i + reach).min(n))
            .take_while(|&j| smooth[j] <= smooth[i])
            .map(|j| smooth[j])
            .fold(smooth[i], f64::min);
        let edge_left = i < reach || !speech[i.saturating_sub(reach)];
        let edge_right = i + reach >= n || !speech[(i + reach).min(n - 1)];
        let dip_ok = |dip: f64, edge: bool| smooth[i] - dip >= SYLLABLE_DIP_DB || edge;
        if !(dip_ok(left, edge_left) && dip_ok(right, edge_right)) {
            continue;
        }
        match peaks.last_mut() {
            Some(last) if i - *last < min_gap => {
                if smooth[i] > smooth[*last] {
                    *last = i;
                }
            }
            _ => peaks.push(i),
        }
    }
    let semitones = |hz: f64| {
        if hz > 0.0 && median_f0 > 0.0 {
            12.0 * (hz / median_f0).log2()
        } else {
            0.0
        }
    };
    let mut out: Vec<Syllable> = Vec::with_capacity(peaks.len());
    for (k, &p) in peaks.iter().enumerate() {
        // Boundaries: the lowest point between neighbouring peaks, or the edge of the speech.
        let lo_limit = if k > 0 { peaks[k - 1] } else { 0 };
        let hi_limit = peaks.get(k + 1).copied().unwrap_or(n);
        let mut start = p;
        while start > lo_limit && speech[start - 1] {
            start -= 1;
        }
        if k > 0 {
            start = (start..p)
                .min_by(|&a, &b| smooth[a].total_cmp(&smooth[b]))
                .unwrap_or(p);
        }
        let mut end = p + 1;
        while end < hi_limit && speech[end] {
            end += 1;
        }
        if k + 1 < peaks.len() {
            end = (p + 1..end.max(p + 2))
                .min_by(|&a, &b| smooth[a].total_cmp(&smooth[b]))
                .unwrap_or(p + 1);
        }
        let voiced: Vec<f64> = (start..end)
            .filter(|&i| f0_hz[i] > 0.0)
            .map(|i| f0_hz[i])
            .collect();
        let f0 = percentile(&voiced, 0.5).unwrap_or(0.0);
        let pitch_move_st = match (voiced.first(), voiced.last()) {
            (Some(&a), Some(&b)) if voiced.len() >= 3 => 12.0 * (b / a).log2(),
            _ => 0.0,
        };
        out.push(Syllable {
            peak: p,
            start,
            end,
            level_db: smooth[p],
            f0_hz: f0,
            pitch_move_st,
            prominence: 0.0,
        });
    }
    // Prominence against the syllables within ±0.6 s: loudness weighs most, then pitch height and
    // movement (accents are high or moving pitch), then length.
    let span = frames_of(PROMINENCE_SPAN_S);
    let features: Vec<[f64; 4]> = out
        .iter()
        .map(|s| {
            [
                s.level_db,
                semitones(s.f0_hz),
                s.pitch_move_st.abs(),
                (s.end - s.start) as f64,
            ]
        })
        .collect();
    let weights = [0.5, 0.25, 0.1, 0.15];
    for k in 0..out.len() {
        let near: Vec<usize> = (0..out.len())
            .filter(|&m| out[m].peak.abs_diff(out[k].peak) <= span)
            .collect();
        let mut score = 0.0;
        for (f, w) in weights.iter().enumerate() {
            // Unvoiced syllables carry no pitch evidence: they neither raise nor lower the score.
            if (f == 1 || f == 2) && out[k].f0_hz == 0.0 {
                continue;
            }
            let values: Vec<f64> = near
                .iter()
                .filter(|&&m| !((f == 1 || f == 2) && out[m].f0_hz == 0.0))
                .map(|&m| features[m][f])
                .collect();
            let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
            let var =
                values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len().max(1) as f64;
            // A floor on the spread keeps a few near-equal syllables from getting huge z-scores.
            let floor = [2.0, 1.5, 1.0, 3.0][f];
            score += w * (features[k][f] - mean) / var.sqrt().max(floor);
        }
        out[k].prominence = score;
    }
    out
}

/// Runs of `true` as (first, after).
fn runs(mask: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &m) in mask.iter().enumerate() {
        match (m, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, mask.len()));
    }
    out
}

fn frames_of(seconds: f64) -> usize {
    (seconds * ANALYSIS_FPS).round().max(1.0) as usize
}

/// Centred moving mean over `width` frames (shorter at the edges).
fn moving_mean(x: &[f64], width: usize) -> Vec<f64> {
    let n = x.len();
    let half = width / 2;
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for v in x {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + v);
    }
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
            (prefix[b] - prefix[a]) / (b - a) as f64
        })
        .collect()
}

/// Linear-interpolation percentile `q` in [0, 1] (numpy's default), `None` for no values.
fn percentile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos.fract());
    // The i-th and (i+1)-th values in sorted order, without sorting: values that compare equal
    // under `total_cmp` have the same bits, so these are the sorted vector's v[i] and v[i + 1].
    let (_, &mut at, above) = v.select_nth_unstable_by(i, f64::total_cmp);
    Some(match above.iter().min_by(|a, b| a.total_cmp(b)) {
        Some(&next) => at + frac * (next - at),
        None => at,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(hz: f64, seconds: f64, amp: f64, rate: u32) -> Vec<f64> {
        (0..(seconds * f64::from(rate)) as usize)
            .map(|i| amp * (std::f64::consts::TAU * hz * i as f64 / f64::from(rate)).sin())
            .collect()
    }

    #[test]
    fn lag_products_are_the_sums_in_order_in_every_build() {
        let x: Vec<f64> = (0..YIN_WINDOW + 200)
            .map(|i| ((i * 7919) % 2001) as f64 / 1000.0 - 1.0)
            .collect();
        // Lags in whole tiles and a tail; the fewest samples the lags need, and more.
        for (lags, len) in [
            (147, YIN_WINDOW + 146),
            (147, x.len()),
            (24, YIN_WINDOW + 23),
            (5, 300),
        ] {
            let x = &x[..len];
            let want: Vec<f64> = (0..lags)
                .map(|tau| (0..YIN_WINDOW).fold(0.0, |s, j| s + x[j] * x[j + tau]))
                .collect();
            for kernel in [Kernel::Portable, Kernel::detect()] {
                let mut got = vec![f64::NAN; lags];
                lag_products(kernel, x, YIN_WINDOW, &mut got);
                let same = got
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{kernel:?}, {lags} lags of {len} samples");
            }
        }
    }

    /// YIN's window summed over its three hops, each hop's products kept for the next frames:
    /// the same values for frames in order, out of order, or each with a fresh analyser; and
    /// within rounding of r(τ) summed over the whole window in one go.
    #[test]
    fn yin_hops_are_shared_without_changing_a_frame() {
        let mut x = tone(170.0, 0.5, 0.3, 8000);
        for (i, v) in x.iter_mut().enumerate() {
            *v += 0.05 * ((i * 7919 % 2001) as f64 / 1000.0 - 1.0);
        }
        let len = x.len();
        let frames: Vec<usize> = (0..len / HOP).collect();
        let mut one = FrameAnalyser::new();
        let in_order: Vec<(f64, f64)> = frames.iter().map(|&k| one.yin(&x, 0, len, k)).collect();
        let mut back = FrameAnalyser::new();
        let mut reverse: Vec<(f64, f64)> = frames
            .iter()
            .rev()
            .map(|&k| back.yin(&x, 0, len, k))
            .collect();
        reverse.reverse();
        let fresh: Vec<(f64, f64)> = frames
            .iter()
            .map(|&k| FrameAnalyser::new().yin(&x, 0, len, k))
            .collect();
        let bits = |v: &[(f64, f64)]| -> Vec<(u64, u64)> {
            v.iter().map(|(a, b)| (a.to_bits(), b.to_bits())).collect()
        };
        assert_eq!(bits(&in_order), bits(&fresh));
        assert_eq!(bits(&reverse), bits(&fresh));
        // Against r(τ) of the whole window at once (the frame in the middle, voiced).
        let k = frames.len() / 2;
        let mut whole = FrameAnalyser::new();
        let _ = whole.yin(&x, 0, len, k);
        let first = k * HOP + HOP / 2 - YIN_WINDOW / 2;
        let seg = &x[first..first + YIN_WINDOW + whole.max_lag];
        let mut direct = vec![0.0; whole.max_lag + 1];
        lag_products(Kernel::Portable, seg, YIN_WINDOW, &mut direct);
        for (tau, (a, b)) in whole.lags.iter().zip(&direct).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12 * direct[0],
                "τ {tau}: {a} against {b}"
            );
        }
        assert!(in_order[k].0 > 0.9 && (in_order[k].1 - 170.0).abs() < 2.0);
    }

    #[test]
    fn a_full_scale_sine_reads_minus_3_db_and_its_pitch_is_found() {
        let x = tone(200.0, 1.0, 32767.0, 16_000);
        let a = SpeechAnalysis::analyse(&x, 16_000).unwrap();
        let mid = a.len() / 2;
        assert!((a.level_db[mid] + 3.0).abs() < 0.2, "{}", a.level_db[mid]);
        assert!((a.f0_hz[mid] - 200.0).abs() < 1.0, "{}", a.f0_hz[mid]);
        assert!(a.periodicity[mid] > 0.95);
    }

    #[test]
    fn steady_noise_or_a_steady_tone_alone_hold_no_speech() {
        let mut seed = 1u64;
        let noise: Vec<f64> = (0..32_000)
            .map(|_| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 4000.0
            })
            .collect();
        let a = SpeechAnalysis::analyse(&noise, 16_000).unwrap();
        assert!(a.speech.iter().all(|&s| !s));
        let a = SpeechAnalysis::analyse(&tone(220.0, 2.0, 5000.0, 16_000), 16_000).unwrap();
        assert!(a.speech.iter().all(|&s| !s));
    }

    #[test]
    fn runs_are_the_stretches_of_true() {
        let m = [
            true, false, false, true, false, false, false, false, true, true,
        ];
        assert_eq!(runs(&m), [(0, 1), (3, 4), (8, 10)]);
        assert_eq!(activity::mask_of(&runs(&m), m.len()), m);
    }

    #[test]
    fn percentiles_interpolate_as_numpy() {
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.5), Some(2.5));
        assert_eq!(percentile(&[5.0], 0.9), Some(5.0));
        assert_eq!(percentile(&[], 0.5), None);
    }

    #[test]
    fn percentiles_equal_those_of_the_sorted_values() {
        // numpy's linear interpolation between the sorted values, as a reference
        let sorted_percentile = |values: &[f64], q: f64| {
            let mut v = values.to_vec();
            v.sort_by(f64::total_cmp);
            let pos = q * (v.len() - 1) as f64;
            let (i, frac) = (pos.floor() as usize, pos.fract());
            if i + 1 < v.len() {
                v[i] + frac * (v[i + 1] - v[i])
            } else {
                v[i]
            }
        };
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        for len in [1usize, 2, 3, 10, 101, 1000] {
            // levels with many repeats (digital silence) and some -0.0
            let values: Vec<f64> = (0..len)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    match state >> 61 {
                        0 => -95.0,
                        1 => -0.0,
                        _ => -60.0 + (state >> 11) as f64 / (1u64 << 53) as f64 * 50.0,
                    }
                })
                .collect();
            for q in [0.0, 0.1, 0.5, 0.95, 1.0] {
                let got = percentile(&values, q).expect("values");
                let want = sorted_percentile(&values, q);
                assert_eq!(got.to_bits(), want.to_bits(), "{len} values, q {q}");
            }
        }
    }
}
