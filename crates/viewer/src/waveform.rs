//! The `--audio` track: decoding the WAV, its waveform envelope and where speech is.

use std::path::{Path, PathBuf};

use crate::Error;

/// Length of one envelope bucket in seconds.
const BUCKET_SECONDS: f64 = 0.01;
/// The recording's noise floor is the level (dB) that this fraction of the buckets stay under.
const NOISE_PERCENTILE: f64 = 0.1;
/// A bucket is speech when its level is this far (as a fraction of the floor-to-peak range) above
/// the noise floor…
const SPEECH_ABOVE_FLOOR: f64 = 0.35;
/// …by at least this many dB (a steady tone or hum is not speech)…
const MIN_MARGIN_DB: f64 = 6.0;
/// …and above this absolute level (dBFS), so digital silence and faint hiss are never speech.
const SPEECH_FLOOR_DB: f64 = -55.0;
/// Pauses shorter than this inside speech are bridged (gaps between words).
const BRIDGE_SECONDS: f64 = 0.25;
/// Bursts shorter than this are dropped (clicks).
const MIN_SPEECH_SECONDS: f64 = 0.06;

/// A decoded WAV: interleaved samples in −1..1 for playback, plus its envelope.
#[derive(Debug, Clone, PartialEq)]
pub struct AudioTrack {
    /// Where it was read from.
    pub path: PathBuf,
    /// Samples per second per channel.
    pub sample_rate: u32,
    /// Number of interleaved channels.
    pub channels: u16,
    /// Interleaved samples, scaled to −1..1.
    pub samples: Vec<f32>,
    /// Envelope and speech activity of the channel mix.
    pub waveform: Waveform,
}

impl AudioTrack {
    /// Read a PCM (8/16/24/32-bit integer) or 32-bit float WAV.
    pub fn from_path(path: impl AsRef<Path>) -> Result<AudioTrack, Error> {
        let path = path.as_ref();
        let wav_err = |source| Error::Wav {
            path: path.to_path_buf(),
            source,
        };
        let mut reader = hound::WavReader::open(path).map_err(wav_err)?;
        let spec = reader.spec();
        let samples: Vec<f32> = match spec.sample_format {
            hound::SampleFormat::Float => reader
                .samples::<f32>()
                .collect::<Result<_, _>>()
                .map_err(wav_err)?,
            hound::SampleFormat::Int => {
                let scale = 1.0 / (1u64 << (spec.bits_per_sample.clamp(1, 32) - 1)) as f32;
                reader
                    .samples::<i32>()
                    .map(|s| s.map(|s| s as f32 * scale))
                    .collect::<Result<_, _>>()
                    .map_err(wav_err)?
            }
        };
        if spec.channels == 0 || spec.sample_rate == 0 {
            return Err(Error::Wav {
                path: path.to_path_buf(),
                source: hound::Error::FormatError("no channels or a zero sample rate"),
            });
        }
        let channels = usize::from(spec.channels);
        let mono: Vec<f32> = samples
            .chunks(channels)
            .map(|c| c.iter().sum::<f32>() / channels as f32)
            .collect();
        Ok(AudioTrack {
            path: path.to_path_buf(),
            sample_rate: spec.sample_rate,
            channels: spec.channels,
            waveform: Waveform::new(&mono, spec.sample_rate),
            samples,
        })
    }

    /// Length in seconds.
    pub fn duration(&self) -> f64 {
        self.samples.len() as f64 / f64::from(self.channels) / f64::from(self.sample_rate)
    }
}

/// One drawn column of the waveform strip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Column {
    /// Lowest sample in the column.
    pub min: f32,
    /// Highest sample in the column.
    pub max: f32,
    /// Whether any of it is speech.
    pub speech: bool,
}

/// Min/max envelope per 10 ms bucket and an energy-based speech/non-speech mark per bucket,
/// relative to the recording's own noise floor (so noisy recordings still separate speech from
/// pauses).
#[derive(Debug, Clone, PartialEq)]
pub struct Waveform {
    duration: f64,
    peaks: Vec<(f32, f32)>,
    speech: Vec<bool>,
}

