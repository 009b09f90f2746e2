//! Incremental feature extraction for live audio: blocks of any size in, 20-fps frames out. The
//! batch extractor runs through the same code, so both give bit-identical frames.

use crate::error::Result;
use crate::mfcc::{FRAMES_PER_FEATURE, MfccExtractor, NUM_COEFFS, Scratch, average_group};

/// One 20-fps feature frame.
pub type FeatureFrame = [f64; NUM_COEFFS];

/// Raw samples waiting to be cut into 100-fps frames (pre-emphasis happens per frame, straight
/// into the FFT input; see [`MfccExtractor::frame`]).
pub(crate) struct Framer {
    /// Raw samples from absolute index `buffer_start` on.
    buffer: Vec<f64>,
    buffer_start: usize,
    /// Samples pushed so far.
    total: usize,
    /// Index of the next 100-fps frame to compute.
    next_frame: usize,
    frame_len: usize,
    frame_step: usize,
}

impl Framer {
    pub(crate) fn new(mfcc: &MfccExtractor) -> Self {
        Framer {
            buffer: Vec::new(),
            buffer_start: 0,
            total: 0,
            next_frame: 0,
            frame_len: mfcc.frame_len(),
            frame_step: mfcc.frame_step(),
        }
    }

    /// Append raw samples.
    pub(crate) fn push(&mut self, block: &[f64]) {
        self.buffer.extend_from_slice(block);
        self.total += block.len();
    }

    /// Compute every frame whose whole window has arrived, then drop samples no later frame needs.
    pub(crate) fn complete_frames(
        &mut self,
        mfcc: &MfccExtractor,
        scratch: &mut Scratch,
        emit: &mut impl FnMut(&[f64; NUM_COEFFS]),
    ) {
        let end = complete_frame_count(self.total, self.frame_len, self.frame_step);
        self.compute(mfcc, end, scratch, emit);
        self.discard_consumed();
    }

    /// End of input: compute the frames up to (not including) `end`, zero-padded past the signal.
    pub(crate) fn padded_frames(
        &mut self,
        mfcc: &MfccExtractor,
        end: usize,
        scratch: &mut Scratch,
        emit: &mut impl FnMut(&[f64; NUM_COEFFS]),
    ) {
        self.compute(mfcc, end, scratch, emit);
    }

    fn compute(
        &mut self,
        mfcc: &MfccExtractor,
        end: usize,
        scratch: &mut Scratch,
        emit: &mut impl FnMut(&[f64; NUM_COEFFS]),
    ) {
        let window = Window {
            data: &self.buffer,
            data_start: self.buffer_start,
            total: self.total,
        };
        self.next_frame = window.frames(mfcc, self.next_frame, end, scratch, emit);
    }

    /// Drop the samples before the next frame (but the one the next pre-emphasis needs); done in
    /// bulk so the copy is amortised.
    fn discard_consumed(&mut self) {
        let keep_from = (self.next_frame * self.frame_step)
            .saturating_sub(1)
            .min(self.total);
        let dead = keep_from - self.buffer_start;
        if dead > 0 && dead >= self.buffer.len() / 2 {
            self.buffer.drain(..dead);
            self.buffer_start = keep_from;
        }
    }
}

/// Number of 100-fps frames whose whole window lies within `total` samples.
fn complete_frame_count(total: usize, frame_len: usize, frame_step: usize) -> usize {
    if total < frame_len {
        0
    } else {
        (total - frame_len) / frame_step + 1
    }
}

/// Raw samples `[data_start, data_start + data.len())` of a signal with `total` samples so far.
/// Both the batch extractor (the whole signal, no copy) and the streaming one (its buffer) cut
/// frames through this, so both give bit-identical frames.
pub(crate) struct Window<'a> {
    pub(crate) data: &'a [f64],
    pub(crate) data_start: usize,
    pub(crate) total: usize,
}

impl<'a> Window<'a> {
    /// A whole signal as one window (the batch extractor frames it without a copy).
    pub(crate) fn whole(samples: &'a [f64]) -> Self {
        Window {
            data: samples,
            data_start: 0,
            total: samples.len(),
        }
    }

