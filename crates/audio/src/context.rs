//! The silence padding vector and the 61-frame context windows (spec §2).

use crate::mfcc::{Features, NUM_COEFFS};

/// The 20-fps features of digital silence (spec §1 "Silence vector"): every filterbank energy and
/// the frame energy are eps, so c0 = ln(eps) and the cepstrum is 0 (the original's copy, computed
/// from silence.wav, carries ±1e-14 DCT noise in c6, c10, c16 and c20).
pub const SILENCE_VECTOR: [f64; NUM_COEFFS] = {
    let mut v = [0.0; NUM_COEFFS];
    v[0] = -36.04365338911715;
    v
};

/// Silence frames on each side of a window in FineMotion (`context_length // 2` = 60 // 2).
pub const CONTEXT_HALF_WIDTH: usize = 30;

/// Context windows: for every feature frame, the `2·half_width + 1` frames centred on it.
#[derive(Debug, Clone, PartialEq)]
pub struct ContextWindows {
    /// Number of windows (= feature frames).
    pub frames: usize,
    /// Frames per window (61 in FineMotion).
    pub width: usize,
    /// `frames × width × NUM_COEFFS` values, C order.
    pub data: Vec<f64>,
}

impl ContextWindows {
    /// The array shape `[frames, width, NUM_COEFFS]`.
    pub fn shape(&self) -> [usize; 3] {
        [self.frames, self.width, NUM_COEFFS]
    }

    /// Window `i` as `width × NUM_COEFFS` values.
    pub fn window(&self, i: usize) -> &[f64] {
        let len = self.width * NUM_COEFFS;
        &self.data[i * len..(i + 1) * len]
    }

    /// The centre frames (`X[:, half_width]`), i.e. the features themselves.
    pub fn centre_frames(&self) -> Features {
        let half = self.width / 2;
        let data = (0..self.frames)
            .flat_map(|i| {
                self.window(i)[half * NUM_COEFFS..(half + 1) * NUM_COEFFS]
                    .iter()
                    .copied()
            })
            .collect();
        Features {
            frames: self.frames,
            data,
        }
    }
}

/// `contextualize` of align_data.py: pad the features with `half_width` silence frames on each
/// side and take every window of `2·half_width + 1` frames with stride 1, so window `i` is centred
/// on frame `i` (`window[half_width] = features[i]`).
pub fn context_windows(features: &Features, half_width: usize) -> ContextWindows {
    context_windows_padded(features, half_width, &SILENCE_VECTOR)
}

/// [`context_windows`] padded with `padding` instead of the silence vector (for normalised
/// features, whose silence is [`crate::CepstralNormalisation::apply`]'s padding frame).
pub fn context_windows_padded(
    features: &Features,
    half_width: usize,
    padding: &[f64; NUM_COEFFS],
) -> ContextWindows {
    let width = 2 * half_width + 1;
    let mut data = Vec::with_capacity(features.frames * width * NUM_COEFFS);
    for i in 0..features.frames {
        for pos in 0..width {
            // Padded row i + pos is feature row i + pos - half_width, or silence outside the audio.
            match (i + pos)
                .checked_sub(half_width)
                .filter(|&f| f < features.frames)
            {
                Some(f) => data.extend_from_slice(features.frame(f)),
                None => data.extend_from_slice(padding),
            }
        }
    }
    ContextWindows {
        frames: features.frames,
        width,
        data,
    }
}

/// [`context_windows_padded`] for frames that arrive one at a time: window `i` comes out as soon
/// as frame `i + half_width` is in (a look-ahead of `half_width` frames), the last ones at
/// [`finish`](Self::finish), each equal to the batch window.
#[derive(Debug, Clone)]
pub struct ContextWindowStream {
    half_width: usize,
    padding: [f64; NUM_COEFFS],
    /// Frames `first..first + frames.len() / NUM_COEFFS`: every frame a pending window still reads.
    frames: Vec<f64>,
    first: usize,
    /// Frames pushed so far.
    seen: usize,
    /// The next window to emit.
    next: usize,
}

