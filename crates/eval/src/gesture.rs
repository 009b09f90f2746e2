//! Does the motion gesture like a person talking? The measures of the issue "The shipped model must
//! gesture on real human speech", on hips-relative joint positions at 20 fps of a Trinity skeleton:
//! wrist speed in speech vs pauses, elbow-angle SD, wrist range and how the wrist motion spreads
//! over frequencies.
//!
//! ```
//! use eval::gesture::{gesture_stats, speech_mask, summarise};
//! let motion = bvh::features::trinity_template(); // one still frame…
//! let still = motion.with_motion(0.05, motion.frame(0).repeat(40)).unwrap(); // …held for 2 s
//! let speech = speech_mask(&[(0.5, 1.5)], 40, 20.0, 0.25);
//! let stats = gesture_stats(&still, &speech, 20.0, "still.bvh").unwrap();
//! assert_eq!((stats.speech_speed, stats.elbow_sd_deg, stats.wrist_range_cm), (0.0, 0.0, 0.0));
//! assert_eq!(summarise(&[stats]).unwrap().seconds, 2.0);
//! ```

use std::borrow::Cow;

use bvh::Bvh;
use realfft::RealFftPlanner;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::stats::{MeanStd, weighted_mean};

/// The frame rate every measure runs at (the model's output rate).
pub const FPS: u32 = 20;
/// Lowest frequency of the spectrum measures, Hz.
pub const MIN_HZ: f64 = 0.1;
/// Highest frequency of the spectrum measures, Hz.
pub const MAX_HZ: f64 = 5.0;
/// Width of the frequency band of [`GestureStats::max_band_share`], Hz.
pub const BAND_HZ: f64 = 0.2;
/// Step of the common frequency grid the clips' spectra are pooled on, Hz.
pub const POOL_STEP_HZ: f64 = 0.01;

/// Shoulder, elbow and wrist joints of the two arms of the Trinity skeleton.
const ARMS: [[&str; 3]; 2] = [
    ["RightArm", "RightForeArm", "RightHand"],
    ["LeftArm", "LeftForeArm", "LeftHand"],
];
/// Slack of the frequency comparisons: bin frequencies are multiples of a float step.
const HZ_EPS: f64 = 1e-9;

/// The measures of one clip. A measure with nothing to measure (no pause frames, a wrist that never
/// moves) is NaN.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GestureStats {
    /// Length of the motion at 20 fps, seconds.
    pub seconds: f64,
    /// Time of the motion labelled speech, seconds.
    pub speech_seconds: f64,
    /// Mean wrist speed over speech frames, both wrists, cm/s.
    pub speech_speed: f64,
    /// Mean wrist speed over pause frames, both wrists, cm/s.
    pub pause_speed: f64,
    /// `speech_speed / pause_speed` (infinite when the wrists rest in every pause).
    pub speed_ratio: f64,
    /// Standard deviation over frames of the elbow angle, mean of the two arms, degrees.
    pub elbow_sd_deg: f64,
    /// 95th − 5th percentile of the wrist position on its widest axis, mean of the two wrists, cm.
    pub wrist_range_cm: f64,
    /// Frequency of the largest power of the wrist positions in 0.1–5 Hz.
    pub dominant_hz: f64,
    /// Largest fraction of the wrist-speed power in 0.1–5 Hz that one 0.2 Hz band holds.
    pub max_band_share: f64,
    /// The wrist-position spectrum, kept for [`summarise`] to pool.
    #[serde(skip)]
    position_spectrum: Spectrum,
    /// The wrist-speed spectrum, kept for [`summarise`] to pool.
    #[serde(skip)]
    speed_spectrum: Spectrum,
}

