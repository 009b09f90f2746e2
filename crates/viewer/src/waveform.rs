//! The `--audio` track: decoding the WAV, its waveform envelope and where speech is (as
//! [`audio::SpeechAnalysis`] finds it: the detector `synth` and the motion checks follow too).

use std::path::{Path, PathBuf};

use crate::Error;

/// Length of one envelope bucket in seconds.
const BUCKET_SECONDS: f64 = 0.01;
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
        let waveform =
            Waveform::new(&mono, spec.sample_rate).map_err(|source| Error::Analysis {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(AudioTrack {
            path: path.to_path_buf(),
            sample_rate: spec.sample_rate,
            channels: spec.channels,
            waveform,
            samples,
        })
    }

    /// A mono signal (full scale ±1) that did not come from a file, e.g. the audio a live source
    /// has delivered so far; `label` names it. Its waveform has the envelope only, no speech
    /// marks: the live window rebuilds it many times a second, and the speech analysis of 20 s
    /// takes longer than that allows.
    pub fn from_mono(label: PathBuf, mono: Vec<f32>, sample_rate: u32) -> AudioTrack {
        AudioTrack {
            path: label,
            sample_rate,
            channels: 1,
            waveform: Waveform::envelope(&mono, sample_rate),
            samples: mono,
        }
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

/// Min/max envelope per 10 ms bucket and a speech/non-speech mark per bucket from
/// [`audio::SpeechAnalysis`] (its frames are 10 ms too): relative to the recording's own noise
/// floor, voiced, short gaps bridged, so breath, noise bursts and a steady hum are not speech.
#[derive(Debug, Clone, PartialEq)]
pub struct Waveform {
    duration: f64,
    peaks: Vec<(f32, f32)>,
    speech: Vec<bool>,
}

impl Waveform {
    /// Envelope and speech activity of mono samples in −1..1 at `sample_rate`.
    pub fn new(mono: &[f32], sample_rate: u32) -> Result<Waveform, audio::AudioError> {
        let mut waveform = Waveform::envelope(mono, sample_rate);
        let int16: Vec<f64> = mono.iter().map(|&s| f64::from(s) * 32768.0).collect();
        let analysis = audio::SpeechAnalysis::analyse(&int16, sample_rate)?;
        waveform.speech = analysis.speech_at(1.0 / BUCKET_SECONDS, waveform.peaks.len());
        Ok(waveform)
    }

    /// The envelope alone: no bucket is marked as speech.
    pub fn envelope(mono: &[f32], sample_rate: u32) -> Waveform {
        let bucket_len = ((f64::from(sample_rate) * BUCKET_SECONDS).round() as usize).max(1);
        let peaks: Vec<(f32, f32)> = mono
            .chunks(bucket_len)
            .map(|chunk| {
                chunk
                    .iter()
                    .fold((0.0f32, 0.0f32), |(lo, hi), &s| (lo.min(s), hi.max(s)))
            })
            .collect();
        Waveform {
            duration: mono.len() as f64 / f64::from(sample_rate.max(1)),
            speech: vec![false; peaks.len()],
            peaks,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A vowel-like buzz (150 Hz square wave) of `amplitude` for `seconds`, or silence at 0.
    fn buzz(seconds: f64, amplitude: f32, rate: u32) -> Vec<f32> {
        let n = (seconds * f64::from(rate)) as usize;
        (0..n)
            .map(|i| {
                let phase = (i as f64 * 150.0 / f64::from(rate)).fract();
                if phase < 0.5 { amplitude } else { -amplitude }
            })
            .collect()
    }

    fn signal(parts: &[(f64, f32)], rate: u32) -> Vec<f32> {
        parts.iter().flat_map(|&(s, a)| buzz(s, a, rate)).collect()
    }

    fn near(a: f64, b: f64) -> bool {
        (a - b).abs() <= 0.04
    }

    #[test]
    fn speech_is_marked_where_the_voice_is() {
        let rate = 16_000;
        let mono = signal(
            &[(0.5, 0.0), (1.0, 0.5), (0.5, 0.0), (0.4, 0.2), (0.6, 0.0)],
            rate,
        );
        let w = Waveform::new(&mono, rate).unwrap();
        assert!((w.duration() - 3.0).abs() < 1e-9);
        let segs = w.speech_segments();
        assert_eq!(segs.len(), 2, "{segs:?}");
        assert!(near(segs[0].0, 0.5) && near(segs[0].1, 1.5), "{segs:?}");
        assert!(near(segs[1].0, 2.0) && near(segs[1].1, 2.4), "{segs:?}");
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
        let segs = Waveform::new(&mono, rate).unwrap().speech_segments();
        assert_eq!(segs.len(), 1, "{segs:?}");
        assert!(near(segs[0].0, 0.3) && near(segs[0].1, 1.0), "{segs:?}");
    }

    #[test]
    fn silence_and_a_steady_hiss_have_no_speech() {
        let w = Waveform::new(&vec![0.0; 8_000], 8_000).unwrap();
        assert!(w.speech_segments().is_empty());
        let mut state = 1u32;
        let hiss: Vec<f32> = (0..3 * 8_000)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                0.05 * ((state >> 8) as f32 / (1u32 << 24) as f32 - 0.5)
            })
            .collect();
        assert!(
            Waveform::new(&hiss, 8_000)
                .unwrap()
                .speech_segments()
                .is_empty()
        );
    }

    #[test]
    fn reads_the_speech_fixture_and_marks_what_the_audio_crate_finds() {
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
        // The same marks as the audio crate's analysis of the file as `generate` reads it.
        let wav = audio::Wav::read(path).unwrap();
        let analysis = audio::SpeechAnalysis::analyse(&wav.samples, wav.sample_rate).unwrap();
        let expected: Vec<(f64, f64)> = analysis
            .segments()
            .iter()
            .map(|&(a, b)| (a as f64 / 100.0, (b as f64 / 100.0).min(track.duration())))
            .collect();
        let segs = track.waveform.speech_segments();
        assert_eq!(segs.len(), expected.len(), "{segs:?} vs {expected:?}");
        for (s, e) in segs.iter().zip(&expected) {
            assert!(
                (s.0 - e.0).abs() < 1e-9 && (s.1 - e.1).abs() < 1e-9,
                "{segs:?} vs {expected:?}"
            );
        }
        // The words start after 0.4 s of room noise; the last 1.3 s are a DC step, not speech.
        assert!(
            !segs.is_empty() && segs[0].0 > 0.3 && segs[0].0 < 0.6,
            "{segs:?}"
        );
        assert!(segs.last().unwrap().1 < 3.1, "{segs:?}");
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
        let rate = 8_000;
        let mono = signal(&[(1.2, 0.0), (0.8, 0.8)], rate);
        let w = Waveform::new(&mono, rate).unwrap();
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
