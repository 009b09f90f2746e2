//! MFCC with python_speech_features 0.6 semantics and FineMotion's arguments (spec §1.3), and the
//! 100 → 20 fps averaging (spec §1.4).

use std::f64::consts::PI;
use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::error::{AudioError, Result};
use crate::stream::{Group, Window};
use crate::{MAX_SAMPLE_RATE, MIN_SAMPLE_RATE};

/// Coefficients per frame (`numcep = nfilt = 26`).
pub const NUM_COEFFS: usize = 26;
/// FFT length (`nfft = 1024`).
pub const NFFT: usize = 1024;
/// 100-fps MFCC frames averaged into one 20-fps feature frame.
pub const FRAMES_PER_FEATURE: usize = 5;
/// Feature frames per second after averaging.
pub const FEATURE_FPS: u32 = 20;
/// 20-fps frames per block of [`MfccExtractor::features_20fps`] on a thread (30 s of audio).
pub const PARALLEL_BLOCK_FEATURES: usize = 600;
/// 20-fps frames per block of [`MfccExtractor::features_20fps_streamed`] (5 s of audio): a wave
/// of these, one per thread, starts as soon as its samples are read, so the MFCC runs while the
/// file is still being read, and the samples held stay small.
pub const STREAM_BLOCK_FEATURES: usize = 100;

const NUM_BINS: usize = NFFT / 2 + 1;
/// The real 1024-point FFT runs as a complex FFT of this length (even/odd samples packed as
/// re/im), followed by the standard split into the real signal's spectrum.
const HALF: usize = NFFT / 2;
/// Bins `1..QUARTER` pair with bins `HALF - k` in that split; bin `QUARTER` pairs with itself.
const QUARTER: usize = NFFT / 4;
const CEPLIFTER: f64 = 22.0;
/// Pre-emphasis coefficient (`preemph=0.97`).
const PREEMPH: f64 = 0.97;
/// `numpy.finfo(float).eps`, substituted for exact zeros before the log.
const EPS: f64 = f64::EPSILON;

/// A matrix of feature frames, `frames × NUM_COEFFS`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    /// Number of frames (rows).
    pub frames: usize,
    /// `frames * NUM_COEFFS` values, frame after frame.
    pub data: Vec<f64>,
}

impl Features {
    /// The coefficients of frame `i`.
    pub fn frame(&self, i: usize) -> &[f64] {
        &self.data[i * NUM_COEFFS..(i + 1) * NUM_COEFFS]
    }

    /// Iterate over the frames.
    pub fn iter(&self) -> impl Iterator<Item = &[f64]> {
        self.data.chunks_exact(NUM_COEFFS)
    }

    /// Per-frame loudness: coefficient 0, which is ln(frame energy) (averaged over the 5 source
    /// frames for 20-fps features); digital silence gives ln(eps) ≈ -36.04.
    pub fn log_energy(&self) -> Vec<f64> {
        self.iter().map(|f| f[0]).collect()
    }
}

/// MFCC extractor for one sample rate: the FFT plan, mel filterbank and DCT are computed once here.
#[derive(Clone)]
pub struct MfccExtractor {
    sample_rate: u32,
    frame_len: usize,
    frame_step: usize,
    /// Samples of a frame that reach the FFT: `numpy.fft.rfft(frame, 1024)` crops frames longer
    /// than 1024 samples (above 51.2 kHz), so only their first 1024 samples count.
    used_len: usize,
    /// Complex FFT of length `HALF` (rustfft; AVX where the CPU has it). The real FFT is done as
    /// realfft does it (pack, complex FFT, split), but the split is fused with the power spectrum
    /// and vectorised here: realfft's scalar split loop cost as much as half the FFT itself.
    fft: Arc<dyn Fft<f64>>,
    /// The split's twiddles `cos(2πk/NFFT)` and `sin(2πk/NFFT)` for k in `1..QUARTER`.
    twiddles: Box<Twiddles>,
    /// Which build of the kernel runs (see [`Kernel`]).
    kernel: Kernel,
    /// Per filter: first FFT bin and range into `weights` (the non-zero run of the triangle,
    /// zero-padded to whole chunks of 4 so that every dot product runs on full vectors).
    filters: [(usize, usize, usize); NUM_COEFFS],
    weights: Vec<[f64; 4]>,
    /// Orthonormal DCT-II with the lifter folded in, stored input-major: `dct[n][k]`.
    dct: [[f64; NUM_COEFFS]; NUM_COEFFS],
}

impl std::fmt::Debug for MfccExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MfccExtractor")
            .field("sample_rate", &self.sample_rate)
            .field("frame_len", &self.frame_len)
            .field("frame_step", &self.frame_step)
            .finish_non_exhaustive()
    }
}

/// Per frame: the 26 filterbank energies, then the frame energy (`numpy.sum(pspec, 1)`).
pub(crate) type Energies = [f64; NUM_COEFFS + 1];

/// Per-call working memory, so that no frame allocates.
pub(crate) struct Scratch {
    /// The pre-emphasised, zero-padded frame, sample pairs packed as complex values.
    packed: Vec<Complex<f64>>,
    spectrum: Vec<Complex<f64>>,
    fft: Vec<Complex<f64>>,
    /// The power spectrum, then zeros, which the padded filter runs read (times a zero weight).
    power: Box<[f64; NUM_BINS + 3]>,
}

/// See [`MfccExtractor::twiddles`].
#[derive(Clone)]
struct Twiddles {
    cos: [f64; QUARTER - 1],
    sin: [f64; QUARTER - 1],
}