/// The measures of a set of clips: each measure's mean over the clips weighted by their duration,
/// and the spectrum measures of the clips' pooled spectra.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GestureSummary {
    /// Number of clips.
    pub clips: usize,
    /// Total length, seconds.
    pub seconds: f64,
    /// Total time labelled speech, seconds.
    pub speech_seconds: f64,
    /// Mean wrist speed over the speech frames of all clips (clips weighted by speech time), cm/s.
    pub speech_speed: f64,
    /// Mean wrist speed over the pause frames of all clips (clips weighted by pause time), cm/s.
    pub pause_speed: f64,
    /// `speech_speed / pause_speed` of the summary (not a mean of the clips' ratios, which one clip
    /// without pause motion would make infinite).
    pub speed_ratio: f64,
    /// Duration-weighted mean elbow-angle SD, degrees.
    pub elbow_sd_deg: f64,
    /// Duration-weighted mean wrist range, cm.
    pub wrist_range_cm: f64,
    /// Duration-weighted mean of the clips' dominant frequencies, Hz.
    pub dominant_hz: f64,
    /// Duration-weighted mean of the clips' largest band shares.
    pub max_band_share: f64,
    /// Dominant frequency of the pooled wrist-position spectrum, Hz.
    pub pooled_dominant_hz: f64,
    /// Largest 0.2 Hz band share of the pooled wrist-speed spectrum.
    pub pooled_max_band_share: f64,
}

/// A one-sided power spectrum: `power[k]` at `k · step` Hz.
#[derive(Debug, Clone, PartialEq)]
struct Spectrum {
    step: f64,
    power: Vec<f64>,
}