    /// Compute the 100-fps frames `from..end` (the caller guarantees `data` holds their samples
    /// and the one before each); returns `end`.
    pub(crate) fn frames(
        &self,
        mfcc: &MfccExtractor,
        from: usize,
        end: usize,
        scratch: &mut Scratch,
        emit: &mut impl FnMut(&[f64; NUM_COEFFS]),
    ) -> usize {
        let step = mfcc.frame_step();
        let mut out = [0.0; NUM_COEFFS];
        for frame in from..end {
            let start = frame * step;
            let stop = (start + mfcc.used_len()).min(self.total);
            // spec §1.3: pre-emphasis runs over the whole signal first, so a frame's first sample
            // is emphasised with the sample before it, except at the very start.
            let (from_abs, first_raw) = if start == 0 {
                (0, true)
            } else {
                (start - 1, false)
            };
            let raw = &self.data[from_abs - self.data_start..stop - self.data_start];
            // The next frame's new samples, which the kernel asks the CPU to fetch meanwhile.
            let ahead_from = (stop - self.data_start).min(self.data.len());
            let ahead = &self.data[ahead_from..(ahead_from + step).min(self.data.len())];
            let energies = mfcc.frame(raw, ahead, first_raw, scratch);
            mfcc.cepstrum(&energies, &mut out);
            emit(&out);
        }
        end
    }
}

/// Streaming counterpart of [`MfccExtractor::features_20fps`].
///
/// [`push`](Self::push) emits each 20-fps frame as soon as all samples of its five 100-fps windows
/// have arrived (frame `j` needs samples up to `(5j + 4)·step + frame_len`, about 60 ms after the
/// frame starts). These frames are bit-identical to the batch ones. The last one or two frames of a
/// file reach past its end into the batch's zero padding; [`finish`](Self::finish) emits them,
/// padded exactly as the batch does, so `push`* + `finish` equals `features_20fps` on the
/// concatenated input. A live caller that never calls `finish` only misses those padded frames.
pub struct StreamingExtractor {
    mfcc: MfccExtractor,
    scratch: Scratch,
    framer: Framer,
    group: Group,
}

impl StreamingExtractor {
    /// A streaming extractor for `sample_rate` Hz (8 000 to 192 000).
    pub fn new(sample_rate: u32) -> Result<Self> {
        Ok(Self::with_extractor(MfccExtractor::new(sample_rate)?))
    }

    /// A streaming extractor reusing an already built [`MfccExtractor`].
    pub fn with_extractor(mfcc: MfccExtractor) -> Self {
        StreamingExtractor {
            scratch: mfcc.scratch(),
            framer: Framer::new(&mfcc),
            group: Group::default(),
            mfcc,
        }
    }

    /// Samples pushed so far.
    pub fn samples_seen(&self) -> usize {
        self.framer.total
    }

    /// Feed mono samples (int16 scale, as [`crate::Wav`] yields them); the 20-fps frames this
    /// completes are appended to `frames`. Returns how many were appended.
    pub fn push(&mut self, block: &[f64], frames: &mut Vec<FeatureFrame>) -> usize {
        let before = frames.len();
        self.push_with(block, &mut |f| frames.push(*f));
        frames.len() - before
    }

    /// End of input: append the remaining frames, which reach into the end-of-file zero padding,
    /// exactly as the batch extractor computes them. Returns how many were appended.
    pub fn finish(self, frames: &mut Vec<FeatureFrame>) -> usize {
        let before = frames.len();
        self.finish_with(&mut |f| frames.push(*f));
        frames.len() - before
    }

    /// [`push`](Self::push) with a callback per completed frame.
    pub fn push_with(&mut self, block: &[f64], emit: &mut impl FnMut(&FeatureFrame)) {
        self.framer.push(block);
        let group = &mut self.group;
        self.framer
            .complete_frames(&self.mfcc, &mut self.scratch, &mut |f| group.add(f, emit));
    }

    /// [`finish`](Self::finish) with a callback per frame.
    pub fn finish_with(mut self, emit: &mut impl FnMut(&FeatureFrame)) {
        // The tail that does not fill a group of 5 is dropped (spec §1.4).
        let end = self.mfcc.num_features(self.framer.total) * FRAMES_PER_FEATURE;
        let group = &mut self.group;
        self.framer
            .padded_frames(&self.mfcc, end, &mut self.scratch, &mut |f| {
                group.add(f, emit)
            });
    }
}

/// Collects 100-fps frames; every fifth one completes a 20-fps frame (their mean).
#[derive(Default)]
pub(crate) struct Group {
    frames: [FeatureFrame; FRAMES_PER_FEATURE],
    len: usize,
}

impl Group {
    /// Add a 100-fps frame; emit the 20-fps frame it completes, if any.
    pub(crate) fn add(&mut self, frame: &FeatureFrame, emit: &mut impl FnMut(&FeatureFrame)) {
        self.frames[self.len] = *frame;
        self.len += 1;
        if self.len == FRAMES_PER_FEATURE {
            self.len = 0;
            let mut out = [0.0; NUM_COEFFS];
            average_group(&self.frames, &mut out);
            emit(&out);
        }
    }
}

impl std::fmt::Debug for StreamingExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamingExtractor")
            .field("mfcc", &self.mfcc)
            .field("samples_seen", &self.framer.total)
            .field("next_frame", &self.framer.next_frame)
            .finish_non_exhaustive()
    }
}