impl MfccExtractor {
    /// Build the extractor for `sample_rate` Hz (8 000 to 192 000).
    pub fn new(sample_rate: u32) -> Result<Self> {
        if !(MIN_SAMPLE_RATE..=MAX_SAMPLE_RATE).contains(&sample_rate) {
            return Err(AudioError::SampleRate { rate: sample_rate });
        }
        let sr = f64::from(sample_rate);
        let frame_len = round_half_up(0.02 * sr);
        let frame_step = round_half_up(0.01 * sr);
        let (runs, run_weights) = mel_filterbank(sr);
        let mut filters = [(0, 0, 0); NUM_COEFFS];
        let mut weights = Vec::new();
        for (filter, &(bin, from, to)) in filters.iter_mut().zip(&runs) {
            let start = weights.len();
            let (chunks, rest) = run_weights[from..to].as_chunks::<4>();
            weights.extend_from_slice(chunks);
            if !rest.is_empty() {
                let mut last = [0.0; 4];
                last[..rest.len()].copy_from_slice(rest);
                weights.push(last);
            }
            *filter = (bin, start, weights.len());
        }
        let mut dct = [[0.0; NUM_COEFFS]; NUM_COEFFS];
        let n = NUM_COEFFS as f64;
        for (k, _) in dct[0].into_iter().enumerate() {
            let norm = if k == 0 {
                (1.0 / n).sqrt()
            } else {
                (2.0 / n).sqrt()
            };
            let lift = 1.0 + (CEPLIFTER / 2.0) * (PI * k as f64 / CEPLIFTER).sin();
            for (i, row) in dct.iter_mut().enumerate() {
                row[k] = norm * (PI * k as f64 * (2 * i + 1) as f64 / (2.0 * n)).cos() * lift;
            }
        }
        Ok(MfccExtractor {
            sample_rate,
            frame_len,
            frame_step,
            used_len: frame_len.min(NFFT),
            fft: FftPlanner::<f64>::new().plan_fft_forward(HALF),
            twiddles: Box::new(Twiddles {
                cos: std::array::from_fn(|i| (2.0 * PI * (i + 1) as f64 / NFFT as f64).cos()),
                sin: std::array::from_fn(|i| (2.0 * PI * (i + 1) as f64 / NFFT as f64).sin()),
            }),
            kernel: Kernel::detect(),
            filters,
            weights,
            dct,
        })
    }

    /// The sample rate this extractor was built for.
    pub fn sample_rate(&self) -> u32 {
        self.sample_rate
    }

    /// Window length in samples: round-half-up(0.02·rate).
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    /// Hop in samples: round-half-up(0.01·rate).
    pub fn frame_step(&self) -> usize {
        self.frame_step
    }

    /// Number of 100-fps frames python_speech_features makes from `len` samples (0 for none).
    pub fn num_frames(&self, len: usize) -> usize {
        match len {
            0 => 0,
            n if n <= self.frame_len => 1,
            n => 1 + (n - self.frame_len).div_ceil(self.frame_step),
        }
    }

    /// Number of 20-fps feature frames from `len` samples: the 100-fps tail that does not fill a
    /// group of 5 is dropped, so audio shorter than 5 frames (about 60 ms) gives none.
    pub fn num_features(&self, len: usize) -> usize {
        self.num_frames(len) / FRAMES_PER_FEATURE
    }

    /// The 100-fps MFCC matrix (`python_speech_features.mfcc` with FineMotion's arguments).
    pub fn mfcc_100fps(&self, samples: &[f64]) -> Features {
        let frames = self.num_frames(samples.len());
        let mut data = Vec::with_capacity(frames * NUM_COEFFS);
        let window = Window::whole(samples);
        window.frames(self, 0, frames, &mut self.scratch(), &mut |frame| {
            data.extend_from_slice(frame)
        });
        Features {
            frames: data.len() / NUM_COEFFS,
            data,
        }
    }

    /// The 20-fps features the models take: means of non-overlapping groups of 5 MFCC frames.
    ///
    /// Blocks of [`PARALLEL_BLOCK_FEATURES`] feature frames run on the threads of rayon's pool
    /// (unless called from one of its workers, as batch mode's files are, where one file keeps
    /// one thread); every frame is computed from the same samples by the same code whichever
    /// block it falls in, so the result does not depend on the threads.
    pub fn features_20fps(&self, samples: &[f64]) -> Features {
        let features = self.num_features(samples.len());
        let blocks = features.div_ceil(PARALLEL_BLOCK_FEATURES);
        let parallel = blocks > 1 && rayon::current_thread_index().is_none();
        // The whole signal is one window, framed without a copy; the streaming extractor runs the
        // same per-frame code and grouping, so its frames are bit-identical to these.
        let window = Window::whole(samples);
        let block = |b: usize| {
            let first = b * PARALLEL_BLOCK_FEATURES;
            self.block_features(
                &window,
                first,
                (first + PARALLEL_BLOCK_FEATURES).min(features),
            )
        };
        let data: Vec<f64> = if parallel {
            use rayon::prelude::*;
            let parts: Vec<Vec<f64>> = (0..blocks).into_par_iter().map(block).collect();
            parts.concat()
        } else {
            (0..blocks).flat_map(block).collect()
        };
        Features {
            frames: data.len() / NUM_COEFFS,
            data,
        }
    }

    /// [`MfccExtractor::features_20fps`] of a [`crate::SampleSource`] (a [`crate::WavStream`],
    /// possibly [`crate::Resampled`]), read a block at a time: the
    /// blocks of [`STREAM_BLOCK_FEATURES`] frames run on rayon's threads as soon as their samples
    /// are in (outside rayon workers), and only the samples of the blocks in flight are held. The
    /// features equal those of the whole signal bit for bit (tested). Returns them with the number
    /// of samples read.
    pub fn features_20fps_streamed(
        &self,
        stream: &mut (impl crate::SampleSource + Send),
    ) -> Result<(Features, usize)> {
        let mut data = Vec::with_capacity(
            self.num_features(usize::try_from(stream.available_frames()).unwrap_or(0)) * NUM_COEFFS,
        );
        let (frames, read) = self.features_20fps_streamed_into(stream, |block| {
            data.extend_from_slice(block);
            Ok::<(), AudioError>(())
        })?;
        Ok((Features { frames, data }, read))
    }

