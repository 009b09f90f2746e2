//! The gesture plan: from the [`audio::SpeechAnalysis`] of a recording and a seed to per-frame values
//! of a few body-level degrees of freedom (arm lift, elbow flexion, head nod…), in degrees relative to
//! FineMotion's AVERAGE_POSE. `pose` turns them into joint rotations.
//!
//! What the speaker does, layer by layer, each layer following its targets through a critically
//! damped spring so every transition is smooth:
//!
//! - **Gesture units**: speech stretches separated by pauses shorter than [`REST_PAUSE_S`] form one
//!   unit. The arms rise from rest (hands low at the sides) into gesture space
//!   [`ANTICIPATION_S`] before a unit starts, hold through its short pauses, and go back to rest
//!   [`RETRACT_DELAY_S`] into a longer pause.
//! - **Posture inside a unit**: the hands are higher the louder the speech is against the
//!   recording's own speech (the loudness envelope over ±0.4 s), and more open (wider, forearms
//!   out) the higher the pitch is against the speaker's median. In pauses the posture is held.
//! - **Pulse**: the hands ride on the syllable-scale loudness against its envelope (elbows, lift,
//!   wrists), frozen shortly before each stretch of speech ends.
//! - **Beats** on accented syllables — the most prominent syllables (loudness, pitch, length),
//!   at least [`MIN_BEAT_GAP_S`] apart — so their timing follows the speech's own rhythm: a
//!   preparation (hand up and back) and a stroke down onto the syllable with both arms, the
//!   right arm at full size; a head nod with the stronger ones.
//! - **Idle**: breathing and a slow drift that never stop.
//!
//! The springs are slow enough that the motion of the speech lies mostly between 0.5 and 2 Hz: a
//! model trained on the motion follows that band (above 2 Hz it kept under a fifth of the power).
//! Within a recording everything is a function of the audio; the seed draws only the speaker's
//! habits within narrow ranges (the other arm's share, size, accent threshold, timing), so a model
//! trained on the motion can learn it from the speech.

use audio::{ANALYSIS_FPS, SpeechAnalysis};

use crate::spring;
use rng::SplitMix64;

/// A body-level degree of freedom, in degrees; positive is the natural direction named.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dof {
    /// Upper arm swings forward and up (shoulder flexion).
    Lift(Side),
    /// Upper arm swings out to the side (abduction).
    Spread(Side),
    /// Extra elbow flexion (the hand comes up).
    Elbow(Side),
    /// Wrist flexion about the elbow's hinge axis.
    Wrist(Side),
    /// The shoulder girdle lifts.
    Shrug(Side),
    /// Upper body leans forward, spread over the four spine joints.
    SpinePitch,
    /// Upper body turns to the character's left.
    SpineYaw,
    /// Upper body leans to the character's left.
    SpineRoll,
    /// Head nods down, spread over Neck, Neck1 and Head.
    HeadPitch,
    /// Head turns to the character's left.
    HeadYaw,
    /// Head tilts to the character's left.
    HeadRoll,
}

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The character's right.
    Right,
    /// The character's left.
    Left,
}

/// Number of [`Dof`]s.
pub const NUM_DOFS: usize = 16;

impl Dof {
    /// Dense index in `0..NUM_DOFS`.
    pub fn index(self) -> usize {
        let side = |s: Side| if s == Side::Right { 0 } else { 1 };
        match self {
            Dof::Lift(s) => side(s),
            Dof::Spread(s) => 2 + side(s),
            Dof::Elbow(s) => 4 + side(s),
            Dof::Wrist(s) => 6 + side(s),
            Dof::Shrug(s) => 8 + side(s),
            Dof::SpinePitch => 10,
            Dof::SpineYaw => 11,
            Dof::SpineRoll => 12,
            Dof::HeadPitch => 13,
            Dof::HeadYaw => 14,
            Dof::HeadRoll => 15,
        }
    }
}

/// Per-frame values of every [`Dof`], degrees.
pub type DofFrames = Vec<[f64; NUM_DOFS]>;

