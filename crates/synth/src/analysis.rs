//! What the gestures follow in the audio: a loudness envelope at the motion frame rate, speech activity
//! with pauses bridged, and syllable-like energy onsets with their strength.

/// Loudness and events of one recording, one value per motion frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeechEnvelope {
    /// Frames per second of every per-frame vector.
    pub fps: f64,
    /// Loudness in [0, 1]: 0 at the recording's noise floor, 1 at its loud peaks.
    pub loudness: Vec<f64>,
    /// Whether the frame is inside speech (short gaps between words bridged).
    pub active: Vec<bool>,
    /// Energy onsets (syllable or word starts) in time order.
    pub onsets: Vec<Onset>,
}

/// One energy onset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Onset {
    /// Frame of the onset.
    pub frame: usize,
    /// Peak loudness of the syllable that starts here, in [0, 1].
    pub strength: f64,
    /// Seconds of silence before it (0 inside a phrase); long ones mark phrase starts.
    pub pause_before: f64,
}

/// Full scale of the int16-scale samples.
const FULL_SCALE: f64 = 32768.0;
/// Window of the RMS measure around each frame centre, seconds (a bit longer than a pitch period of low voices).
const WINDOW_S: f64 = 0.040;
/// Loudness below this (dBFS) is silence whatever the recording's own range.
const ABSOLUTE_GATE_DB: f64 = -60.0;
/// A recording whose loud frames are not this far above its floor holds no speech (steady noise or a tone).
const MIN_RANGE_DB: f64 = 9.0;
/// The band whose energy is measured, Hz: voicing and the first two formants, below most hiss.
const BAND_HZ: (f64, f64) = (100.0, 4000.0);
/// Fraction of the floor-to-peak range above which a frame counts as voiced.
const VOICED_FRACTION: f64 = 0.35;
/// Gaps of unvoiced frames shorter than this stay inside speech (stop closures, short word gaps).
const BRIDGE_S: f64 = 0.30;
/// Voiced stretches shorter than this are clicks, not speech.
const MIN_SPEECH_S: f64 = 0.08;
/// Two onsets are at least this far apart (English runs at about 4–5 syllables a second).
const MIN_ONSET_GAP_S: f64 = 0.16;
/// Rise of the smoothed level over [`RISE_S`] that makes an onset, dB.
const ONSET_RISE_DB: f64 = 4.0;
/// Span over which the rise is measured, seconds.
const RISE_S: f64 = 0.05;

impl SpeechEnvelope {
    /// Analyse mono samples on the int16 scale (full scale ±32768, as [`audio::Wav`] holds them) at
    /// `sample_rate` Hz into `num_frames` frames at `fps`.
    pub fn analyse(
        samples: &[f64],
        sample_rate: u32,
        fps: f64,
        num_frames: usize,
    ) -> SpeechEnvelope {
        let level = level_db(samples, sample_rate, fps, num_frames);
        let (floor, peak) = (percentile(&level, 0.10), percentile(&level, 0.98));
        let range = peak - floor;
        let speech_possible = range >= MIN_RANGE_DB && peak > ABSOLUTE_GATE_DB;
        let threshold = (floor + VOICED_FRACTION * range).max(ABSOLUTE_GATE_DB);

        let loudness: Vec<f64> = level
            .iter()
            .map(|&l| {
                if speech_possible {
                    ((l - floor) / range).clamp(0.0, 1.0)
                } else {
                    0.0
                }
            })
            .collect();
        let voiced: Vec<bool> = level
            .iter()
            .map(|&l| speech_possible && l > threshold)
            .collect();
        let active = bridge(&voiced, frames(BRIDGE_S, fps), frames(MIN_SPEECH_S, fps));
        let onsets = find_onsets(&level, &loudness, &active, fps);
        SpeechEnvelope {
            fps,
            loudness,
            active,
            onsets,
        }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.loudness.len()
    }

    /// True for a zero-length recording.
    pub fn is_empty(&self) -> bool {
        self.loudness.is_empty()
    }
}

fn frames(seconds: f64, fps: f64) -> usize {
    (seconds * fps).round().max(1.0) as usize
}

