//! Sample-rate conversion for audio whose rate differs from the one a model was trained at.

use rubato::audioadapter_buffers::direct::InterleavedSlice;
use rubato::{Fft, FixedSync, Resampler};

use crate::error::{AudioError, Result};

/// Resample a mono signal from `from_hz` to `to_hz` with rubato's synchronous FFT resampler
/// (band-limited, delay trimmed). The output has `ceil(len · to_hz / from_hz)` samples.
pub fn resample(samples: &[f64], from_hz: u32, to_hz: u32) -> Result<Vec<f64>> {
    let fail = |reason: String| AudioError::Resample {
        from_hz,
        to_hz,
        reason,
    };
    if from_hz == 0 || to_hz == 0 {
        return Err(fail("sample rates must be positive".to_string()));
    }
    if from_hz == to_hz || samples.is_empty() {
        return Ok(samples.to_vec());
    }
    // The FFT block is a whole number of minimal blocks (`rate / gcd`). Use an even number of
    // them, about 1024 input samples in all: then both block sizes are even, the sinc filter is
    // centred on exactly half a block and the delay rubato trims is exact. With an odd block
    // (e.g. 3 × 441 for 44.1 → 16 kHz) the output comes out half an input sample early.
    let (from, to) = (from_hz as usize, to_hz as usize);
    let min_block_in = from / gcd(from, to);
    let blocks = 1024usize.div_ceil(min_block_in).next_multiple_of(2);
    let mut resampler = Fft::<f64>::new(from, to, blocks * min_block_in, 1, FixedSync::Both)
        .map_err(|e| fail(e.to_string()))?;
    let input =
        InterleavedSlice::new(samples, 1, samples.len()).map_err(|e| fail(e.to_string()))?;
    let output = resampler
        .process_all(&input, samples.len(), None)
        .map_err(|e| fail(e.to_string()))?;
    Ok(output.take_data())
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
}