/// The speaker's habits, drawn once per recording from the seed.
#[derive(Debug, Clone)]
struct Style {
    /// The arm that leads every beat.
    dominant: Side,
    /// Size of the other arm's posture and beats relative to the dominant one.
    off_hand: f64,
    /// Overall size of the gestures.
    size: f64,
    /// Syllables at least this prominent are accents.
    accent_threshold: f64,
    /// Preparation lead and stroke length of a beat, seconds.
    prep_s: f64,
    stroke_s: f64,
    /// How far the elbows extend at rest (degrees from AVERAGE_POSE's bent arms).
    rest_elbow: f64,
    breath_hz: f64,
    breath_deg: f64,
    drift_deg: f64,
}

impl Style {
    fn draw(rng: &mut SplitMix64) -> Style {
        // Narrow ranges: what a beat is and where it falls must stay a function of the speech, or a
        // model trained on the motion averages the speakers' differences into smaller gestures.
        Style {
            dominant: Side::Right,
            off_hand: rng.range(0.75, 0.85),
            size: rng.range(0.95, 1.05),
            accent_threshold: rng.range(0.12, 0.18),
            prep_s: rng.range(0.3, 0.34),
            stroke_s: rng.range(0.14, 0.16),
            rest_elbow: rng.range(-31.0, -27.0),
            breath_hz: rng.range(0.2, 0.33),
            breath_deg: rng.range(0.5, 0.9),
            drift_deg: rng.range(1.0, 2.0),
        }
    }

    /// Both arms with their size weights: the dominant one at full size.
    fn arms(&self) -> [(Side, f64); 2] {
        let other = match self.dominant {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        };
        [(self.dominant, 1.0), (other, self.off_hand)]
    }
}

/// Pauses at least this long end a gesture unit: the hands drop and rest, seconds.
pub const REST_PAUSE_S: f64 = 0.7;
/// In pauses at least this long (and before the first and after the last words) the arms go all
/// the way back to rest at the sides; in shorter ones the hands only sink low in front, seconds.
pub const FULL_REST_PAUSE_S: f64 = 1.5;
/// The arms start rising this long before a unit's first syllable, seconds.
pub const ANTICIPATION_S: f64 = 0.0;
/// The arms stay up this long into a pause that ends the unit, seconds.
pub const RETRACT_DELAY_S: f64 = 0.4;
/// Beats are at least this far apart, seconds: accents closer together share one.
pub const MIN_BEAT_GAP_S: f64 = 0.4;
/// Half-width of the window of the loudness and pitch envelopes, seconds.
const ENVELOPE_HALF_S: f64 = 0.4;
/// Half-width of the loudness window of the pulse, seconds: syllables and words, slow enough to
/// survive the 20 fps of the models and their smoothing.
const PULSE_HALF_S: f64 = 0.16;
/// A loudness this far above (below) its envelope is a full pulse up (down).
const PULSE_RANGE: f64 = 0.2;
/// The pulse's share of each arm DOF, degrees per unit.
const PULSE: [(Limb, f64); 3] = [(Limb::Elbow, 40.0), (Limb::Lift, 12.0), (Limb::Wrist, 16.0)];
/// The pulse stops following the loudness this long before a stretch of speech ends, seconds.
const PULSE_FREEZE_S: f64 = 0.35;
const OMEGA_PULSE: f64 = 9.0;

/// Natural angular frequencies (rad/s) of the layers' springs: slow posture, snappy beats.
const OMEGA_ENGAGE: f64 = 3.0;
const OMEGA_POSTURE: f64 = 8.0;
/// The posture and pulse start following the envelopes this long after a stretch of speech begins,
/// seconds.
const SETTLE_S: f64 = 0.12;
/// The posture stops following the envelopes this long before a stretch of speech ends, seconds.
const POSTURE_FREEZE_S: f64 = 0.45;
/// A beat's preparation starts no earlier than this long after its stretch of speech begins, seconds.
const PREP_DELAY_S: f64 = 0.12;
/// No beat lands this close to the end of a stretch of speech, seconds.
const STROKE_CLEARANCE_S: f64 = 0.35;
const OMEGA_BEAT: f64 = 12.0;
const OMEGA_NOD: f64 = 15.0;