impl Waveform {
    /// Envelope and speech activity of mono samples at `sample_rate`.
    pub fn new(mono: &[f32], sample_rate: u32) -> Waveform {
        let bucket_len = ((f64::from(sample_rate) * BUCKET_SECONDS).round() as usize).max(1);
        let mut peaks = Vec::with_capacity(mono.len() / bucket_len + 1);
        let mut rms = Vec::with_capacity(peaks.capacity());
        for chunk in mono.chunks(bucket_len) {
            let (lo, hi) = chunk
                .iter()
                .fold((0.0f32, 0.0f32), |(lo, hi), &s| (lo.min(s), hi.max(s)));
            peaks.push((lo, hi));
            // Around the bucket's mean: a DC offset (common in cheap recordings) is not sound.
            let mean = chunk.iter().map(|&s| f64::from(s)).sum::<f64>() / chunk.len() as f64;
            let energy: f64 = chunk.iter().map(|&s| (f64::from(s) - mean).powi(2)).sum();
            rms.push((energy / chunk.len() as f64).sqrt());
        }
        let levels: Vec<f64> = rms.iter().map(|&r| 20.0 * r.max(1e-5).log10()).collect();
        let mut sorted = levels.clone();
        sorted.sort_by(f64::total_cmp);
        let floor = sorted
            .get((sorted.len() as f64 * NOISE_PERCENTILE) as usize)
            .copied()
            .unwrap_or(0.0);
        let peak = sorted.last().copied().unwrap_or(0.0);
        let threshold =
            (floor + (SPEECH_ABOVE_FLOOR * (peak - floor)).max(MIN_MARGIN_DB)).max(SPEECH_FLOOR_DB);
        let mut speech: Vec<bool> = levels.iter().map(|&l| l > threshold).collect();
        set_short_runs(
            &mut speech,
            false,
            (BRIDGE_SECONDS / BUCKET_SECONDS) as usize,
            true,
        );
        set_short_runs(
            &mut speech,
            true,
            (MIN_SPEECH_SECONDS / BUCKET_SECONDS) as usize,
            false,
        );
        Waveform {
            duration: mono.len() as f64 / f64::from(sample_rate.max(1)),
            peaks,
            speech,
        }
    }

    /// Length in seconds.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Speech segments as `(start, end)` seconds.
    pub fn speech_segments(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        let mut start = None;
        for (i, &s) in self
            .speech
            .iter()
            .chain(std::iter::once(&false))
            .enumerate()
        {
            match (s, start) {
                (true, None) => start = Some(i),
                (false, Some(b)) => {
                    out.push((
                        b as f64 * BUCKET_SECONDS,
                        (i as f64 * BUCKET_SECONDS).min(self.duration),
                    ));
                    start = None;
                }
                _ => {}
            }
        }
        out
    }

    /// `n` columns covering `t0..t1` seconds (empty beyond the end of the audio).
    pub fn columns(&self, t0: f64, t1: f64, n: usize) -> Vec<Column> {
        let empty = Column {
            min: 0.0,
            max: 0.0,
            speech: false,
        };
        let span = (t1 - t0) / n.max(1) as f64;
        (0..n)
            .map(|i| {
                let a = ((t0 + i as f64 * span) / BUCKET_SECONDS).floor().max(0.0) as usize;
                let b = (((t0 + (i + 1) as f64 * span) / BUCKET_SECONDS).ceil() as usize)
                    .max(a + 1)
                    .min(self.peaks.len());
                if a >= b {
                    return empty;
                }
                self.peaks[a..b]
                    .iter()
                    .zip(&self.speech[a..b])
                    .fold(empty, |c, (&(lo, hi), &s)| Column {
                        min: c.min.min(lo),
                        max: c.max.max(hi),
                        speech: c.speech || s,
                    })
            })
            .collect()
    }
}