/// RMS level in dBFS around each frame centre, of the signal band-passed to the speech band
/// ([`BAND_HZ`]) so that rumble, hum and hiss weigh little whatever the sample rate.
fn level_db(samples: &[f64], sample_rate: u32, fps: f64, num_frames: usize) -> Vec<f64> {
    let sr = f64::from(sample_rate);
    let half = ((WINDOW_S * sr) / 2.0).round().max(1.0) as usize;
    let mut high = Biquad::high_pass(BAND_HZ.0, sr);
    let mut low = (BAND_HZ.1 < 0.45 * sr).then(|| Biquad::low_pass(BAND_HZ.1, sr));
    // Prefix sums of the squared band signal: every window is then O(1).
    let mut prefix = Vec::with_capacity(samples.len() + 1);
    prefix.push(0.0f64);
    let mut acc = 0.0f64;
    for &s in samples {
        // A float WAV may hold NaN or infinities: they carry no loudness.
        let x = if s.is_finite() { s / FULL_SCALE } else { 0.0 };
        let mut e = high.step(x);
        if let Some(low) = &mut low {
            e = low.step(e);
        }
        acc += e * e;
        prefix.push(acc);
    }
    (0..num_frames)
        .map(|i| {
            let centre = ((i as f64 + 0.5) / fps * sr) as usize;
            let lo = centre.saturating_sub(half).min(samples.len());
            let hi = (centre + half).min(samples.len());
            if hi <= lo {
                return -120.0;
            }
            let mean_sq = (prefix[hi] - prefix[lo]) / (hi - lo) as f64;
            10.0 * (mean_sq + 1e-12).log10()
        })
        .collect()
}

/// A second-order Butterworth section (RBJ audio-EQ cookbook), direct form I.
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl Biquad {
    fn high_pass(cutoff: f64, sample_rate: f64) -> Biquad {
        Biquad::new(cutoff, sample_rate, true)
    }

    fn low_pass(cutoff: f64, sample_rate: f64) -> Biquad {
        Biquad::new(cutoff, sample_rate, false)
    }

    fn new(cutoff: f64, sample_rate: f64, high: bool) -> Biquad {
        let w0 = std::f64::consts::TAU * cutoff / sample_rate;
        let alpha = w0.sin() / (2.0 * std::f64::consts::FRAC_1_SQRT_2);
        let cos = w0.cos();
        let a0 = 1.0 + alpha;
        let (b0, b1) = if high {
            ((1.0 + cos) / 2.0, -(1.0 + cos))
        } else {
            ((1.0 - cos) / 2.0, 1.0 - cos)
        };
        Biquad {
            b: [b0 / a0, b1 / a0, b0 / a0],
            a: [-2.0 * cos / a0, (1.0 - alpha) / a0],
            x: [0.0; 2],
            y: [0.0; 2],
        }
    }

    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// The `q`-quantile (nearest rank) of `values`; −120 dB for an empty slice.
fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return -120.0;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[rank]
}

/// Close gaps shorter than `max_gap` frames, then drop runs shorter than `min_run` frames.
fn bridge(voiced: &[bool], max_gap: usize, min_run: usize) -> Vec<bool> {
    let mut out = voiced.to_vec();
    let runs = |v: &[bool], value: bool| -> Vec<(usize, usize)> {
        let mut runs = Vec::new();
        let mut i = 0;
        while i < v.len() {
            if v[i] == value {
                let start = i;
                while i < v.len() && v[i] == value {
                    i += 1;
                }
                runs.push((start, i));
            } else {
                i += 1;
            }
        }
        runs
    };
    for (start, end) in runs(&out.clone(), false) {
        let inner = start > 0 && end < out.len();
        if inner && end - start < max_gap {
            out[start..end].fill(true);
        }
    }
    for (start, end) in runs(&out.clone(), true) {
        if end - start < min_run {
            out[start..end].fill(false);
        }
    }
    out
}