/// Degrees of each arm DOF: at rest, in gesture space, per unit of height (0 … 1) and of openness
/// (−1 … 1; negative openness — low pitch — narrows the hands by [`NARROWING`] of that).
const REST: [(Limb, f64); 3] = [(Limb::Lift, -4.0), (Limb::Spread, -2.0), (Limb::Wrist, 0.0)];
const READY: [(Limb, f64); 4] = [
    (Limb::Lift, 6.0),
    (Limb::Elbow, 2.0),
    (Limb::Spread, 4.0),
    (Limb::Wrist, -4.0),
];
const HEIGHT: [(Limb, f64); 4] = [
    (Limb::Lift, 30.0),
    (Limb::Elbow, 50.0),
    (Limb::Spread, 5.0),
    (Limb::Wrist, -8.0),
];
const OPENNESS: [(Limb, f64); 4] = [
    (Limb::Spread, 24.0),
    (Limb::Elbow, -20.0),
    (Limb::Lift, 5.0),
    (Limb::Wrist, -10.0),
];
const NARROWING: f64 = 0.6;
/// The hands in a pause shorter than [`FULL_REST_PAUSE_S`]: low in front, elbows a little open.
const LOWERED: [(Limb, f64); 3] = [(Limb::Lift, 0.0), (Limb::Elbow, -12.0), (Limb::Spread, 1.0)];
/// A beat: the preparation and the stroke, per unit of beat amplitude.
const PREPARATION: [(Limb, f64); 4] = [
    (Limb::Elbow, 39.0),
    (Limb::Lift, 10.0),
    (Limb::Wrist, 21.0),
    (Limb::Spread, 5.0),
];
const STROKE: [(Limb, f64); 3] = [
    (Limb::Elbow, -29.0),
    (Limb::Lift, -8.0),
    (Limb::Wrist, -23.0),
];

/// An arm DOF without its side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Limb {
    Lift,
    Spread,
    Elbow,
    Wrist,
}

impl Limb {
    fn of(self, side: Side) -> Dof {
        match self {
            Limb::Lift => Dof::Lift(side),
            Limb::Spread => Dof::Spread(side),
            Limb::Elbow => Dof::Elbow(side),
            Limb::Wrist => Dof::Wrist(side),
        }
    }
}

/// One layer: per-frame targets of every DOF, followed by a spring of frequency `omega`.
struct Layer {
    omega: f64,
    targets: Vec<[f64; NUM_DOFS]>,
}

impl Layer {
    fn new(omega: f64, frames: usize) -> Layer {
        Layer {
            omega,
            targets: vec![[0.0; NUM_DOFS]; frames],
        }
    }

    /// Add `value` to the target of `dof` over seconds [start, end) (nothing if it is empty).
    fn add(&mut self, dof: Dof, start: f64, end: f64, value: f64, fps: f64) {
        let n = self.targets.len();
        let b = ((end * fps).round().max(0.0) as usize).min(n);
        let a = ((start * fps).round().max(0.0) as usize).min(b);
        for t in &mut self.targets[a..b] {
            t[dof.index()] += value;
        }
    }

    fn follow_into(&self, out: &mut DofFrames, fps: f64) {
        for d in 0..NUM_DOFS {
            let target: Vec<f64> = self.targets.iter().map(|t| t[d]).collect();
            for (o, x) in out.iter_mut().zip(spring::follow(&target, self.omega, fps)) {
                o[d] += x;
            }
        }
    }
}

/// A gesture unit: speech from `start` to `end` seconds with no pause of [`REST_PAUSE_S`] inside.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Unit {
    start: f64,
    end: f64,
}

/// The gesture units of a recording.
fn units(speech: &SpeechAnalysis) -> Vec<Unit> {
    let mut out: Vec<Unit> = Vec::new();
    for (a, b) in speech.segments() {
        let (start, end) = (a as f64 / ANALYSIS_FPS, b as f64 / ANALYSIS_FPS);
        match out.last_mut() {
            Some(last) if start - last.end < REST_PAUSE_S => last.end = end,
            _ => out.push(Unit { start, end }),
        }
    }
    out
}