impl ContextWindowStream {
    /// Windows of `2·half_width + 1` frames, padded with `padding` outside the audio.
    pub fn new(half_width: usize, padding: [f64; NUM_COEFFS]) -> Self {
        ContextWindowStream {
            half_width,
            padding,
            frames: Vec::new(),
            first: 0,
            seen: 0,
            next: 0,
        }
    }

    /// Add one feature frame; returns the windows it completes (`width × NUM_COEFFS` values each,
    /// concatenated).
    pub fn push(&mut self, frame: &[f64; NUM_COEFFS]) -> Vec<f64> {
        self.frames.extend_from_slice(frame);
        self.seen += 1;
        let mut out = Vec::new();
        while self.next + self.half_width < self.seen {
            self.window(self.next, &mut out);
            self.next += 1;
        }
        // Frames before next − half_width are read by no later window.
        let keep_from = self.next.saturating_sub(self.half_width);
        if keep_from > self.first {
            self.frames.drain(..(keep_from - self.first) * NUM_COEFFS);
            self.first = keep_from;
        }
        out
    }

    /// End of input: the remaining windows, padded past the last frame.
    pub fn finish(mut self) -> Vec<f64> {
        let mut out = Vec::new();
        while self.next < self.seen {
            self.window(self.next, &mut out);
            self.next += 1;
        }
        out
    }

    fn window(&self, i: usize, out: &mut Vec<f64>) {
        for pos in 0..2 * self.half_width + 1 {
            match (i + pos)
                .checked_sub(self.half_width)
                .filter(|&f| f < self.seen)
            {
                Some(f) => {
                    let at = (f - self.first) * NUM_COEFFS;
                    out.extend_from_slice(&self.frames[at..at + NUM_COEFFS]);
                }
                None => out.extend_from_slice(&self.padding),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streamed_windows_equal_the_batch_windows() {
        for frames in [0usize, 1, 5, 30, 31, 61, 100] {
            let f = ramp(frames);
            let mut padding = [0.0; NUM_COEFFS];
            padding[3] = -2.5;
            let batch = context_windows_padded(&f, CONTEXT_HALF_WIDTH, &padding);
            let mut stream = ContextWindowStream::new(CONTEXT_HALF_WIDTH, padding);
            let mut out = Vec::new();
            for (i, frame) in f.iter().enumerate() {
                let done = stream.push(frame.try_into().unwrap());
                // Window i − 30 completes with frame i.
                let expect = usize::from(i >= CONTEXT_HALF_WIDTH);
                assert_eq!(done.len(), expect * 61 * NUM_COEFFS);
                out.extend(done);
            }
            out.extend(stream.finish());
            assert_eq!(out, batch.data, "{frames} frames");
        }
    }

    fn ramp(frames: usize) -> Features {
        Features {
            frames,
            data: (0..frames * NUM_COEFFS).map(|v| v as f64 + 1.0).collect(),
        }
    }

    #[test]
    fn silence_vector_is_ln_eps_then_zeros() {
        assert_eq!(SILENCE_VECTOR[0], f64::EPSILON.ln());
        assert!(SILENCE_VECTOR[1..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn windows_are_centred_and_padded_with_silence() {
        let f = ramp(3);
        let w = context_windows(&f, 30);
        assert_eq!(w.shape(), [3, 61, 26]);
        assert_eq!(w.data.len(), 3 * 61 * 26);
        let row = |i: usize, p: usize| &w.window(i)[p * NUM_COEFFS..(p + 1) * NUM_COEFFS];
        for i in 0..3 {
            for p in 0..61 {
                let src = i as isize + p as isize - 30;
                if (0..3).contains(&src) {
                    assert_eq!(row(i, p), f.frame(src as usize), "window {i} position {p}");
                } else {
                    assert_eq!(row(i, p), SILENCE_VECTOR, "window {i} position {p}");
                }
            }
        }
        assert_eq!(w.centre_frames(), f);
    }

    #[test]
    fn no_frames_give_no_windows() {
        let w = context_windows(&ramp(0), 30);
        assert_eq!(w.shape(), [0, 61, 26]);
        assert!(w.data.is_empty());
    }
}
