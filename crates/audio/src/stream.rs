//! Incremental feature extraction for live audio: blocks of any size in, 20-fps frames out. The
//! batch extractor runs through the same code, so both give bit-identical frames.

use crate::error::Result;
use crate::mfcc::{FRAMES_PER_FEATURE, MfccExtractor, NUM_COEFFS, Scratch, average_group};

/// Pre-emphasis coefficient (`preemph=0.97`).
const PREEMPH: f64 = 0.97;

/// One 20-fps feature frame.
pub type FeatureFrame = [f64; NUM_COEFFS];

/// Pre-emphasised samples waiting to be cut into 100-fps frames.
pub(crate) struct Framer {
    /// Pre-emphasised samples from absolute index `buffer_start` on.
    buffer: Vec<f64>,
    buffer_start: usize,
    /// Last raw sample pushed (the pre-emphasis of the next one needs it).
    last_raw: Option<f64>,
    /// Samples pushed so far.
    total: usize,
    /// Index of the next 100-fps frame to compute.
    next_frame: usize,
    frame_len: usize,
    frame_step: usize,
    used_len: usize,
}

impl Framer {
    pub(crate) fn new(mfcc: &MfccExtractor) -> Self {
        Framer {
            buffer: Vec::new(),
            buffer_start: 0,
            last_raw: None,
            total: 0,
            next_frame: 0,
            frame_len: mfcc.frame_len(),
            frame_step: mfcc.frame_step(),
            used_len: mfcc.used_len(),
        }
    }

    /// Append samples, pre-emphasised: y[0] = x[0], y[n] = x[n] − 0.97·x[n−1]. The original
    /// pre-emphasises the whole signal before framing, so this is the same value for every frame.
    pub(crate) fn push(&mut self, block: &[f64]) {
        let (Some(&first), Some(&last)) = (block.first(), block.last()) else {
            return;
        };
        self.buffer.push(match self.last_raw {
            Some(prev) => first - PREEMPH * prev,
            None => first,
        });
        // A zip of two shifted slices has an exact length, so `extend` vectorises it.
        self.buffer.extend(
            block[1..]
                .iter()
                .zip(block)
                .map(|(&x, &prev)| x - PREEMPH * prev),
        );
        self.last_raw = Some(last);
        self.total += block.len();
    }

    /// Compute every frame whose whole window has arrived, then drop samples no later frame needs.
    pub(crate) fn complete_frames(
        &mut self,
        mfcc: &MfccExtractor,
        scratch: &mut Scratch,
        emit: &mut impl FnMut(&[f64; NUM_COEFFS]),
    ) {
        while self.next_frame * self.frame_step + self.frame_len <= self.total {
            self.compute_next(mfcc, scratch, emit);
        }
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
        while self.next_frame < end {
            self.compute_next(mfcc, scratch, emit);
        }
    }

    fn compute_next(
        &mut self,
        mfcc: &MfccExtractor,
        scratch: &mut Scratch,
        emit: &mut impl FnMut(&[f64; NUM_COEFFS]),
    ) {
        let start = self.next_frame * self.frame_step;
        let end = (start + self.used_len).min(self.total);
        let mut out = [0.0; NUM_COEFFS];
        mfcc.frame(
            &self.buffer[start - self.buffer_start..end - self.buffer_start],
            scratch,
            &mut out,
        );
        self.next_frame += 1;
        emit(&out);
    }

    /// Drop the samples before the next frame; done in bulk so the copy is amortised.
    fn discard_consumed(&mut self) {
        let keep_from = (self.next_frame * self.frame_step).min(self.total);
        let dead = keep_from - self.buffer_start;
        if dead > 0 && dead >= self.buffer.len() / 2 {
            self.buffer.drain(..dead);
            self.buffer_start = keep_from;
        }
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
    group: [FeatureFrame; FRAMES_PER_FEATURE],
    in_group: usize,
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
            group: [[0.0; NUM_COEFFS]; FRAMES_PER_FEATURE],
            in_group: 0,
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
        let (group, in_group) = (&mut self.group, &mut self.in_group);
        self.framer
            .complete_frames(&self.mfcc, &mut self.scratch, &mut |f| {
                group_frame(group, in_group, f, emit)
            });
    }

    /// [`finish`](Self::finish) with a callback per frame.
    pub fn finish_with(mut self, emit: &mut impl FnMut(&FeatureFrame)) {
        // The tail that does not fill a group of 5 is dropped (spec §1.4).
        let end = self.mfcc.num_features(self.framer.total) * FRAMES_PER_FEATURE;
        let (group, in_group) = (&mut self.group, &mut self.in_group);
        self.framer
            .padded_frames(&self.mfcc, end, &mut self.scratch, &mut |f| {
                group_frame(group, in_group, f, emit)
            });
    }
}

/// Collect a 100-fps frame; every fifth one completes a 20-fps frame, which is emitted.
fn group_frame(
    group: &mut [FeatureFrame; FRAMES_PER_FEATURE],
    in_group: &mut usize,
    frame: &FeatureFrame,
    emit: &mut impl FnMut(&FeatureFrame),
) {
    group[*in_group] = *frame;
    *in_group += 1;
    if *in_group == FRAMES_PER_FEATURE {
        *in_group = 0;
        let mut out = [0.0; NUM_COEFFS];
        average_group(group, &mut out);
        emit(&out);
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