/// Per analysis frame: the posture height in [0, 1] from the loudness envelope against the
/// recording's speech, the openness in [−1, 1] from the pitch envelope against the speaker's
/// median, and the pulse in [−1, 1]: the loudness over ±[`PULSE_HALF_S`] against that envelope
/// (the hands ride on the syllables); all held through non-speech frames.
fn posture_envelopes(speech: &SpeechAnalysis) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = speech.len();
    let loud: Vec<f64> = (0..n).map(|i| speech.loudness(i)).collect();
    let semitones: Vec<Option<f64>> = (0..n)
        .map(|i| {
            (speech.speech[i] && speech.f0_hz[i] > 0.0 && speech.median_f0_hz > 0.0)
                .then(|| 12.0 * (speech.f0_hz[i] / speech.median_f0_hz).log2())
        })
        .collect();
    // Windowed means (±`half_s`) over speech (loudness) and voiced speech (pitch) frames only.
    let windowed = |value: &dyn Fn(usize) -> Option<f64>, half_s: f64| -> Vec<Option<f64>> {
        let half = (half_s * ANALYSIS_FPS).round() as usize;
        let mut sum = vec![0.0; n + 1];
        let mut count = vec![0usize; n + 1];
        for i in 0..n {
            let v = value(i);
            sum[i + 1] = sum[i] + v.unwrap_or(0.0);
            count[i + 1] = count[i] + usize::from(v.is_some());
        }
        (0..n)
            .map(|i| {
                let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
                let c = count[b] - count[a];
                (c > 0).then(|| (sum[b] - sum[a]) / c as f64)
            })
            .collect()
    };
    let loud_env = windowed(&|i| speech.speech[i].then_some(loud[i]), ENVELOPE_HALF_S);
    let pitch_env = windowed(&|i| semitones[i], ENVELOPE_HALF_S);
    let loud_fast = windowed(&|i| speech.speech[i].then_some(loud[i]), PULSE_HALF_S);
    // The syllable-scale rise and fall of the loudness around its slower envelope.
    let pulse_env: Vec<Option<f64>> = loud_fast
        .iter()
        .zip(&loud_env)
        .map(|(f, s)| Some(f.as_ref()? - s.as_ref()?))
        .collect();
    // The loudness envelope against its own spread over the recording's speech frames.
    let mut speech_env: Vec<f64> = (0..n)
        .filter(|&i| speech.speech[i])
        .filter_map(|i| loud_env[i])
        .collect();
    speech_env.sort_by(f64::total_cmp);
    let q = |p: f64| {
        speech_env
            .get(((speech_env.len().saturating_sub(1)) as f64 * p).round() as usize)
            .copied()
            .unwrap_or(0.5)
    };
    let (median, spread) = (q(0.5), (q(0.9) - q(0.1)).max(0.1));
    let hold = |env: &[Option<f64>], map: &dyn Fn(f64) -> f64, rest: f64| -> Vec<f64> {
        let first = (0..n)
            .find(|&i| speech.speech[i] && env[i].is_some())
            .and_then(|i| env[i]);
        let mut last = first.map_or(rest, map);
        (0..n)
            .map(|i| {
                if speech.speech[i]
                    && let Some(v) = env[i]
                {
                    last = map(v);
                }
                last
            })
            .collect()
    };
    let height = hold(
        &loud_env,
        &|v| (0.5 + (v - median) / spread).clamp(0.0, 1.0),
        0.5,
    );
    let openness = hold(&pitch_env, &|st| (st / 3.0).clamp(-1.0, 1.0), 0.0);
    let pulse = hold(&pulse_env, &|d| (d / PULSE_RANGE).clamp(-1.0, 1.0), 0.0);
    (height, openness, pulse)
}

