//! Sample-rate conversion for audio whose rate differs from the one a model was trained at.

use rubato::audioadapter_buffers::direct::InterleavedSlice;
use rubato::{Fft, FixedSync, Indexing, Resampler};

use crate::error::{AudioError, Result};

/// Resample a mono signal from `from_hz` to `to_hz` with rubato's synchronous FFT resampler
/// (band-limited, delay trimmed). The output has `ceil(len · to_hz / from_hz)` samples. The same
/// as pushing the signal through a [`StreamResampler`] in pieces of any size and finishing it.
pub fn resample(samples: &[f64], from_hz: u32, to_hz: u32) -> Result<Vec<f64>> {
    let mut stream = StreamResampler::new(from_hz, to_hz)?;
    let mut out = stream.push(samples)?;
    out.extend(stream.finish()?);
    Ok(out)
}

/// [`resample`] for a signal that arrives in pieces (live input): push samples as they come and
/// get the resampled samples that are ready, then [`finish`](Self::finish) at the end of the
/// signal. The concatenated output equals [`resample`] of the whole signal bit for bit, however it
/// was cut. It works in blocks of about 1024 input samples (a block is processed once more than a
/// block is waiting), so output lags input by up to one block plus the filter's delay.
pub struct StreamResampler {
    from_hz: u32,
    to_hz: u32,
    /// `None` when the rates agree: samples pass through.
    fft: Option<Fft<f64>>,
    /// Input samples not yet processed (fewer than a block, or exactly a block).
    pending: Vec<f64>,
    /// Output samples still to drop for the filter's delay.
    delay_left: usize,
    input_len: u64,
    output_len: u64,
    out_block: Vec<f64>,
}

impl StreamResampler {
    /// A resampler from `from_hz` to `to_hz`; an error for a zero rate.
    pub fn new(from_hz: u32, to_hz: u32) -> Result<Self> {
        let fail = |reason: String| AudioError::Resample {
            from_hz,
            to_hz,
            reason,
        };
        if from_hz == 0 || to_hz == 0 {
            return Err(fail("sample rates must be positive".to_string()));
        }
        let fft = if from_hz == to_hz {
            None
        } else {
            // The FFT block is a whole number of minimal blocks (`rate / gcd`). Use an even
            // number of them, about 1024 input samples in all: then both block sizes are even,
            // the sinc filter is centred on exactly half a block and the delay rubato reports is
            // exact. With an odd block (e.g. 3 × 441 for 44.1 → 16 kHz) the output comes out
            // half an input sample early.
            let (from, to) = (from_hz as usize, to_hz as usize);
            let min_block_in = from / gcd(from, to);
            let blocks = 1024usize.div_ceil(min_block_in).next_multiple_of(2);
            Some(
                Fft::<f64>::new(from, to, blocks * min_block_in, 1, FixedSync::Both)
                    .map_err(|e| fail(e.to_string()))?,
            )
        };
        let delay_left = fft.as_ref().map_or(0, |f| f.output_delay());
        let out_block = vec![0.0; fft.as_ref().map_or(0, |f| f.output_frames_max())];
        Ok(Self {
            from_hz,
            to_hz,
            fft,
            pending: Vec::new(),
            delay_left,
            input_len: 0,
            output_len: 0,
            out_block,
        })
    }

    /// The length of the resampled form of `input_len` samples (what [`resample`] returns).
    pub fn resampled_len(&self, input_len: u64) -> u64 {
        match &self.fft {
            Some(f) => (f.resample_ratio() * input_len as f64).ceil() as u64,
            None => input_len,
        }
    }

    /// Input samples per block (the most that can wait before output comes); 0 when the rates
    /// agree.
    pub fn block_len(&self) -> usize {
        self.fft.as_ref().map_or(0, |f| f.input_frames_next())
    }