/// Set to `to` every run of `value` shorter than `max_len` that has a neighbour on both sides
/// (`bridge`) or anywhere (`!bridge`).
fn set_short_runs(marks: &mut [bool], value: bool, max_len: usize, bridge: bool) {
    let mut i = 0;
    while i < marks.len() {
        if marks[i] != value {
            i += 1;
            continue;
        }
        let start = i;
        while i < marks.len() && marks[i] == value {
            i += 1;
        }
        let inside = start > 0 && i < marks.len();
        if i - start < max_len && (inside || !bridge) {
            marks[start..i].iter_mut().for_each(|m| *m = !value);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(seconds: f64, amplitude: f32, rate: u32) -> Vec<f32> {
        let n = (seconds * f64::from(rate)) as usize;
        (0..n).map(|i| amplitude * (i as f32 * 0.3).sin()).collect()
    }

    fn signal(parts: &[(f64, f32)], rate: u32) -> Vec<f32> {
        parts.iter().flat_map(|&(s, a)| tone(s, a, rate)).collect()
    }

    #[test]
    fn speech_is_marked_where_the_signal_is_loud() {
        let rate = 16_000;
        let mono = signal(
            &[
                (0.5, 0.0),
                (1.0, 0.5),
                (0.5, 0.0005),
                (0.4, 0.2),
                (0.6, 0.0),
            ],
            rate,
        );
        let w = Waveform::new(&mono, rate);
        assert!((w.duration() - 3.0).abs() < 1e-9);
        let segs = w.speech_segments();
        assert_eq!(segs.len(), 2, "{segs:?}");
        assert!(
            (segs[0].0 - 0.5).abs() <= 0.011 && (segs[0].1 - 1.5).abs() <= 0.011,
            "{segs:?}"
        );
        assert!(
            (segs[1].0 - 2.0).abs() <= 0.011 && (segs[1].1 - 2.4).abs() <= 0.011,
            "{segs:?}"
        );
    }

    #[test]
    fn short_pauses_are_bridged_and_clicks_dropped() {
        let rate = 8_000;
        let mono = signal(
            &[
                (0.3, 0.0),
                (0.3, 0.5),
                (0.1, 0.0),
                (0.3, 0.5),
                (0.5, 0.0),
                (0.02, 0.5),
                (0.5, 0.0),
            ],
            rate,
        );
        let segs = Waveform::new(&mono, rate).speech_segments();
        assert_eq!(segs.len(), 1, "{segs:?}");
        assert!(
            (segs[0].0 - 0.3).abs() <= 0.011 && (segs[0].1 - 1.0).abs() <= 0.011,
            "{segs:?}"
        );
    }

    #[test]
    fn silence_has_no_speech() {
        let w = Waveform::new(&vec![0.0; 8_000], 8_000);
        assert!(w.speech_segments().is_empty());
        let hiss = Waveform::new(&tone(1.0, 0.0005, 8_000), 8_000);
        assert!(hiss.speech_segments().is_empty());
    }

    #[test]
    fn reads_the_speech_fixture_and_finds_speech_in_it() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/english_8k_mono.wav"
        );
        let track = AudioTrack::from_path(path).unwrap();
        // SOURCES.md: 16-bit mono 8 kHz, 34 122 samples.
        assert_eq!(
            (track.sample_rate, track.channels, track.samples.len()),
            (8_000, 1, 34_122)
        );
        assert!((track.duration() - 34_122.0 / 8_000.0).abs() < 1e-12);
        assert!(track.samples.iter().all(|s| (-1.0..1.0).contains(s)));
        // The same rule computed independently in Python (wave module, 10 ms buckets, level around
        // the bucket mean): noise floor −51.7 dB, peak −7.9 dB, speech from bucket 45 to bucket 292
        // with no gap over 0.14 s; the last 1.3 s are a DC step, not speech.
        let segs = track.waveform.speech_segments();
        assert_eq!(segs.len(), 1, "{segs:?}");
        assert!(
            (segs[0].0 - 0.45).abs() < 1e-9 && (segs[0].1 - 2.93).abs() < 1e-9,
            "{segs:?}"
        );
    }

    #[test]
    fn a_file_that_is_not_a_wav_is_named_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.wav");
        std::fs::write(&path, "not audio").unwrap();
        let err = AudioTrack::from_path(&path).unwrap_err().to_string();
        assert!(
            err.starts_with(&format!("{}: cannot read the WAV:", path.display())),
            "{err}"
        );
    }

    #[test]
    fn columns_cover_the_requested_span() {
        let rate = 1_000;
        let mono = signal(&[(1.0, 0.0), (1.0, 0.8)], rate);
        let w = Waveform::new(&mono, rate);
        let cols = w.columns(0.0, 4.0, 4);
        assert_eq!(cols.len(), 4);
        assert_eq!(
            (cols[0].min, cols[0].max, cols[0].speech),
            (0.0, 0.0, false)
        );
        assert!(cols[1].max > 0.75 && cols[1].min < -0.75 && cols[1].speech);
        assert_eq!((cols[2].max, cols[3].max), (0.0, 0.0), "beyond the audio");
    }
}