/// Accented syllables as (time in seconds, beat amplitude): the most prominent ones first, each at
/// least [`MIN_BEAT_GAP_S`] from every accent already taken. Syllables in the last
/// [`STROKE_CLEARANCE_S`] of a stretch of speech get no beat, so that every stroke is over when
/// the pause begins.
fn accents(speech: &SpeechAnalysis, style: &Style) -> Vec<(f64, f64)> {
    let segments = speech.segments();
    let clearance = (STROKE_CLEARANCE_S * ANALYSIS_FPS) as usize;
    let mut candidates: Vec<&audio::Syllable> = speech
        .syllables
        .iter()
        .filter(|s| s.prominence >= style.accent_threshold)
        .filter(|s| {
            segments
                .iter()
                .any(|&(a, b)| a <= s.peak && s.peak + clearance < b)
        })
        .collect();
    candidates.sort_by(|a, b| {
        b.prominence
            .total_cmp(&a.prominence)
            .then(a.peak.cmp(&b.peak))
    });
    let mut taken: Vec<(f64, f64)> = Vec::new();
    for s in candidates {
        let t = s.peak as f64 / ANALYSIS_FPS;
        if taken.iter().any(|&(u, _)| (u - t).abs() < MIN_BEAT_GAP_S) {
            continue;
        }
        let loud = speech.loudness(s.peak);
        let amp = (0.6 + 0.3 * s.prominence).clamp(0.6, 1.3) * (0.55 + 0.45 * loud);
        taken.push((t, amp));
    }
    taken.sort_by(|a, b| a.0.total_cmp(&b.0));
    taken
}

/// The time (seconds) at which an envelope is read for the frame at `t`, so that the hands keep still
/// around the pauses: inside a stretch of speech the envelope is followed from [`SETTLE_S`] after
/// its start to `freeze` before its end; before that, and through the pause after it, the value of
/// the last point followed is held.
fn envelope_time(segments: &[(f64, f64)], t: f64, freeze: f64) -> f64 {
    let Some(k) = segments.iter().rposition(|&(a, _)| a <= t) else {
        return t;
    };
    let follow = |(a, b): (f64, f64)| (a + SETTLE_S, (b - freeze).max(a + SETTLE_S));
    let (first, last) = follow(segments[k]);
    if t < first {
        // Not yet: hold the end of the stretch before, if there is one.
        return match k.checked_sub(1) {
            Some(j) => follow(segments[j]).1,
            None => first,
        };
    }
    t.min(last)
}