    /// Take `samples` and return the resampled samples that are ready.
    pub fn push(&mut self, samples: &[f64]) -> Result<Vec<f64>> {
        self.input_len += samples.len() as u64;
        let Some(block) = self.fft.as_ref().map(|f| f.input_frames_next()) else {
            self.output_len += samples.len() as u64;
            return Ok(samples.to_vec());
        };
        let mut out = Vec::new();
        let mut rest = samples;
        loop {
            // as rubato's process_all: a full block is processed only while more input follows
            // it, so the last (possibly full) block goes through the end-of-signal path
            let take = (block + 1 - self.pending.len().min(block + 1)).min(rest.len());
            self.pending.extend_from_slice(&rest[..take]);
            rest = &rest[take..];
            if self.pending.len() <= block {
                break;
            }
            let tail = self.pending.split_off(block);
            let block_in = std::mem::replace(&mut self.pending, tail);
            self.process(&block_in, None, &mut out)?;
        }
        Ok(out)
    }

    /// End of the signal: the last resampled samples.
    pub fn finish(mut self) -> Result<Vec<f64>> {
        let mut out = Vec::new();
        let Some(block) = self.fft.as_ref().map(|f| f.input_frames_next()) else {
            return Ok(out);
        };
        if self.input_len == 0 {
            return Ok(out);
        }
        let expected = self.expected_len();
        let mut last = std::mem::take(&mut self.pending);
        let valid = last.len();
        last.resize(block, 0.0);
        self.process(&last, Some(valid), &mut out)?;
        let zeros = vec![0.0; block];
        while self.output_len < expected {
            self.process(&zeros, Some(0), &mut out)?;
        }
        Ok(out)
    }

    /// The whole output's length, `ceil(input · to / from)`, computed as rubato's `process_all`
    /// does (in f64) so that the lengths agree.
    fn expected_len(&self) -> u64 {
        self.resampled_len(self.input_len)
    }

    /// One block through the FFT resampler; the delay dropped, output beyond the expected length
    /// (known only once the input has ended) cut by the caller's `finish`.
    fn process(
        &mut self,
        block_in: &[f64],
        partial: Option<usize>,
        out: &mut Vec<f64>,
    ) -> Result<()> {
        let (from_hz, to_hz) = (self.from_hz, self.to_hz);
        let fail = |reason: String| AudioError::Resample {
            from_hz,
            to_hz,
            reason,
        };
        let fft = self.fft.as_mut().expect("only called with a resampler");
        let input =
            InterleavedSlice::new(block_in, 1, block_in.len()).map_err(|e| fail(e.to_string()))?;
        let frames = self.out_block.len();
        let mut output = InterleavedSlice::new_mut(&mut self.out_block, 1, frames)
            .map_err(|e| fail(e.to_string()))?;
        let indexing = Indexing {
            input_offset: 0,
            output_offset: 0,
            active_channels_mask: None,
            partial_len: partial,
        };
        let (_, produced) = fft
            .process_into_buffer(&input, &mut output, Some(&indexing))
            .map_err(|e| fail(e.to_string()))?;
        let skip = self.delay_left.min(produced);
        self.delay_left -= skip;
        let mut ready = &self.out_block[skip..produced];
        if partial.is_some() {
            // after the end of the input the total is known
            let room = self.expected_len().saturating_sub(self.output_len);
            ready = &ready[..ready.len().min(room as usize)];
        }
        self.output_len += ready.len() as u64;
        out.extend_from_slice(ready);
        Ok(())
    }
}

/// Mono samples read a block at a time with their total known up front: what
/// [`crate::MfccExtractor::features_20fps_streamed`] reads. A [`crate::WavStream`], or one
/// [`Resampled`] to another rate.
pub trait SampleSource {
    /// The samples the source will give in all.
    fn declared_frames(&self) -> u64;
    /// The samples to reserve room for (no more than the source can hold).
    fn available_frames(&self) -> u64;
    /// The next at most `frames` samples; empty at the end.
    fn next_block(&mut self, frames: usize) -> Result<Vec<f64>>;
}

impl<S: SampleSource + ?Sized> SampleSource for &mut S {
    fn declared_frames(&self) -> u64 {
        (**self).declared_frames()
    }
    fn available_frames(&self) -> u64 {
        (**self).available_frames()
    }
    fn next_block(&mut self, frames: usize) -> Result<Vec<f64>> {
        (**self).next_block(frames)
    }
}