    /// [`MfccExtractor::features_20fps_streamed`] handing the features to `emit` in blocks of
    /// whole frames, in order, as they are made, instead of holding them: returns the number of
    /// frames and of samples read. An error of `emit` stops the reading.
    pub fn features_20fps_streamed_into<E: From<AudioError>>(
        &self,
        stream: &mut (impl crate::SampleSource + Send),
        mut emit: impl FnMut(&[f64]) -> std::result::Result<(), E>,
    ) -> std::result::Result<(usize, usize), E> {
        let declared = usize::try_from(stream.declared_frames()).unwrap_or(usize::MAX);
        // The file is read and mixed on a thread of its own while the MFCC of the blocks read
        // before runs: blocks of 64 Ki samples, at most 8 (4 MB) waiting.
        std::thread::scope(|scope| {
            let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Vec<f64>>>(8);
            scope.spawn(move || {
                loop {
                    let block = stream.next_block(1 << 16);
                    let end = !matches!(&block, Ok(b) if !b.is_empty());
                    if tx.send(block).is_err() || end {
                        break;
                    }
                }
            });
            let mut next = move || rx.recv().unwrap_or_else(|_| Ok(Vec::new()));
            self.features_from_blocks(declared, &mut next, &mut emit)
        })
    }

    /// [`MfccExtractor::features_20fps_streamed_into`] of the blocks `next` gives (empty at the
    /// end).
    fn features_from_blocks<E: From<AudioError>>(
        &self,
        declared: usize,
        next: &mut impl FnMut() -> Result<Vec<f64>>,
        emit: &mut impl FnMut(&[f64]) -> std::result::Result<(), E>,
    ) -> std::result::Result<(usize, usize), E> {
        let features = self.num_features(declared);
        const BLOCK: usize = STREAM_BLOCK_FEATURES;
        let blocks = features.div_ceil(BLOCK);
        let wave = if rayon::current_thread_index().is_none() {
            rayon::current_num_threads().max(1)
        } else {
            1
        };
        let step = self.frame_step;
        let mut buf: Vec<f64> = Vec::new();
        let mut buf_start = 0usize;
        let mut read = 0usize;
        let mut frames = 0usize;
        let mut b = 0;
        while b < blocks {
            let wave_end = (b + wave).min(blocks);
            // Samples the last frame of the wave reads (capped by what the file declares).
            let last_frame = (wave_end * BLOCK).min(features) * FRAMES_PER_FEATURE;
            let need = ((last_frame.max(1) - 1) * step + self.used_len).min(declared);
            while read < need {
                let block = next()?;
                if block.is_empty() {
                    break;
                }
                read += block.len();
                buf.extend_from_slice(&block);
            }
            let window = Window {
                data: &buf,
                data_start: buf_start,
                total: declared.min(read),
            };
            let one =
                |k: usize| self.block_features(&window, k * BLOCK, ((k + 1) * BLOCK).min(features));
            let mut out = |p: Vec<f64>| {
                frames += p.len() / NUM_COEFFS;
                if p.is_empty() { Ok(()) } else { emit(&p) }
            };
            if wave > 1 {
                use rayon::prelude::*;
                let parts: Vec<Vec<f64>> = (b..wave_end).into_par_iter().map(one).collect();
                for p in parts {
                    out(p)?;
                }
            } else {
                for k in b..wave_end {
                    out(one(k))?;
                }
            }
            b = wave_end;
            // Keep only the samples the next wave reads (from the sample before its first frame).
            let next_first = (b * BLOCK * FRAMES_PER_FEATURE * step).saturating_sub(1);
            if next_first > buf_start {
                let drop = (next_first - buf_start).min(buf.len());
                buf.drain(..drop);
                buf_start += drop;
            }
        }
        // Read to the end, so that a short data chunk is reported as the whole-file reader does.
        loop {
            let block = next()?;
            if block.is_empty() {
                break;
            }
            read += block.len();
        }
        Ok((frames, read))
    }

    /// The 20-fps frames `first..end` of `window`.
    fn block_features(&self, window: &Window<'_>, first: usize, end: usize) -> Vec<f64> {
        let mut out = Vec::with_capacity((end - first) * NUM_COEFFS);
        let mut group = Group::default();
        let mut emit = |frame: &[f64; NUM_COEFFS]| out.extend_from_slice(frame);
        window.frames(
            self,
            first * FRAMES_PER_FEATURE,
            end * FRAMES_PER_FEATURE,
            &mut self.scratch(),
            &mut |frame| group.add(frame, &mut emit),
        );
        out
    }

    pub(crate) fn scratch(&self) -> Scratch {
        Scratch {
            packed: vec![Complex::default(); HALF],
            spectrum: vec![Complex::default(); HALF],
            fft: vec![Complex::default(); self.fft.get_outofplace_scratch_len()],
            power: Box::new([0.0; NUM_BINS + 3]),
        }
    }

    /// Samples of a frame that reach the FFT (see `used_len`).
    pub(crate) fn used_len(&self) -> usize {
        self.used_len
    }

    /// Filterbank and frame energies of one frame from its raw samples (the portable kernel),
    /// pre-emphasised here straight into the FFT input (y[0] = x[0], y[n] = x[n] − 0.97·x[n−1],
    /// the same value for every frame that contains it). `raw` is the sample before the frame
    /// followed by at most `used_len` frame samples, fewer at the end of the signal (the rest is
    /// the zero padding, added after the pre-emphasis as in sigproc.framesig); for the frame at
    /// the signal start (`at_signal_start`) there is no sample before it. `ahead` are samples the
    /// next frame will read, fetched into the cache meanwhile.
    pub(crate) fn frame(
        &self,
        raw: &[f64],
        ahead: &[f64],
        at_signal_start: bool,
        scratch: &mut Scratch,
    ) -> Energies {
        #[cfg(target_arch = "x86_64")]
        if self.kernel == Kernel::Avx2 {
            // SAFETY: `Kernel::detect` chose `Avx2` only on a CPU with AVX2.
            return unsafe { self.frame_avx2(raw, ahead, at_signal_start, scratch) };
        }
        self.frame_kernel(raw, ahead, at_signal_start, scratch)
    }