/// The measures of one clip: `motion` on the Trinity skeleton at 20 fps or a whole multiple of it
/// (then every k-th frame is kept, as [`bvh::features::downsample`]), `speech` a per-frame speech
/// label at `speech_fps` (a motion frame takes the label at its time; frames past its end are
/// pauses). `what` names the clip in errors.
///
/// A frame's wrist speed is `|p[t] − p[t−1]| · fps` with the label of frame t; the elbow angle is
/// the angle between the upper arm (shoulder → elbow) and the forearm (elbow → wrist); the spectra
/// are periodograms (mean removed, symmetric Hann window, `|DFT|²`) summed over both wrists (and
/// the three axes for positions).
pub fn gesture_stats(
    motion: &Bvh,
    speech: &[bool],
    speech_fps: f64,
    what: &str,
) -> Result<GestureStats> {
    if !(speech_fps.is_finite() && speech_fps > 0.0) {
        return Err(Error::Shape(format!(
            "{what}: the speech labels' frame rate must be positive, got {speech_fps}"
        )));
    }
    let motion = at_measure_rate(motion, what)?;
    let fps = f64::from(FPS);
    let n = motion.num_frames();
    // the speed spectrum needs a bin at or below MAX_HZ: n − 1 ≥ fps / MAX_HZ speeds
    let needed = (fps / MAX_HZ).ceil() as usize + 1;
    if n < needed {
        return Err(Error::TooShort {
            what: what.to_string(),
            frames: n,
            needed,
        });
    }
    let joint = |name: &str| {
        motion.joint_index(name).ok_or_else(|| Error::MissingJoint {
            what: what.to_string(),
            name: name.to_string(),
        })
    };
    let hips = joint("Hips")?;
    let arms = ARMS
        .iter()
        .map(|names| Ok([joint(names[0])?, joint(names[1])?, joint(names[2])?]))
        .collect::<Result<Vec<_>>>()?;
    let positions = motion.world_positions();
    // (arm, segment point, frame) → hips-relative position
    let track = |j: usize| -> Vec<[f64; 3]> {
        (0..n)
            .map(|t| {
                let f = positions.frame(t);
                [0, 1, 2].map(|k| f[j][k] - f[hips][k])
            })
            .collect()
    };
    let arms: Vec<[Vec<[f64; 3]>; 3]> = arms.iter().map(|a| a.map(track)).collect();

    let labels: Vec<bool> = (0..n)
        .map(|t| {
            // the small slack keeps t / fps · speech_fps on its own frame when the rates agree
            let i = (t as f64 / fps * speech_fps + 1e-9).floor() as usize;
            speech.get(i).copied().unwrap_or(false)
        })
        .collect();
    let speech_frames = labels.iter().filter(|&&s| s).count();

    let speeds: Vec<Vec<f64>> = arms
        .iter()
        .map(|[_, _, wrist]| {
            wrist
                .windows(2)
                .map(|w| distance(w[0], w[1]) * fps)
                .collect()
        })
        .collect();
    let mean_speed = |want: bool| {
        let picked: Vec<f64> = speeds
            .iter()
            .flat_map(|s| s.iter().zip(&labels[1..]).filter(|(_, l)| **l == want))
            .map(|(v, _)| *v)
            .collect();
        MeanStd::of(&picked).map_or(f64::NAN, |m| m.mean)
    };
    let (speech_speed, pause_speed) = (mean_speed(true), mean_speed(false));

    let elbow_sd_deg = mean(arms.iter().map(|[shoulder, elbow, wrist]| {
        let angles: Vec<f64> = (0..n)
            .map(|t| {
                let upper = sub(elbow[t], shoulder[t]);
                let fore = sub(wrist[t], elbow[t]);
                let sine = norm(cross(upper, fore));
                sine.atan2(dot(upper, fore)).to_degrees()
            })
            .collect();
        MeanStd::of(&angles).map_or(f64::NAN, |m| m.std)
    }));

    let wrist_range_cm = mean(arms.iter().map(|[_, _, wrist]| {
        (0..3)
            .map(|k| {
                let mut axis: Vec<f64> = wrist.iter().map(|p| p[k]).collect();
                axis.sort_by(f64::total_cmp);
                percentile(&axis, 0.95) - percentile(&axis, 0.05)
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }));

    let axes: Vec<Vec<f64>> = arms
        .iter()
        .flat_map(|[_, _, wrist]| (0..3).map(|k| wrist.iter().map(|p| p[k]).collect()))
        .collect();
    let position = power_spectrum(&axes, fps);
    let speed = power_spectrum(&speeds, fps);

    Ok(GestureStats {
        seconds: n as f64 / fps,
        speech_seconds: speech_frames as f64 / fps,
        speech_speed,
        pause_speed,
        speed_ratio: speech_speed / pause_speed,
        elbow_sd_deg,
        wrist_range_cm,
        dominant_hz: position.peak_hz(),
        max_band_share: speed.max_band_share(),
        position_spectrum: position,
        speed_spectrum: speed,
    })
}

/// The measures of a set of clips; `None` for no clip. Clips are weighted by their duration; for
/// the pooled measures each clip's spectrum is interpolated (linearly) onto a 0.01 Hz grid and
/// scaled to unit power in 0.1–5 Hz, so that a clip weighs by its duration, not its loudness.
pub fn summarise(clips: &[GestureStats]) -> Option<GestureSummary> {
    if clips.is_empty() {
        return None;
    }
    // weighted mean over the clips where the measure is defined
    let weighted = |value: &dyn Fn(&GestureStats) -> f64, weight: &dyn Fn(&GestureStats) -> f64| {
        let (values, weights): (Vec<f64>, Vec<f64>) = clips
            .iter()
            .map(|c| (value(c), weight(c)))
            .filter(|(v, w)| !v.is_nan() && *w > 0.0)
            .unzip();
        weighted_mean(&values, &weights).unwrap_or(f64::NAN)
    };
    let by_duration = |c: &GestureStats| c.seconds;
    let speech_speed = weighted(&|c| c.speech_speed, &|c| c.speech_seconds);
    let pause_speed = weighted(&|c| c.pause_speed, &|c| c.seconds - c.speech_seconds);
    let pooled = |spectrum: &dyn Fn(&GestureStats) -> &Spectrum| {
        let grid_len = (MAX_HZ / POOL_STEP_HZ).round() as usize + 1;
        let mut pool = Spectrum {
            step: POOL_STEP_HZ,
            power: vec![0.0; grid_len],
        };
        for c in clips {
            let mut s = spectrum(c).resampled(POOL_STEP_HZ, grid_len);
            let total = s.in_range_total();
            if total > 0.0 {
                s.power.iter_mut().for_each(|p| *p *= c.seconds / total);
                pool.add(&s);
            }
        }
        pool
    };
    Some(GestureSummary {
        clips: clips.len(),
        seconds: clips.iter().map(|c| c.seconds).sum(),
        speech_seconds: clips.iter().map(|c| c.speech_seconds).sum(),
        speech_speed,
        pause_speed,
        speed_ratio: speech_speed / pause_speed,
        elbow_sd_deg: weighted(&|c| c.elbow_sd_deg, &by_duration),
        wrist_range_cm: weighted(&|c| c.wrist_range_cm, &by_duration),
        dominant_hz: weighted(&|c| c.dominant_hz, &by_duration),
        max_band_share: weighted(&|c| c.max_band_share, &by_duration),
        pooled_dominant_hz: pooled(&|c| &c.position_spectrum).peak_hz(),
        pooled_max_band_share: pooled(&|c| &c.speed_spectrum).max_band_share(),
    })
}

/// Per-frame speech labels of `num_frames` frames at `fps` from the time spans (seconds) of the
/// spoken words: a frame is speech when its time falls in a word, or in a gap between two words
/// shorter than `bridge_s`.
pub fn speech_mask(words: &[(f64, f64)], num_frames: usize, fps: f64, bridge_s: f64) -> Vec<bool> {
    let mut spans = words.to_vec();
    spans.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut merged: Vec<(f64, f64)> = Vec::with_capacity(spans.len());
    for (start, end) in spans {
        match merged.last_mut() {
            Some(last) if start - last.1 < bridge_s => last.1 = last.1.max(end),
            _ => merged.push((start, end)),
        }
    }
    (0..num_frames)
        .map(|t| {
            let time = t as f64 / fps;
            merged.iter().any(|&(s, e)| s <= time && time < e)
        })
        .collect()
}

/// `motion` at [`FPS`]: as it is, or every k-th frame of a k·20 fps motion.
fn at_measure_rate<'a>(motion: &'a Bvh, what: &str) -> Result<Cow<'a, Bvh>> {
    let fps = motion.fps().round_ties_even();
    if fps == f64::from(FPS) {
        return Ok(Cow::Borrowed(motion));
    }
    if fps < f64::from(FPS) || fps % f64::from(FPS) != 0.0 {
        return Err(Error::FrameRate {
            what: what.to_string(),
            fps: motion.fps(),
            target: FPS,
        });
    }
    Ok(Cow::Owned(bvh::features::downsample(motion, FPS)?))
}