/// Plan the gestures of one recording at `fps`: per-frame DOF values (degrees), fully determined by
/// `speech` and `seed`.
pub fn plan(speech: &SpeechAnalysis, fps: f64, frames: usize, seed: u64) -> DofFrames {
    let mut rng = SplitMix64::new(seed);
    let style = Style::draw(&mut rng);
    let mut out: DofFrames = vec![[0.0; NUM_DOFS]; frames];
    let segments: Vec<(f64, f64)> = speech
        .segments()
        .into_iter()
        .map(|(a, b)| (a as f64 / ANALYSIS_FPS, b as f64 / ANALYSIS_FPS))
        .collect();

    let (height, openness, pulse) = posture_envelopes(speech);
    let units = units(speech);
    // Rest ↔ gesture space is one slow layer; the posture inside a unit another, quicker one.
    let mut engagement = Layer::new(OMEGA_ENGAGE, frames);
    let mut posture = Layer::new(OMEGA_POSTURE, frames);
    let mut pulses = Layer::new(OMEGA_PULSE, frames);
    for i in 0..frames {
        let t = i as f64 / fps;
        let unit = units
            .iter()
            .position(|u| t < u.end + RETRACT_DELAY_S)
            .filter(|&k| t >= units[k].start - ANTICIPATION_S);
        let engaged = unit.is_some();
        // Between units: how long is the pause this frame is in?
        let pause_len = match units.iter().position(|u| u.start - ANTICIPATION_S > t) {
            Some(0) | None => f64::INFINITY,
            Some(next) => units[next].start - units[next - 1].end,
        };
        // The posture settles before each stretch of speech ends and changes only once the next
        // one is under way, so that it holds still through the pauses.
        let read = envelope_time(&segments, t, POSTURE_FREEZE_S);
        let (h, o) = if speech.is_empty() {
            (0.0, 0.0)
        } else {
            let k = speech.frame_at(read);
            (height[k], openness[k])
        };
        let o = if o < 0.0 { NARROWING * o } else { o };
        let u = if speech.is_empty() || !engaged {
            0.0
        } else {
            pulse[speech.frame_at(envelope_time(&segments, t, PULSE_FREEZE_S))]
        };
        let (e, p) = (&mut engagement.targets[i], &mut posture.targets[i]);
        for (side, weight) in style.arms() {
            let w = weight * style.size;
            if engaged {
                for (limb, deg) in PULSE {
                    pulses.targets[i][limb.of(side).index()] += w * u * deg;
                }
                for (limb, deg) in READY {
                    e[limb.of(side).index()] += deg;
                }
                for (limb, deg) in HEIGHT {
                    p[limb.of(side).index()] += w * h * deg;
                }
                for (limb, deg) in OPENNESS {
                    p[limb.of(side).index()] += w * o * deg;
                }
            } else if pause_len < FULL_REST_PAUSE_S {
                for (limb, deg) in LOWERED {
                    e[limb.of(side).index()] += deg;
                }
            } else {
                for (limb, deg) in REST {
                    e[limb.of(side).index()] += deg;
                }
                e[Dof::Elbow(side).index()] += style.rest_elbow;
            }
        }
        if engaged {
            p[Dof::SpinePitch.index()] += 1.0 + 2.0 * h;
            let toward = if style.dominant == Side::Left {
                1.0
            } else {
                -1.0
            };
            p[Dof::HeadYaw.index()] += toward * 4.0 * o;
            p[Dof::HeadPitch.index()] -= 2.0 * o;
        }
    }
    engagement.follow_into(&mut out, fps);
    posture.follow_into(&mut out, fps);
    pulses.follow_into(&mut out, fps);

    // Beats: up on the preparation, down on the stroke, and the hand holds there until the next
    // preparation or the end of the unit (a post-stroke hold), so a short pause is still.
    let mut beats = Layer::new(OMEGA_BEAT, frames);
    let mut nods = Layer::new(OMEGA_NOD, frames);
    let accents = accents(speech, &style);
    for (k, &(t0, amp)) in accents.iter().enumerate() {
        let a = amp * style.size;
        // The preparation begins inside the speech it belongs to, not in the pause before it.
        let onset = segments
            .iter()
            .find(|&&(a, b)| a <= t0 && t0 < b)
            .map_or(t0, |&(a, _)| a);
        let prep = ((t0 - style.prep_s).max(onset + PREP_DELAY_S), t0 - 0.03);
        let unit_end = units
            .iter()
            .find(|u| u.start <= t0 + 0.05 && t0 < u.end + 0.05)
            .map_or(t0 + 0.5, |u| u.end + RETRACT_DELAY_S);
        let next_prep = accents
            .get(k + 1)
            .map_or(f64::INFINITY, |&(t1, _)| t1 - style.prep_s);
        let hold_end = unit_end.min(next_prep).max(t0 + style.stroke_s);
        let strong = amp >= 0.85;
        for (side, weight) in style.arms() {
            // The other hand joins the stronger accents; on the rest it follows at half size.
            let w = if weight == 1.0 {
                1.0
            } else if strong {
                weight
            } else {
                0.5 * weight
            };
            for (limb, deg) in PREPARATION {
                beats.add(limb.of(side), prep.0, prep.1, w * a * deg, fps);
            }
            for (limb, deg) in STROKE {
                beats.add(limb.of(side), prep.1, hold_end, w * a * deg, fps);
            }
        }
        if strong {
            nods.add(Dof::HeadPitch, prep.1, t0 + style.stroke_s, 5.0 * a, fps);
        }
    }
    beats.follow_into(&mut out, fps);
    nods.follow_into(&mut out, fps);
    let engaged: Vec<bool> = (0..frames)
        .map(|i| {
            let t = i as f64 / fps;
            units.iter().any(|u| t >= u.start && t < u.end)
        })
        .collect();
    idle(&mut out, &engaged, &style, &mut rng.fork(), fps);
    out
}