/// Onsets: frames inside speech where the smoothed level rises by [`ONSET_RISE_DB`] within [`RISE_S`],
/// at the steepest point of the rise, at least [`MIN_ONSET_GAP_S`] apart.
fn find_onsets(level: &[f64], loudness: &[f64], active: &[bool], fps: f64) -> Vec<Onset> {
    let n = level.len();
    let smooth: Vec<f64> = (0..n)
        .map(|i| {
            let lo = i.saturating_sub(1);
            let hi = (i + 2).min(n);
            level[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect();
    let lag = frames(RISE_S, fps);
    let rise: Vec<f64> = (0..n)
        .map(|i| {
            if i >= lag {
                smooth[i] - smooth[i - lag]
            } else {
                0.0
            }
        })
        .collect();
    let min_gap = frames(MIN_ONSET_GAP_S, fps);
    let peak_span = frames(0.12, fps);

    let mut onsets: Vec<Onset> = Vec::new();
    let mut silent_since: Option<usize> = Some(0);
    let mut i = 1;
    while i + 1 < n {
        if !active[i] {
            silent_since.get_or_insert(i);
            i += 1;
            continue;
        }
        let is_peak = rise[i] >= ONSET_RISE_DB && rise[i] >= rise[i - 1] && rise[i] > rise[i + 1];
        let far_enough = onsets.last().is_none_or(|o| i - o.frame >= min_gap);
        if is_peak && far_enough {
            let strength = loudness[i..(i + peak_span).min(n)]
                .iter()
                .copied()
                .fold(0.0, f64::max);
            let pause_before = silent_since.take().map_or(0.0, |s| (i - s) as f64 / fps);
            onsets.push(Onset {
                frame: i,
                strength,
                pause_before,
            });
        }
        if active[i] && onsets.last().is_some_and(|o| o.frame <= i) {
            silent_since = None;
        }
        i += 1;
    }
    onsets
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_filters_pass_speech_and_cut_rumble_and_hiss() {
        let sr = 44_100.0;
        let gain = |f: f64| {
            let mut band = (
                Biquad::high_pass(BAND_HZ.0, sr),
                Biquad::low_pass(BAND_HZ.1, sr),
            );
            let n = 44_100;
            let out: Vec<f64> = (0..n)
                .map(|i| {
                    band.1.step(
                        band.0
                            .step((std::f64::consts::TAU * f * i as f64 / sr).sin()),
                    )
                })
                .collect();
            let rms = (out[n / 2..].iter().map(|v| v * v).sum::<f64>() / (n / 2) as f64).sqrt();
            20.0 * (rms * std::f64::consts::SQRT_2).log10()
        };
        // Butterworth: −3 dB at each cutoff, flat in between, −12 dB per octave outside.
        assert!(gain(1000.0).abs() < 0.5, "{}", gain(1000.0));
        assert!((gain(100.0) + 3.0).abs() < 0.5, "{}", gain(100.0));
        assert!((gain(4000.0) + 3.0).abs() < 0.6, "{}", gain(4000.0));
        assert!(
            gain(25.0) < -20.0 && gain(16_000.0) < -20.0,
            "{} {}",
            gain(25.0),
            gain(16_000.0)
        );
    }

    /// Syllable-like bursts: a 150 Hz buzz gated at `rate` Hz for `seconds`, peak `amp` of full scale.
    fn bursts(sr: u32, seconds: f64, rate: f64, amp: f64) -> Vec<f64> {
        let n = (seconds * f64::from(sr)) as usize;
        (0..n)
            .map(|i| {
                let t = i as f64 / f64::from(sr);
                let gate = if (t * rate).fract() < 0.6 { 1.0 } else { 0.0 };
                32768.0 * amp * gate * (2.0 * std::f64::consts::PI * 150.0 * t).sin()
            })
            .collect()
    }

    #[test]
    fn digital_silence_has_no_activity_and_no_onsets() {
        let env = SpeechEnvelope::analyse(&vec![0.0; 44_100 * 2], 44_100, 60.0, 120);
        assert!(env.active.iter().all(|a| !a));
        assert!(env.onsets.is_empty());
        assert!(env.loudness.iter().all(|&l| l == 0.0));
    }

    #[test]
    fn bursts_after_silence_give_one_onset_per_syllable_and_a_phrase_start() {
        let sr = 16_000;
        let mut x = vec![0.0; sr as usize]; // 1 s of silence
        x.extend(bursts(sr, 2.0, 4.0, 0.5)); // 8 syllables at 4 Hz
        x.extend(vec![0.0; sr as usize]);
        let frames = 4 * 60;
        let env = SpeechEnvelope::analyse(&x, sr, 60.0, frames);
        assert_eq!(env.onsets.len(), 8, "{:?}", env.onsets);
        let first = env.onsets[0];
        assert!((first.frame as f64 / 60.0 - 1.0).abs() < 0.05, "{first:?}");
        assert!(first.pause_before > 0.9, "{first:?}");
        assert!(env.onsets[1..].iter().all(|o| o.pause_before == 0.0));
        assert!(env.onsets.iter().all(|o| o.strength > 0.8));
        // The 0.1 s gaps between syllables are bridged; the surrounding silence is not speech.
        assert!(env.active[70..175].iter().all(|&a| a));
        assert!(env.active[..55].iter().all(|&a| !a));
        assert!(env.active[190..].iter().all(|&a| !a));
    }

    #[test]
    fn steady_noise_alone_is_not_speech() {
        let mut r = crate::rng::Rng::new(3);
        let x: Vec<f64> = (0..44_100).map(|_| r.range(-3000.0, 3000.0)).collect();
        let env = SpeechEnvelope::analyse(&x, 44_100, 60.0, 60);
        assert!(env.active.iter().all(|a| !a));
        assert!(env.onsets.is_empty());
    }
}