impl Spectrum {
    /// Add another spectrum of the same bins.
    fn add(&mut self, other: &Spectrum) {
        for (p, q) in self.power.iter_mut().zip(&other.power) {
            *p += q;
        }
    }

    /// The bins `lo..hi` whose frequency lies in [`MIN_HZ`, `MAX_HZ`].
    fn range(&self) -> std::ops::Range<usize> {
        let lo = ((MIN_HZ - HZ_EPS) / self.step).ceil() as usize;
        let hi = (((MAX_HZ + HZ_EPS) / self.step).floor() as usize + 1).min(self.power.len());
        lo.min(hi)..hi
    }

    /// Total power in [`MIN_HZ`, `MAX_HZ`].
    fn in_range_total(&self) -> f64 {
        self.power[self.range()].iter().sum()
    }

    /// Frequency of the largest power in range; NaN when there is no power.
    fn peak_hz(&self) -> f64 {
        let range = self.range();
        let (best, power) =
            self.power[range.clone()]
                .iter()
                .enumerate()
                .fold(
                    (0, 0.0),
                    |acc, (i, &p)| if p > acc.1 { (i, p) } else { acc },
                );
        if power > 0.0 {
            (range.start + best) as f64 * self.step
        } else {
            f64::NAN
        }
    }

    /// Largest fraction of the in-range power in ⌈0.2 Hz / step⌉ consecutive bins; NaN when there
    /// is no power.
    fn max_band_share(&self) -> f64 {
        let bins = &self.power[self.range()];
        let total: f64 = bins.iter().sum();
        if total <= 0.0 {
            return f64::NAN;
        }
        let width = ((BAND_HZ / self.step - HZ_EPS).ceil() as usize).clamp(1, bins.len());
        let best = bins
            .windows(width)
            .map(|w| w.iter().sum::<f64>())
            .fold(0.0, f64::max);
        best / total
    }