    /// [`Self::frame_kernel`] compiled for AVX2. Rust never fuses or reorders floating-point
    /// operations, so both builds give bit-identical results; only the vector width differs.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn frame_avx2(
        &self,
        raw: &[f64],
        ahead: &[f64],
        at_signal_start: bool,
        scratch: &mut Scratch,
    ) -> Energies {
        self.frame_kernel(raw, ahead, at_signal_start, scratch)
    }

    /// The body of [`Self::frame`]: pre-emphasis into the packed FFT input, FFT, power
    /// spectrum, filterbank and energy; the prefetch of `ahead` is spread over it in four parts.
    #[inline(always)]
    fn frame_kernel(
        &self,
        raw: &[f64],
        ahead: &[f64],
        at_signal_start: bool,
        scratch: &mut Scratch,
    ) -> Energies {
        prefetch_part(ahead, 0);
        pack_pre_emphasised(raw, at_signal_start, &mut scratch.packed);
        prefetch_part(ahead, 1);
        self.fft.process_outofplace_with_scratch(
            &mut scratch.packed,
            &mut scratch.spectrum,
            &mut scratch.fft,
        );
        prefetch_part(ahead, 2);
        let power = &mut *scratch.power;
        // The FFT input is dead now: its memory holds the rearranged spectrum.
        power_spectrum(
            &scratch.spectrum,
            &self.twiddles,
            as_f64(&mut scratch.packed),
            power,
        );
        prefetch_part(ahead, 3);
        let mut energies = [0.0; NUM_COEFFS + 1];
        for (e, &(bin, from, to)) in energies.iter_mut().zip(&self.filters) {
            let a = dot_lanes(&self.weights[from..to], &power[bin..]);
            // Lanes 0+2 and 1+3 first: the halves of a vector register.
            *e = (a[0] + a[2]) + (a[1] + a[3]);
        }
        energies[NUM_COEFFS] = sum(&power[..NUM_BINS]);
        energies
    }

    /// The MFCC of a frame from its energies: logs (exact zeros become eps), DCT with the lifter,
    /// and c0 replaced by the log frame energy.
    /// Rust never fuses or reorders floating-point operations, so every build of this (portable
    /// and inside the AVX kernels) gives the same bits; only the vector width differs.
    pub(crate) fn cepstrum(&self, energies: &Energies, out: &mut [f64; NUM_COEFFS]) {
        self.cepstrum_kernel(energies, out);
    }

    #[inline(always)]
    fn cepstrum_kernel(&self, energies: &Energies, out: &mut [f64; NUM_COEFFS]) {
        let mut logs = [1.0; LOGS];
        for (l, &e) in logs.iter_mut().zip(energies) {
            *l = nonzero(e);
        }
        let logs = ln_all(&logs);
        let mut c = [0.0; NUM_COEFFS];
        for (row, &x) in self.dct.iter().zip(&logs) {
            for (ck, &m) in c.iter_mut().zip(row) {
                *ck += m * x;
            }
        }
        // appendEnergy: c0 is replaced by the log of the frame energy.
        c[0] = logs[NUM_COEFFS];
        *out = c;
    }
}

/// The 20-fps features of a WAV file ([`file_features`]) and what the file was.
#[derive(Debug)]
pub struct FileFeatures {
    /// The features ([`MfccExtractor::features_20fps`] of the mono mix), [`NUM_COEFFS`] values a
    /// row, held in memory or, for a long recording, in a temporary file.
    pub features: crate::Spill,
    /// Seconds of audio read.
    pub duration_s: f64,
    /// Samples per second.
    pub sample_rate: u32,
    /// Channel count of the file before mixing.
    pub channels: u16,
    /// Sample encoding of the file.
    pub encoding: crate::Encoding,
}

/// The 20-fps features of the WAV at `path`, mixed to mono with `mix`. A file that
/// [`crate::WavStream`] streams (packed PCM or float, every [`crate::Encoding`]) is read a block
/// at a time ([`MfccExtractor::features_20fps_streamed_into`]: the features of the whole signal
/// bit for bit, without holding it) and its features go to a [`crate::Spill`], so that memory
/// does not grow with the length; any other is read whole.
pub fn file_features(path: &std::path::Path, mix: crate::StereoMix) -> Result<FileFeatures> {
    let extractor = |rate: u32| {
        MfccExtractor::new(rate).map_err(|_| AudioError::UnsupportedSampleRate {
            path: path.to_path_buf(),
            rate,
        })
    };
    let spilled = |source| AudioError::Spill {
        path: path.to_path_buf(),
        source,
    };
    let mut features = crate::Spill::new(NUM_COEFFS);
    if let Some(mut stream) = crate::WavStream::open(path, mix)? {
        let rate = stream.sample_rate;
        let (_, samples) = extractor(rate)?
            .features_20fps_streamed_into(&mut stream, |b| features.push(b).map_err(spilled))?;
        return Ok(FileFeatures {
            features,
            duration_s: samples as f64 / f64::from(rate),
            sample_rate: rate,
            channels: stream.channels,
            encoding: stream.encoding,
        });
    }
    let wav = crate::Wav::read_with(path, mix)?;
    features
        .push(
            &extractor(wav.sample_rate)?
                .features_20fps(&wav.samples)
                .data,
        )
        .map_err(spilled)?;
    Ok(FileFeatures {
        features,
        duration_s: wav.duration_seconds(),
        sample_rate: wav.sample_rate,
        channels: wav.channels,
        encoding: wav.encoding,
    })
}

/// Which build of the per-frame arithmetic runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// rustfft and the portable loops compiled for AVX2 (the same bits as `Portable`).
    Avx2,
    /// rustfft and portable loops.
    Portable,
}