/// A [`SampleSource`] resampled to another rate as it is read ([`StreamResampler`]): the samples
/// are those of [`resample`] of the whole signal, bit for bit.
pub struct Resampled<S> {
    inner: S,
    resampler: Option<StreamResampler>,
    declared: u64,
    available: u64,
    ready: std::collections::VecDeque<f64>,
}

impl<S: SampleSource> Resampled<S> {
    /// `inner` (at `from_hz`) read at `to_hz`.
    pub fn new(inner: S, from_hz: u32, to_hz: u32) -> Result<Self> {
        let resampler = StreamResampler::new(from_hz, to_hz)?;
        let declared = resampler.resampled_len(inner.declared_frames());
        let available = resampler.resampled_len(inner.available_frames());
        Ok(Self {
            inner,
            resampler: Some(resampler),
            declared,
            available,
            ready: Default::default(),
        })
    }
}

impl<S: SampleSource> SampleSource for Resampled<S> {
    fn declared_frames(&self) -> u64 {
        self.declared
    }
    fn available_frames(&self) -> u64 {
        self.available
    }
    /// (At most 1 MB of samples per block, as [`crate::WavStream`] gives them.)
    fn next_block(&mut self, frames: usize) -> Result<Vec<f64>> {
        let frames = frames.min(1 << 17);
        while self.ready.len() < frames {
            let Some(resampler) = self.resampler.as_mut() else {
                break;
            };
            // the input for the output still missing, at least a resampler block
            let missing = (frames - self.ready.len()) as u64;
            let want =
                (missing * u64::from(resampler.from_hz)).div_ceil(u64::from(resampler.to_hz));
            let want = (want as usize).max(resampler.block_len()).max(1);
            let block = self.inner.next_block(want)?;
            if block.is_empty() {
                let last = self.resampler.take().expect("checked above").finish()?;
                self.ready.extend(last);
            } else {
                self.ready.extend(resampler.push(&block)?);
            }
        }
        let n = frames.min(self.ready.len());
        Ok(self.ready.drain(..n).collect())
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(rate: u32, hz: f64, len: usize) -> Vec<f64> {
        (0..len)
            .map(|i| (2.0 * std::f64::consts::PI * hz * i as f64 / f64::from(rate)).sin() * 10000.0)
            .collect()
    }

    #[test]
    fn a_sine_keeps_its_frequency_and_amplitude() {
        let x = sine(44100, 440.0, 44100);
        let y = resample(&x, 44100, 16000).unwrap();
        assert_eq!(y.len(), 16000);
        let expected = sine(16000, 440.0, 16000);
        // Away from the edges the band-limited resampler reproduces the sine closely.
        let max_err = y[500..15500]
            .iter()
            .zip(&expected[500..15500])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(max_err < 10.0, "max error {max_err} on amplitude 10000");
    }

    #[test]
    fn upsampling_keeps_the_timing_exact() {
        let x = sine(16000, 300.0, 16000);
        let y = resample(&x, 16000, 44100).unwrap();
        assert_eq!(y.len(), 44100);
        let expected = sine(44100, 300.0, 44100);
        let max_err = y[2000..42000]
            .iter()
            .zip(&expected[2000..42000])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(max_err < 10.0, "max error {max_err} on amplitude 10000");
    }

    #[test]
    fn equal_rates_and_empty_input_pass_through() {
        assert_eq!(resample(&[1.0, 2.0], 16000, 16000).unwrap(), vec![1.0, 2.0]);
        assert!(resample(&[], 16000, 8000).unwrap().is_empty());
    }

    #[test]
    fn a_zero_rate_is_an_error() {
        let err = resample(&[1.0], 0, 16000).unwrap_err();
        assert_eq!(
            err.to_string(),
            "cannot resample from 0 Hz to 16000 Hz: sample rates must be positive"
        );
    }

    /// rubato's own whole-clip path, with the block `StreamResampler` uses: the independent
    /// reference for the streaming form.
    fn rubato_process_all(samples: &[f64], from: u32, to: u32) -> Vec<f64> {
        let block = StreamResampler::new(from, to).unwrap().block_len();
        let mut r = Fft::<f64>::new(from as usize, to as usize, block, 1, FixedSync::Both).unwrap();
        let input = InterleavedSlice::new(samples, 1, samples.len()).unwrap();
        r.process_all(&input, samples.len(), None)
            .unwrap()
            .take_data()
    }

    fn noise(len: usize, seed: u64) -> Vec<f64> {
        let mut x = seed;
        (0..len)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20000.0
            })
            .collect()
    }

    #[test]
    fn the_streaming_form_equals_rubatos_whole_clip_resampling_however_the_input_is_cut() {
        for &(from, to) in &[
            (8000, 44100),
            (16000, 44100),
            (44100, 16000),
            (48000, 44100),
        ] {
            let block = StreamResampler::new(from, to).unwrap().block_len();
            // lengths around whole blocks (the end-of-signal path), short clips, and longer ones
            for len in [
                1,
                7,
                block - 1,
                block,
                block + 1,
                2 * block,
                3 * block + 5,
                9000,
            ] {
                let x = noise(len, len as u64 + u64::from(from));
                let expected = rubato_process_all(&x, from, to);
                assert_eq!(
                    resample(&x, from, to).unwrap(),
                    expected,
                    "{from}→{to}, {len}"
                );
                for piece in [1, 10, 441, block, block + 3] {
                    let mut s = StreamResampler::new(from, to).unwrap();
                    let mut got = Vec::new();
                    for chunk in x.chunks(piece) {
                        got.extend(s.push(chunk).unwrap());
                    }
                    got.extend(s.finish().unwrap());
                    assert_eq!(got.len(), expected.len(), "{from}→{to}, {len} in {piece}s");
                    let same = got
                        .iter()
                        .zip(&expected)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{from}→{to}, {len} in pieces of {piece}");
                }
            }
        }
    }

    /// The samples of a vector, `piece` at a time.
    struct Pieces {
        data: Vec<f64>,
        at: usize,
    }

    impl SampleSource for Pieces {
        fn declared_frames(&self) -> u64 {
            self.data.len() as u64
        }
        fn available_frames(&self) -> u64 {
            self.data.len() as u64
        }
        fn next_block(&mut self, frames: usize) -> Result<Vec<f64>> {
            let end = (self.at + frames.min(777)).min(self.data.len());
            let out = self.data[self.at..end].to_vec();
            self.at = end;
            Ok(out)
        }
    }

    #[test]
    fn a_resampled_source_gives_the_resampled_signal_and_declares_its_length() {
        let x = noise(20_000, 9);
        let expected = resample(&x, 8000, 44100).unwrap();
        let mut src = Resampled::new(Pieces { data: x, at: 0 }, 8000, 44100).unwrap();
        assert_eq!(src.declared_frames(), expected.len() as u64);
        let mut got = Vec::new();
        for ask in [1usize, 100, 5000, 3, 70_000, 10].into_iter().cycle() {
            let block = src.next_block(ask).unwrap();
            assert!(block.len() <= ask);
            if block.is_empty() {
                break;
            }
            got.extend(block);
        }
        assert_eq!(got.len(), expected.len());
        assert!(
            got.iter()
                .zip(&expected)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn the_streaming_form_passes_equal_rates_through_and_lags_at_most_a_block() {
        let mut s = StreamResampler::new(16000, 16000).unwrap();
        assert_eq!(s.push(&[1.0, 2.0]).unwrap(), vec![1.0, 2.0]);
        assert!(s.finish().unwrap().is_empty());
        let mut s = StreamResampler::new(8000, 44100).unwrap();
        let block = s.block_len();
        let x = noise(10 * block, 3);
        let mut out = 0;
        for (i, chunk) in x.chunks(100).enumerate() {
            out += s.push(chunk).unwrap().len();
            let fed = (i + 1) * 100;
            // once the filter's delay is through, the output keeps up to within two blocks
            if fed > 3 * block {
                let due = fed as f64 * 44100.0 / 8000.0;
                assert!(
                    out as f64 > due - 2.0 * 5.5125 * block as f64,
                    "{fed}: {out}"
                );
            }
        }
        assert!(StreamResampler::new(0, 8000).is_err());
    }
}