    /// This spectrum at `len` bins `k · step` (linear interpolation between its own bins).
    fn resampled(&self, step: f64, len: usize) -> Spectrum {
        let last = self.power.len() - 1;
        let power = (0..len)
            .map(|k| {
                let x = k as f64 * step / self.step;
                let lo = (x.floor() as usize).min(last);
                let hi = (lo + 1).min(last);
                let frac = (x - lo as f64).clamp(0.0, 1.0);
                self.power[lo] + (self.power[hi] - self.power[lo]) * frac
            })
            .collect();
        Spectrum { step, power }
    }
}

/// The sum of the periodograms of equally long signals (at least two samples) at `fps`: `|DFT|²`
/// of each signal with its mean removed and a symmetric Hann window (`np.hanning`), bins
/// `0..=len/2`.
fn power_spectrum(signals: &[Vec<f64>], fps: f64) -> Spectrum {
    let len = signals[0].len();
    let window: Vec<f64> = (0..len)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / (len - 1) as f64).cos())
        .collect();
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(len);
    let mut output = fft.make_output_vec();
    let mut power = vec![0.0; output.len()];
    for signal in signals {
        let mean = signal.iter().sum::<f64>() / len as f64;
        let mut input: Vec<f64> = signal
            .iter()
            .zip(&window)
            .map(|(x, w)| (x - mean) * w)
            .collect();
        // The buffers have the planned lengths, so the transform cannot fail.
        fft.process(&mut input, &mut output)
            .expect("FFT buffers have the planned sizes");
        for (p, c) in power.iter_mut().zip(&output) {
            *p += c.norm_sqr();
        }
    }
    Spectrum {
        step: fps / len as f64,
        power,
    }
}

/// `np.percentile(sorted, 100·q)` with linear interpolation, of sorted values.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let x = q * (sorted.len() - 1) as f64;
    let lo = x.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (x - lo as f64)
}