impl Kernel {
    /// The AVX2 build wherever the shared instruction-set choice ([`isa::Isa::detect`], which
    /// reads `GESTUREGEN_ISA`) is not `portable`; every non-portable choice includes AVX2.
    pub(crate) fn detect() -> Kernel {
        match isa::Isa::detect() {
            isa::Isa::Portable => Kernel::Portable,
            isa::Isa::Avx2Fma | isa::Isa::Avx512 => Kernel::Avx2,
        }
    }
}

/// Pre-emphasise a frame into `packed` (sample `2m` as the real part of `packed[m]`, `2m + 1` as
/// the imaginary part), zero-padded to `NFFT` samples. `raw` holds the sample before the frame
/// and then the frame, unless `at_signal_start`, where the first sample stays as it is.
#[inline(always)]
fn pack_pre_emphasised(raw: &[f64], at_signal_start: bool, packed: &mut [Complex<f64>]) {
    let y = as_f64(packed);
    let len = if at_signal_start {
        y[0] = raw[0];
        pre_emphasis(&raw[1..], raw, &mut y[1..raw.len()]);
        raw.len()
    } else {
        pre_emphasis(&raw[1..], raw, &mut y[..raw.len() - 1]);
        raw.len() - 1
    };
    y[len..].fill(0.0);
}

/// `out[j] = cur[j] − 0.97·prev[j]` for every j of `out`.
#[inline(always)]
fn pre_emphasis(cur: &[f64], prev: &[f64], out: &mut [f64]) {
    let (cur, prev) = (&cur[..out.len()], &prev[..out.len()]);
    for ((o, &x), &p) in out.iter_mut().zip(cur).zip(prev) {
        *o = x - PREEMPH * p;
    }
}

/// The values of `z` as re, im, re, im, ...
#[inline(always)]
fn as_f64(z: &mut [Complex<f64>]) -> &mut [f64] {
    // `Complex<f64>` is `#[repr(C)]` (re, im) and `Pod` (num-complex's bytemuck feature)
    bytemuck::cast_slice_mut(z)
}

/// `|rfft(y, NFFT)|² / NFFT` from `z`, the complex FFT of the packed `y`. With
/// `E = z[k] + conj z[HALF−k]` and `O = −i·(z[k] − conj z[HALF−k])` (twice the spectra of the
/// even and of the odd samples), the real spectrum is `Y[k] = (E + W^k·O)/2` and
/// `Y[HALF−k] = conj(E − W^k·O)/2` with `W = e^{−2πi/NFFT}`; the halves are folded into the
/// scale, a power of two, so that is exact.
#[inline(always)]
fn power_spectrum(
    z: &[Complex<f64>],
    twiddles: &Twiddles,
    work: &mut [f64],
    power: &mut [f64; NUM_BINS + 3],
) {
    const SCALE: f64 = 1.0 / NFFT as f64;
    const QUARTER_SCALE: f64 = 0.25 / NFFT as f64;
    const N: usize = QUARTER - 1;
    let (dc, nyquist, mid) = (z[0].re + z[0].im, z[0].re - z[0].im, z[QUARTER]);
    power[0] = dc * dc * SCALE;
    power[HALF] = nyquist * nyquist * SCALE;
    power[QUARTER] = (mid.re * mid.re + mid.im * mid.im) * SCALE;
    // Bins k in 1..QUARTER (low) and HALF − k (high, so stored backwards), as separate real and
    // imaginary parts: the split below is then one vectorisable loop. Fixed sizes let the
    // compiler drop every bounds check.
    let (low_re, work) = work.split_first_chunk_mut::<N>().expect("NFFT values");
    let (low_im, work) = work.split_first_chunk_mut::<N>().expect("NFFT values");
    let (high_re, work) = work.split_first_chunk_mut::<N>().expect("NFFT values");
    let (high_im, _) = work.split_first_chunk_mut::<N>().expect("NFFT values");
    for ((re, im), c) in low_re.iter_mut().zip(low_im.iter_mut()).zip(&z[1..QUARTER]) {
        (*re, *im) = (c.re, c.im);
    }
    let high = z[QUARTER + 1..HALF].iter().rev();
    for ((re, im), c) in high_re.iter_mut().zip(high_im.iter_mut()).zip(high) {
        (*re, *im) = (c.re, c.im);
    }
    let (low_power, rest) = power[1..]
        .split_first_chunk_mut::<N>()
        .expect("NUM_BINS values");
    // Bin HALF − k goes to index N − 1 − i (i = k − 1) of `high_power`: written forwards here,
    // reversed after the loop.
    let high_power = rest[1..].first_chunk_mut::<N>().expect("NUM_BINS values");
    // One index over nine fixed-size arrays: checked at compile time, so it vectorises.
    #[allow(clippy::needless_range_loop)]
    for i in 0..N {
        let (ar, ai, br, bi) = (low_re[i], low_im[i], high_re[i], high_im[i]);
        let (e_re, e_im) = (ar + br, ai - bi);
        let (o_re, o_im) = (ai + bi, br - ar);
        // W^k·O with W^k = cos − i·sin.
        let (c, sn) = (twiddles.cos[i], twiddles.sin[i]);
        let (t_re, t_im) = (c * o_re + sn * o_im, c * o_im - sn * o_re);
        let (x_re, x_im) = (e_re + t_re, e_im + t_im);
        let (y_re, y_im) = (e_re - t_re, e_im - t_im);
        low_power[i] = (x_re * x_re + x_im * x_im) * QUARTER_SCALE;
        high_power[i] = (y_re * y_re + y_im * y_im) * QUARTER_SCALE;
    }
    high_power.reverse();
}

/// `numpy.mean` over a group of 5 frames, per coefficient (sequential sum, then / 5).
pub(crate) fn average_group(
    group: &[[f64; NUM_COEFFS]; FRAMES_PER_FEATURE],
    out: &mut [f64; NUM_COEFFS],
) {
    for (k, o) in out.iter_mut().enumerate() {
        let mut s = 0.0;
        for frame in group {
            s += frame[k];
        }
        *o = s / FRAMES_PER_FEATURE as f64;
    }
}