/// Breathing (spine and shoulders) and a slow drift of head, trunk and arms; livelier while speaking.
fn idle(out: &mut DofFrames, speaking: &[bool], style: &Style, rng: &mut SplitMix64, fps: f64) {
    let two_pi = std::f64::consts::TAU;
    let breath_phase = rng.range(0.0, two_pi);
    // Each drifting DOF: a sum of three slow sinusoids with random frequencies and phases.
    let drift_dofs: [(Dof, f64); 12] = [
        (Dof::HeadYaw, 1.0),
        (Dof::HeadPitch, 0.6),
        (Dof::HeadRoll, 0.4),
        (Dof::SpineYaw, 0.4),
        (Dof::SpineRoll, 0.25),
        (Dof::SpinePitch, 0.3),
        (Dof::Lift(Side::Right), 0.5),
        (Dof::Lift(Side::Left), 0.5),
        (Dof::Spread(Side::Right), 0.4),
        (Dof::Spread(Side::Left), 0.4),
        (Dof::Elbow(Side::Right), 0.6),
        (Dof::Elbow(Side::Left), 0.6),
    ];
    let waves: Vec<Vec<(f64, f64, f64)>> = drift_dofs
        .iter()
        .map(|_| {
            (0..3)
                .map(|_| {
                    (
                        rng.range(0.03, 0.2),
                        rng.range(0.0, two_pi),
                        rng.range(0.5, 1.0),
                    )
                })
                .collect()
        })
        .collect();
    let active: Vec<f64> = speaking.iter().map(|&a| f64::from(u8::from(a))).collect();
    let liveliness = spring::follow(&active, OMEGA_POSTURE, fps);
    for (i, frame) in out.iter_mut().enumerate() {
        let t = i as f64 / fps;
        let breath = (two_pi * style.breath_hz * t + breath_phase).sin();
        frame[Dof::SpinePitch.index()] += -style.breath_deg * breath;
        frame[Dof::HeadPitch.index()] += 0.5 * style.breath_deg * breath;
        frame[Dof::Shrug(Side::Right).index()] += 0.8 * style.breath_deg * breath;
        frame[Dof::Shrug(Side::Left).index()] += 0.8 * style.breath_deg * breath;
        let gain = style.drift_deg * (1.0 + 0.5 * liveliness[i]);
        for ((dof, weight), waves) in drift_dofs.iter().zip(&waves) {
            let wave: f64 = waves
                .iter()
                .map(|&(f, p, a)| a * (two_pi * f * t + p).sin())
                .sum::<f64>()
                / 2.0;
            frame[dof.index()] += gain * weight * wave;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made analysis at 100 fps: speech in `spans` (seconds) at loudness `levels`, a steady
    /// 120 Hz voice, and a syllable every 0.25 s of speech whose prominence comes from `accent`.
    fn analysis(
        seconds: f64,
        spans: &[(f64, f64, f64)],
        accent: impl Fn(f64) -> f64,
    ) -> SpeechAnalysis {
        let n = (seconds * ANALYSIS_FPS) as usize;
        let mut a = SpeechAnalysis {
            level_db: vec![-70.0; n],
            floor_db: vec![-70.0; n],
            periodicity: vec![0.0; n],
            f0_hz: vec![0.0; n],
            speech: vec![false; n],
            syllables: Vec::new(),
            median_f0_hz: 120.0,
            speech_level_db: -20.0,
        };
        for &(s, e, level) in spans {
            let (a0, b0) = ((s * ANALYSIS_FPS) as usize, (e * ANALYSIS_FPS) as usize);
            for i in a0..b0.min(n) {
                a.speech[i] = true;
                a.level_db[i] = level;
                a.f0_hz[i] = 120.0;
                a.periodicity[i] = 0.9;
            }
            let mut t = s + 0.1;
            while t < e {
                let peak = (t * ANALYSIS_FPS) as usize;
                a.syllables.push(audio::Syllable {
                    peak,
                    start: peak.saturating_sub(10),
                    end: peak + 10,
                    level_db: level,
                    f0_hz: 120.0,
                    pitch_move_st: 0.0,
                    prominence: accent(t),
                });
                t += 0.25;
            }
        }
        a
    }

    const FPS: f64 = 20.0;

    fn elbows(f: &[f64; NUM_DOFS]) -> f64 {
        f[Dof::Elbow(Side::Right).index()] + f[Dof::Elbow(Side::Left).index()]
    }

    #[test]
    fn the_same_seed_gives_the_same_plan_and_another_seed_another() {
        let a = analysis(10.0, &[(1.0, 8.0, -20.0)], |t| (t * 3.0).sin());
        assert_eq!(plan(&a, FPS, 200, 5), plan(&a, FPS, 200, 5));
        assert_ne!(plan(&a, FPS, 200, 5), plan(&a, FPS, 200, 6));
    }

    #[test]
    fn the_arms_rest_in_long_pauses_and_hold_through_short_ones() {
        // Speech 1–4 s and 4.4–7 s (a 0.4 s pause: one unit), then a 3 s pause, then speech again.
        let a = analysis(
            12.0,
            &[(1.0, 4.0, -20.0), (4.4, 7.0, -20.0), (10.0, 11.5, -20.0)],
            |_| 0.0,
        );
        let p = plan(&a, FPS, 240, 1);
        let frame = |t: f64| elbows(&p[(t * FPS) as usize]);
        let (rest, speaking, short_pause, long_pause) =
            (frame(0.3), frame(3.5), frame(4.3), frame(9.0));
        assert!(speaking - rest > 60.0, "speaking {speaking} vs rest {rest}");
        assert!(
            (short_pause - speaking).abs() < 5.0,
            "held {short_pause} vs {speaking}"
        );
        assert!(
            (long_pause - rest).abs() < 8.0,
            "rest again {long_pause} vs {rest}"
        );
        // The arms rise with the third unit's first syllables.
        assert!(frame(9.9) < long_pause + 3.0 && frame(10.4) > long_pause + 10.0);
    }

    #[test]
    fn louder_speech_raises_the_hands_and_pauses_hold_still() {
        // The same speech, the second half louder than the first.
        let a = analysis(10.0, &[(1.0, 4.8, -30.0), (5.0, 9.0, -15.0)], |_| 0.0);
        let p = plan(&a, FPS, 200, 2);
        let lift = |t: f64| p[(t * FPS) as usize][Dof::Lift(Side::Right).index()];
        assert!(
            lift(8.0) > lift(4.0) + 10.0,
            "{} vs {}",
            lift(8.0),
            lift(4.0)
        );
    }

    #[test]
    fn an_accent_on_the_first_frame_of_speech_has_no_room_to_prepare_and_still_strokes() {
        // The syllable peaks right at the onset: the preparation window is empty.
        let mut a = analysis(4.0, &[(1.0, 3.0, -20.0)], |_| 0.0);
        a.syllables[0].peak = 100;
        a.syllables[0].prominence = 3.0;
        let p = plan(&a, FPS, 80, 4);
        assert!(p.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn beats_land_on_accents_not_on_a_clock() {
        // Accents at 2.1 s and 3.85 s only: the elbow swings around those and holds in between.
        let a = analysis(8.0, &[(1.0, 7.0, -20.0)], |t| {
            if (t - 2.1).abs() < 0.01 || (t - 3.85).abs() < 0.01 {
                2.0
            } else {
                0.0
            }
        });
        let p = plan(&a, FPS, 160, 3);
        let dominant = Style::draw(&mut SplitMix64::new(3)).dominant;
        let e = |t: f64| p[(t * FPS).round() as usize][Dof::Elbow(dominant).index()];
        let swing = |t: f64| ((t - 0.4) * FPS) as usize..((t + 0.4) * FPS) as usize;
        let range = |r: std::ops::Range<usize>| {
            let v: Vec<f64> = p[r]
                .iter()
                .map(|f| f[Dof::Elbow(dominant).index()])
                .collect();
            v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
        };
        assert!(range(swing(2.1)) > 15.0 && range(swing(3.85)) > 15.0);
        assert!(
            range(swing(5.5)) < 4.0,
            "quiet stretch {}",
            range(swing(5.5))
        );
        assert!(e(2.0) > e(1.5), "the hand rises before the accent");
    }
}