/// Mean of the values (here: of the two arms).
fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let values: Vec<f64> = values.collect();
    MeanStd::of(&values).map_or(f64::NAN, |m| m.mean)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(sub(a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvh::Channel;
    use std::f64::consts::{PI, TAU};

    /// Length of the Trinity forearm (`OFFSET` of RightHand / LeftHand in the template asset), cm.
    const FOREARM_CM: f64 = 24.6504;

    /// A Trinity motion with every channel 0 but both elbows' Zrotation, `elbow_deg(t)` at frame t:
    /// the arms lie along ±x and the forearm turns in the xy plane, so the elbow angle is the
    /// channel value itself.
    fn elbow_motion(frames: usize, fps: f64, elbow_deg: impl Fn(usize) -> f64) -> Bvh {
        let template = bvh::features::trinity_template();
        let columns = ["RightForeArm", "LeftForeArm"].map(|name| {
            let joint = &template.joints()[template.joint_index(name).unwrap()];
            let z = joint.channels.iter().position(|&c| c == Channel::Zrotation);
            joint.first_channel + z.unwrap()
        });
        let c = template.num_channels();
        let mut motion = vec![0.0; frames * c];
        for t in 0..frames {
            for col in columns {
                motion[t * c + col] = elbow_deg(t);
            }
        }
        template.with_motion(1.0 / fps, motion).unwrap()
    }

    /// The measures with speech in the first of every two seconds.
    fn stats(motion: &Bvh) -> GestureStats {
        let frames = (motion.duration() * 20.0).ceil() as usize;
        let speech: Vec<bool> = (0..frames).map(|t| t % 40 < 20).collect();
        gesture_stats(motion, &speech, 20.0, "test").unwrap()
    }

    /// A forearm spinning at 90°/s ± 2π·b·cos(2π f τ) °/s: a wrist speed that is a pure sine.
    fn sine_speed_motion(seconds: usize, f: f64) -> Bvh {
        elbow_motion(seconds * 20, 20.0, |t| {
            let tau = t as f64 / 20.0;
            90.0 * tau + 10.0 * (TAU * f * tau).sin()
        })
    }

    #[test]
    fn elbow_sine_gives_amplitude_over_root_two_and_its_frequency() {
        // 20 s of 60° ± 20° at 0.5 Hz: whole periods, so the population SD is exactly A/√2
        let m = elbow_motion(400, 20.0, |t| {
            60.0 + 20.0 * (TAU * 0.5 * t as f64 / 20.0).sin()
        });
        let s = stats(&m);
        assert!((s.elbow_sd_deg - 20.0 / 2f64.sqrt()).abs() < 1e-9, "{s:?}");
        assert!((s.dominant_hz - 0.5).abs() < 1e-9, "{s:?}");
        assert_eq!(s.seconds, 20.0);
    }

    #[test]
    fn wrist_range_of_a_sampled_sine_is_its_percentile_span() {
        // sin θ = 0.4·sin(2π·0.5·t/20): the wrist's y is −L·0.4·sin(…) (right; +… left), 5 periods
        // of 40 samples. Sorted, sin(2πk/40) has 5 copies of −1 then 10 of −cos(π/20), so the
        // 5th percentile (index 0.05·199 = 9.95) is −cos(π/20), the 95th +cos(π/20).
        let m = elbow_motion(200, 20.0, |t| {
            (0.4 * (TAU * 0.5 * t as f64 / 20.0).sin())
                .asin()
                .to_degrees()
        });
        let expected = 2.0 * FOREARM_CM * 0.4 * (PI / 20.0).cos();
        let s = stats(&m);
        assert!(
            (s.wrist_range_cm - expected).abs() < 1e-9,
            "{s:?} vs {expected}"
        );
    }

    #[test]
    fn motion_only_in_speech_gives_an_infinite_speed_ratio() {
        // the elbows turn 1.5° a frame from frame 50 to 149, the speech frames
        let m = elbow_motion(200, 20.0, |t| 60.0 + 1.5 * (t.clamp(50, 149) - 50) as f64);
        let speech: Vec<bool> = (0..200).map(|t| (50..150).contains(&t)).collect();
        let s = gesture_stats(&m, &speech, 20.0, "test").unwrap();
        // 99 of the 100 speech frames move the wrist along a chord of 2·L·sin(0.75°) per frame
        let chord_speed = 2.0 * FOREARM_CM * 0.75f64.to_radians().sin() * 20.0;
        assert!((s.speech_speed - 0.99 * chord_speed).abs() < 1e-9, "{s:?}");
        assert_eq!(s.pause_speed, 0.0);
        assert_eq!(s.speed_ratio, f64::INFINITY);
        assert_eq!(s.speech_seconds, 5.0);
    }

    #[test]
    fn speech_labels_at_another_rate_are_mapped_by_time() {
        let m = elbow_motion(200, 20.0, |t| 60.0 + (t as f64 * 0.7).sin() * 10.0);
        let at_20: Vec<bool> = (0..200).map(|t| t % 30 < 12).collect();
        let at_100: Vec<bool> = at_20.iter().flat_map(|&s| [s; 5]).collect();
        let a = gesture_stats(&m, &at_20, 20.0, "test").unwrap();
        let b = gesture_stats(&m, &at_100, 100.0, "test").unwrap();
        assert_eq!(a, b);
        assert!(a.speech_speed != a.pause_speed);
    }

    #[test]
    fn sixty_fps_motion_is_measured_on_every_third_frame() {
        let deg = |seconds: f64| 60.0 + 15.0 * (TAU * 0.8 * seconds).sin() + 5.0 * seconds;
        let at_20 = elbow_motion(400, 20.0, |t| deg(t as f64 / 20.0));
        // downsampling never keeps the last frame, so one more frame gives the same 400
        let at_60 = elbow_motion(1201, 60.0, |t| deg(t as f64 / 60.0));
        assert_eq!(stats(&at_60), stats(&at_20));
    }

    #[test]
    fn frame_rate_not_a_multiple_of_twenty_is_refused() {
        let m = elbow_motion(100, 25.0, |_| 60.0);
        let err = gesture_stats(&m, &[], 20.0, "clip.bvh").unwrap_err();
        assert!(matches!(err, Error::FrameRate { .. }), "{err}");
        assert!(
            err.to_string().starts_with("clip.bvh: a motion at 25 fps"),
            "{err}"
        );
    }

    #[test]
    fn skeleton_without_arms_is_refused_naming_the_joint() {
        let text =
            "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n \
                    End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 10\nFrame Time: 0.05\n"
                .to_string()
                + &"0 0 0\n".repeat(10);
        let m: Bvh = text.parse().unwrap();
        let err = gesture_stats(&m, &[], 20.0, "hips.bvh").unwrap_err();
        assert!(
            err.to_string().contains("no joint named \"RightArm\""),
            "{err}"
        );
    }

    #[test]
    fn too_short_a_motion_is_refused() {
        let m = elbow_motion(4, 20.0, |_| 60.0);
        let err = gesture_stats(&m, &[], 20.0, "short.bvh").unwrap_err();
        assert!(
            matches!(
                err,
                Error::TooShort {
                    frames: 4,
                    needed: 5,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn band_share_of_a_sine_speed_is_near_one() {
        let s = stats(&sine_speed_motion(20, 1.0));
        assert!(s.max_band_share > 0.98, "{s:?}");
    }

    #[test]
    fn band_share_of_noise_is_small() {
        // elbow angles drawn uniformly from 60° ± 10° each frame (a 64-bit LCG): a flat spectrum
        // puts 20 of 490 bins' worth, 4 %, in a band
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let angles: Vec<f64> = (0..2000)
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                60.0 + 20.0 * ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
            })
            .collect();
        let s = stats(&elbow_motion(2000, 20.0, |t| angles[t]));
        assert!(s.max_band_share < 0.1, "{s:?}");
    }

    #[test]
    fn speech_mask_bridges_gaps_shorter_than_the_bridge() {
        // 0.2 s between the first two words is bridged, 0.4 s before the third is not
        let mask = speech_mask(&[(2.0, 2.5), (0.5, 1.0), (1.2, 1.6)], 60, 20.0, 0.25);
        let expected: Vec<bool> = (0..60)
            .map(|t| (10..32).contains(&t) || (40..50).contains(&t))
            .collect();
        assert_eq!(mask, expected);
    }

    #[test]
    fn summary_weights_clips_by_duration_and_pools_their_spectra() {
        // 10 s at 0.5 Hz ± 10°, 20 s at 1.5 Hz ± 20°
        let sine = |frames: usize, hz: f64, amp: f64| {
            elbow_motion(frames, 20.0, move |t| {
                60.0 + amp * (TAU * hz * t as f64 / 20.0).sin()
            })
        };
        let clips = [stats(&sine(200, 0.5, 10.0)), stats(&sine(400, 1.5, 20.0))];
        let s = summarise(&clips).unwrap();
        assert_eq!((s.clips, s.seconds), (2, 30.0));
        let sd = (10.0 * 10.0 + 20.0 * 20.0) / 2f64.sqrt() / 30.0;
        assert!((s.elbow_sd_deg - sd).abs() < 1e-9, "{s:?}");
        assert!(
            (s.dominant_hz - (10.0 * 0.5 + 20.0 * 1.5) / 30.0).abs() < 1e-9,
            "{s:?}"
        );
        // the longer clip's narrower peak stands higher on the common grid
        assert!((s.pooled_dominant_hz - 1.5).abs() < 1e-9, "{s:?}");
        assert!(summarise(&[]).is_none());
    }

    #[test]
    fn pooled_band_share_of_clips_at_distant_frequencies_is_about_half() {
        let clips = [
            stats(&sine_speed_motion(20, 1.0)),
            stats(&sine_speed_motion(20, 3.0)),
        ];
        let s = summarise(&clips).unwrap();
        assert!(s.max_band_share > 0.98, "{s:?}");
        assert!(
            s.pooled_max_band_share > 0.48 && s.pooled_max_band_share < 0.51,
            "{s:?}"
        );
    }
}