/// Ask the CPU to fetch part `part` of [`PREFETCH_PARTS`] of the cache lines of `ahead`.
///
/// The frames walk the signal (211 MB for 10 minutes at 44.1 kHz) in order, but in bursts
/// between FFTs, which the hardware prefetcher follows only partly. Requesting the next frame's
/// new samples a quarter at a time while this frame computes keeps each burst within the CPU's
/// line-fill buffers (requesting them all at once stalled, and was slower than no prefetch).
#[inline(always)]
fn prefetch_part(ahead: &[f64], part: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let lines = ahead.len().div_ceil(8);
        let per = lines.div_ceil(PREFETCH_PARTS);
        for line in (part * per).min(lines)..((part + 1) * per).min(lines) {
            // SAFETY: a prefetch is only a hint: it never faults and changes no memory (and the
            // address lies inside `ahead`). SSE is part of the x86_64 baseline.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(ahead[line * 8..].as_ptr().cast()) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (ahead, part);
}

/// Into how many parts the prefetch of the next frame is split (see [`prefetch_part`]).
const PREFETCH_PARTS: usize = 4;

/// The constants of fdlibm's `log`, given as bits as in its source (for [`ln_all`]).
mod fdlibm {
    pub(super) const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    pub(super) const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    pub(super) const LG1: f64 = f64::from_bits(0x3fe5_5555_5555_5593);
    pub(super) const LG2: f64 = f64::from_bits(0x3fd9_9999_9997_fa04);
    pub(super) const LG3: f64 = f64::from_bits(0x3fd2_4924_9422_9359);
    pub(super) const LG4: f64 = f64::from_bits(0x3fcc_71c5_1d8e_78af);
    pub(super) const LG5: f64 = f64::from_bits(0x3fc7_4664_96cb_03de);
    pub(super) const LG6: f64 = f64::from_bits(0x3fc3_9a09_d078_c69f);
    pub(super) const LG7: f64 = f64::from_bits(0x3fc2_f112_df3e_5244);
    /// 2^52 as a double: OR-ing a small integer into its mantissa and subtracting 2^52
    /// converts it.
    pub(super) const TWO52: u64 = 0x4330_0000_0000_0000;
    /// Added to the high word so that the exponent rolls over at √2: x = 2^k·m, m in
    /// [√2/2, √2).
    pub(super) const SQRT2_SHIFT: u64 = (0x3ff0_0000 - 0x3fe6_a09e) << 32;
    /// The high word of √2/2.
    pub(super) const HALF_SQRT2_HIGH: u64 = 0x3fe6_a09e;
}

/// Values logged per frame: the filter energies, the frame energy, one pad.
const LOGS: usize = NUM_COEFFS + 2;

/// Natural logarithm of every value, in place; within 1 ulp of `f64::ln` (tested).
///
/// This is the table-free algorithm of fdlibm/musl's `log` (the same reduction, polynomial and
/// constants), written without branches so that the compiler runs it on 4 values at once; the
/// per-value libm call was a tenth of the whole extraction. Values outside the positive normal
/// range (subnormal, zero, negative, infinite, NaN) are passed to `f64::ln` instead.
#[inline(always)]
fn ln_all(xs: &[f64; LOGS]) -> [f64; LOGS] {
    use fdlibm::*;
    let mut out = [0.0; LOGS];
    let mut special = false;
    for (y, &x) in out.iter_mut().zip(xs) {
        let u = x.to_bits();
        special |= !(f64::MIN_POSITIVE..=f64::MAX).contains(&x);
        // Reduce x = 2^k·m with m in [√2/2, √2): shift the exponent so that it rolls over at √2.
        let hx = u.wrapping_add(SQRT2_SHIFT);
        let k = f64::from_bits(TWO52 | (hx >> 52)) - (f64::from_bits(TWO52) + 1023.0);
        let m = f64::from_bits(
            (((hx >> 32) & 0x000f_ffff) + HALF_SQRT2_HIGH) << 32 | (u & 0xffff_ffff),
        );
        let f = m - 1.0;
        let hfsq = 0.5 * f * f;
        let s = f / (2.0 + f);
        let z = s * s;
        let w = z * z;
        let t1 = w * (LG2 + w * (LG4 + w * LG6));
        let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
        let r = t2 + t1;
        *y = s * (hfsq + r) + k * LN2_LO - hfsq + f + k * LN2_HI;
    }
    if special {
        // Rare (digital silence gives eps, which is normal).
        for (y, &x) in out.iter_mut().zip(xs) {
            if !(f64::MIN_POSITIVE..=f64::MAX).contains(&x) {
                *y = x.ln();
            }
        }
    }
    out
}

/// `numpy.where(x == 0, eps, x)`.
fn nonzero(x: f64) -> f64 {
    if x == 0.0 { EPS } else { x }
}

/// python_speech_features' `round_half_up`: Decimal ROUND_HALF_UP of the exact value of the f64.
fn round_half_up(x: f64) -> usize {
    let floor = x.floor();
    // x - floor is exact for these magnitudes, so the comparison sees the exact fraction.
    (if x - floor >= 0.5 { floor + 1.0 } else { floor }) as usize
}

fn hz_to_mel(hz: f64) -> f64 {
    2595.0 * (1.0 + hz / 700.0).log10()
}

fn mel_to_hz(mel: f64) -> f64 {
    700.0 * (10f64.powf(mel / 2595.0) - 1.0)
}

/// The 26 triangular filters of `get_filterbanks(26, 1024, rate, 0, rate/2)`, stored sparsely:
/// per filter (first bin, start, end) into the returned weight list.
fn mel_filterbank(sr: f64) -> ([(usize, usize, usize); NUM_COEFFS], Vec<f64>) {
    let points = NUM_COEFFS + 2;
    let high_mel = hz_to_mel(sr / 2.0);
    let low_mel = hz_to_mel(0.0);
    // numpy.linspace: start + k·step with step = (stop - start)/(num - 1), the last point set to stop.
    let step = (high_mel - low_mel) / (points - 1) as f64;
    let bins: Vec<f64> = (0..points)
        .map(|k| {
            let mel = if k == points - 1 {
                high_mel
            } else {
                k as f64 * step + low_mel
            };
            ((NFFT + 1) as f64 * mel_to_hz(mel) / sr).floor()
        })
        .collect();
    let mut filters = [(0, 0, 0); NUM_COEFFS];
    let mut weights = Vec::new();
    for (j, filter) in filters.iter_mut().enumerate() {
        let (lo, mid, hi) = (bins[j], bins[j + 1], bins[j + 2]);
        let start = weights.len();
        // Rising edge on [lo, mid), falling edge on [mid, hi); empty ranges contribute nothing.
        for i in lo as usize..mid as usize {
            weights.push((i as f64 - lo) / (mid - lo));
        }
        for i in mid as usize..hi as usize {
            weights.push((hi - i as f64) / (hi - mid));
        }
        // Bins never decrease, so the two edges form one contiguous run starting at `lo`.
        *filter = (lo as usize, start, weights.len());
    }
    (filters, weights)
}

/// Sum with sixteen independent accumulators, so that the additions do not wait on each other
/// (the reference uses numpy's pairwise sum, so the order of additions is not part of the
/// contract, only ~1e-16 relative rounding).
#[inline(always)]
fn sum(x: &[f64]) -> f64 {
    let mut acc = [0.0; 16];
    let (chunks, rest) = x.as_chunks::<16>();
    for c in chunks {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    // Fold halves onto each other (lane i with lane i + 8, then i + 4, ...): whole vector adds.
    let mut half = [0.0; 8];
    for (i, h) in half.iter_mut().enumerate() {
        *h = acc[i] + acc[i + 8];
    }
    let mut quarter = [0.0; 4];
    for (i, q) in quarter.iter_mut().enumerate() {
        *q = half[i] + half[i + 4];
    }
    (quarter[0] + quarter[2]) + (quarter[1] + quarter[3]) + rest.iter().sum::<f64>()
}

/// Dot product of zero-padded weight chunks with the values from the run's first bin on, in four
/// lanes that the caller adds up (see [`sum`] on the order of additions; the padding adds exact
/// zeros). Returning the lanes keeps them in one vector register: with the final additions in
/// here the compiler split them over two half-width ones.
#[inline(always)]
fn dot_lanes(w: &[[f64; 4]], x: &[f64]) -> [f64; 4] {
    let mut acc = [0.0; 4];
    for (w, x) in w.iter().zip(x.as_chunks::<4>().0) {
        for i in 0..4 {
            acc[i] += w[i] * x[i];
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_geometry_follows_round_half_up() {
        for (rate, len, step) in [
            (44100, 882, 441),
            (48000, 960, 480),
            (16000, 320, 160),
            (8000, 160, 80),
            (22050, 441, 221),
        ] {
            let m = MfccExtractor::new(rate).unwrap();
            assert_eq!((m.frame_len(), m.frame_step()), (len, step), "{rate} Hz");
        }
    }

    #[test]
    fn frame_counts_match_python_speech_features() {
        let m = MfccExtractor::new(8000).unwrap();
        assert_eq!(m.num_frames(0), 0);
        assert_eq!(m.num_frames(1), 1);
        assert_eq!(m.num_frames(160), 1);
        assert_eq!(m.num_frames(161), 2);
        assert_eq!(m.num_frames(240), 2);
        assert_eq!(m.num_frames(241), 3);
        // english_8k_mono.wav: 34 122 samples → 426 frames → 85 features (mfcc_summary.json).
        assert_eq!(m.num_frames(34122), 426);
        assert_eq!(m.num_features(34122), 85);
        assert_eq!(m.num_features(400), 0);
    }

    #[test]
    fn out_of_range_sample_rates_are_rejected() {
        let err = MfccExtractor::new(7999).unwrap_err();
        assert_eq!(
            err.to_string(),
            "unsupported sample rate 7999 Hz (supported: 8000 to 192000 Hz)"
        );
        assert!(MfccExtractor::new(192_001).is_err());
        assert!(MfccExtractor::new(192_000).is_ok());
    }

    #[test]
    // Index loops on purpose: a literal transcription of get_filterbanks.
    #[allow(clippy::needless_range_loop)]
    fn filterbank_triangles_match_the_reference_formula() {
        // Dense reference built literally as get_filterbanks does, compared to the sparse form.
        for sr in [8000.0, 32000.0, 44100.0] {
            let (filters, weights) = mel_filterbank(sr);
            let high = hz_to_mel(sr / 2.0);
            let bins: Vec<f64> = (0..28)
                .map(|k| {
                    let mel = if k == 27 {
                        high
                    } else {
                        k as f64 * (high / 27.0)
                    };
                    (1025.0 * mel_to_hz(mel) / sr).floor()
                })
                .collect();
            for (j, &(first, from, to)) in filters.iter().enumerate() {
                let mut dense = [0.0; NUM_BINS];
                for i in bins[j] as usize..bins[j + 1] as usize {
                    dense[i] = (i as f64 - bins[j]) / (bins[j + 1] - bins[j]);
                }
                for i in bins[j + 1] as usize..bins[j + 2] as usize {
                    dense[i] = (bins[j + 2] - i as f64) / (bins[j + 2] - bins[j + 1]);
                }
                let mut sparse = [0.0; NUM_BINS];
                sparse[first..first + (to - from)].copy_from_slice(&weights[from..to]);
                assert_eq!(dense, sparse, "filter {j} at {sr} Hz");
            }
        }
    }

    #[test]
    fn silence_gives_ln_eps_energy_and_zero_cepstrum() {
        let m = MfccExtractor::new(16000).unwrap();
        let f = m.features_20fps(&[0.0; 1600]);
        assert_eq!(f.frames, 1);
        assert_eq!(f.frame(0)[0], EPS.ln());
        // The DCT of a constant leaves rounding noise (≈1e-12 here, ±1e-14 in scipy's FFT-based DCT).
        assert!(f.frame(0)[1..].iter().all(|c| c.abs() < 1e-10));
        assert_eq!(f.log_energy(), vec![EPS.ln()]);
    }

    #[test]
    fn twenty_fps_frames_are_means_of_five_mfcc_frames() {
        let m = MfccExtractor::new(8000).unwrap();
        let x: Vec<f64> = (0..4321)
            .map(|i| ((i * 7919) % 2001) as f64 - 1000.0)
            .collect();
        let full = m.mfcc_100fps(&x);
        let avg = m.features_20fps(&x);
        assert_eq!(full.frames, 54);
        assert_eq!(avg.frames, 10);
        for j in 0..avg.frames {
            for k in 0..NUM_COEFFS {
                let mean = (0..5).map(|g| full.frame(5 * j + g)[k]).sum::<f64>() / 5.0;
                assert_eq!(avg.frame(j)[k], mean);
            }
        }
    }

    #[test]
    fn parallel_blocks_give_the_sequential_features() {
        // 2.5 blocks of 8 kHz audio, not a whole number of feature frames.
        let m = MfccExtractor::new(8000).unwrap();
        let n = (PARALLEL_BLOCK_FEATURES * 5 * 2 + PARALLEL_BLOCK_FEATURES * 5 / 2) * 80 + 123;
        let x: Vec<f64> = (0..n)
            .map(|i| ((i * 7919) % 2001) as f64 - 1000.0 + 3000.0 * (i as f64 * 0.013).sin())
            .collect();
        // From a thread outside rayon's pool: blocks in parallel on the global pool.
        let parallel = m.features_20fps(&x);
        // From inside a worker: one block after the other on that thread.
        let sequential = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| m.features_20fps(&x));
        assert_eq!(parallel.frames, m.num_features(n));
        assert_eq!(parallel, sequential);
    }

    /// The extractor with another kernel, where this CPU has it.
    fn with_kernel(m: &MfccExtractor, kernel: Kernel) -> Option<MfccExtractor> {
        let supported = kernel == Kernel::Portable || isa::Isa::best() != isa::Isa::Portable;
        supported.then(|| MfccExtractor {
            kernel,
            ..m.clone()
        })
    }

    #[test]
    fn the_avx2_build_gives_the_portable_bits() {
        let x: Vec<f64> = (0..20_000)
            .map(|i| ((i * 7919) % 2001) as f64 - 1000.0 + 3000.0 * (i as f64 * 0.01).sin())
            .collect();
        // Lengths that end mid-frame, one shorter than a frame, and a signal so faint that its
        // power spectrum is subnormal (the logs' libm fallback).
        let faint: Vec<f64> = x.iter().map(|v| v * 1e-160).collect();
        for (rate, len, x) in [
            (8000, 20_000, &x),
            (44100, 19_999, &x),
            (96000, 20_000, &x),
            (16000, 100, &x),
            // An odd frame length whose hop is not half of it; a hop longer than the 1024
            // samples that reach the FFT.
            (22050, 20_000, &x),
            (192_000, 20_000, &x),
            (44100, 20_000, &faint),
        ] {
            let m = MfccExtractor::new(rate).unwrap();
            let x = &x[..len];
            let run = |kernel| with_kernel(&m, kernel).map(|k| k.mfcc_100fps(x));
            let portable = run(Kernel::Portable).unwrap();
            assert_eq!(portable.frames, m.num_frames(len), "{rate} Hz");
            // The same operations in wider vectors: the same bits.
            if let Some(avx2) = run(Kernel::Avx2) {
                assert_eq!(avx2, portable, "{rate} Hz: AVX2 per-frame kernel");
            }
        }
    }

    #[test]
    fn fast_ln_is_within_one_ulp_of_libm() {
        // Values across the whole normal range (random mantissas and exponents) and near 1.
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut exact = 0;
        for i in 0..200_000 {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            let x = if i % 2 == 0 {
                f64::from_bits((rng >> 12) | ((1 + rng % 2045) << 52))
            } else {
                1.0 + ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-3
            };
            let got = ln_all(&[x; LOGS])[0];
            let want = x.ln();
            let ulps = got.to_bits().abs_diff(want.to_bits());
            assert!(ulps <= 1, "ln({x:e}) = {got:e}, libm {want:e}");
            exact += usize::from(ulps == 0);
        }
        // Mostly the same bits as libm (the rest one ulp apart).
        assert!(exact > 150_000, "{exact} of 200000 exact");
        assert_eq!(ln_all(&[1.0; LOGS])[0], 0.0);
        assert_eq!(ln_all(&[EPS; LOGS])[0], EPS.ln());
        let special = [0.0, -1.0, f64::INFINITY, f64::NAN, 5e-324, 2.0];
        let mut xs = [1.0; LOGS];
        xs[..special.len()].copy_from_slice(&special);
        let got = ln_all(&xs);
        for (g, x) in got.iter().zip(special) {
            assert!(
                g.to_bits() == x.ln().to_bits() || (g.is_nan() && x.ln().is_nan()),
                "{x}"
            );
        }
    }

    #[test]
    fn frames_longer_than_the_fft_are_cropped_to_1024_samples() {
        // At 96 kHz a frame is 1920 samples, but rfft(frame, 1024) uses only the first 1024.
        let m = MfccExtractor::new(96000).unwrap();
        let mut a: Vec<f64> = (0..1920)
            .map(|i| (i as f64 * 0.05).sin() * 1000.0)
            .collect();
        let fa = m.mfcc_100fps(&a);
        for v in &mut a[1024..] {
            *v = 12345.0;
        }
        let fb = m.mfcc_100fps(&a);
        assert_eq!(fa, fb);
    }
}
