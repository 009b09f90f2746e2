//! The gesture plan: from a [`SpeechEnvelope`] and a seed to per-frame values of a few body-level
//! degrees of freedom (arm lift, elbow flexion, head nod…), in degrees. `pose` turns them into joint
//! rotations.
//!
//! Layers, each following its own targets through a critically damped spring so every transition is
//! smooth: engagement (arms come up into gesture space while speaking and drop back in long pauses),
//! beats (a short preparation and a downward stroke on energy onsets, amplitude from loudness),
//! emphasis (larger held gestures and head nods on loud syllables and phrase starts), and an idle layer
//! (breathing and slow drift) that never stops.

use crate::analysis::SpeechEnvelope;
use crate::rng::Rng;
use crate::spring;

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
///
/// Everything random lives here: within a recording the gestures are a deterministic function of
/// the audio (which onsets get a beat, how large, which arm leads), so a model trained on the corpus
/// can learn them from the speech instead of averaging coin flips into stillness.
#[derive(Debug, Clone)]
struct Style {
    /// The arm that leads every beat and emphasis gesture.
    dominant: Side,
    /// Amplitude of the other arm relative to the dominant one.
    off_hand: f64,
    /// Onsets at least this strong get a beat.
    beat_threshold: f64,
    beat_scale: f64,
    /// Preparation lead and stroke length of a beat, seconds.
    beat_prep_s: f64,
    beat_stroke_s: f64,
    ready_lift: f64,
    ready_elbow: f64,
    ready_spread: f64,
    /// Which of the three emphasis shapes this speaker prefers (the others follow in turn).
    favourite_shape: usize,
    /// Onsets at least this strong get a micro nod with their beat.
    nod_threshold: f64,
    breath_hz: f64,
    breath_deg: f64,
    drift_deg: f64,
}

impl Style {
    fn draw(rng: &mut Rng) -> Style {
        Style {
            dominant: if rng.chance(0.6) {
                Side::Right
            } else {
                Side::Left
            },
            off_hand: rng.range(0.45, 0.85),
            beat_threshold: rng.range(0.05, 0.3),
            beat_scale: rng.range(0.75, 1.3),
            beat_prep_s: rng.range(0.20, 0.30),
            beat_stroke_s: rng.range(0.15, 0.22),
            ready_lift: rng.range(5.0, 12.0),
            ready_elbow: rng.range(6.0, 16.0),
            ready_spread: rng.range(2.0, 6.0),
            favourite_shape: (rng.unit() * 3.0) as usize % 3,
            nod_threshold: rng.range(0.6, 0.9),
            breath_hz: rng.range(0.2, 0.33),
            breath_deg: rng.range(0.5, 0.9),
            drift_deg: rng.range(1.5, 3.0),
        }
    }

    /// Both arms with their amplitude weights: the dominant one at full size.
    fn arms(&self) -> [(Side, f64); 2] {
        let other = match self.dominant {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        };
        [(self.dominant, 1.0), (other, self.off_hand)]
    }
}

/// Natural angular frequencies (rad/s) of the layers' springs: slow posture changes, snappy beats.
const OMEGA_ENGAGE: f64 = 4.0;
const OMEGA_BEAT: f64 = 12.0;
const OMEGA_EMPHASIS: f64 = 8.0;
const OMEGA_NOD: f64 = 15.0;
/// The arms start rising this long before speech starts (people prepare a gesture before the word).
const ANTICIPATION_S: f64 = 0.25;
/// Engagement only drops in pauses longer than this; shorter ones keep the arms in gesture space.
const HOLD_THROUGH_PAUSE_S: f64 = 1.2;
/// Beats are at least this far apart: a whole beat (preparation, stroke, recovery) takes about half a
/// second, slow enough to survive the 20 fps of the models and to be learnt to the frame.
const MIN_BEAT_GAP_S: f64 = 0.45;
/// Emphasis gestures are at least this far apart.
const MIN_EMPHASIS_GAP_S: f64 = 1.6;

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

    /// Add `value` to the target of `dof` over seconds [start, end).
    fn add(&mut self, dof: Dof, start: f64, end: f64, value: f64, fps: f64) {
        let n = self.targets.len();
        let a = ((start * fps).round().max(0.0) as usize).min(n);
        let b = ((end * fps).round().max(0.0) as usize).min(n);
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

/// Plan the gestures of one recording: per-frame DOF values (degrees), fully determined by `env` and `seed`.
pub fn plan(env: &SpeechEnvelope, seed: u64) -> DofFrames {
    let fps = env.fps;
    let n = env.len();
    let mut rng = Rng::new(seed);
    let style = Style::draw(&mut rng);
    let mut out: DofFrames = vec![[0.0; NUM_DOFS]; n];

    engagement(env, &style).follow_into(&mut out, fps);
    beats(env, &style).follow_into(&mut out, fps);
    let (emphasis, nods) = emphasis(env, &style, &mut rng.fork());
    emphasis.follow_into(&mut out, fps);
    nods.follow_into(&mut out, fps);
    idle(&mut out, env, &style, &mut rng.fork());
    out
}

/// Arms into gesture space while speaking (anticipating speech, holding through short pauses).
fn engagement(env: &SpeechEnvelope, style: &Style) -> Layer {
    let fps = env.fps;
    let n = env.len();
    let lead = (ANTICIPATION_S * fps).round() as usize;
    let hold = (HOLD_THROUGH_PAUSE_S * fps).round() as usize;
    let mut last_active: Option<usize> = None;
    let mut layer = Layer::new(OMEGA_ENGAGE, n);
    for (i, t) in layer.targets.iter_mut().enumerate() {
        let upcoming = env.active[i..(i + lead + 1).min(n)].iter().any(|&a| a);
        if env.active[i] {
            last_active = Some(i);
        }
        let recent = last_active.is_some_and(|l| i - l <= hold);
        // Hold through a pause only when speech resumes before the hold runs out.
        let resumes = recent && env.active[i..(i + hold).min(n)].iter().any(|&a| a);
        if upcoming || resumes {
            for side in [Side::Right, Side::Left] {
                t[Dof::Lift(side).index()] = style.ready_lift;
                t[Dof::Elbow(side).index()] = style.ready_elbow;
                t[Dof::Spread(side).index()] = style.ready_spread;
            }
            t[Dof::SpinePitch.index()] = 1.5;
        }
    }
    layer
}

/// A preparation (hand up) just before each strong enough onset and a stroke (hand down) on it.
fn beats(env: &SpeechEnvelope, style: &Style) -> Layer {
    let fps = env.fps;
    let mut layer = Layer::new(OMEGA_BEAT, env.len());
    let mut last = f64::NEG_INFINITY;
    for onset in &env.onsets {
        let t0 = onset.frame as f64 / fps;
        // Louder syllables get a beat; beats never come faster than a hand can stroke.
        if t0 - last < MIN_BEAT_GAP_S || onset.strength < style.beat_threshold {
            continue;
        }
        last = t0;
        let amp = style.beat_scale * (0.35 + 0.65 * onset.strength);
        let prep = (t0 - style.beat_prep_s, t0 - 0.02);
        let stroke = (t0 - 0.02, t0 + style.beat_stroke_s);
        for (side, weight) in style.arms() {
            let a = amp * weight;
            layer.add(Dof::Elbow(side), prep.0, prep.1, 16.0 * a, fps);
            layer.add(Dof::Lift(side), prep.0, prep.1, 6.0 * a, fps);
            layer.add(Dof::Wrist(side), prep.0, prep.1, 8.0 * a, fps);
            layer.add(Dof::Elbow(side), stroke.0, stroke.1, -10.0 * a, fps);
            layer.add(Dof::Lift(side), stroke.0, stroke.1, -3.0 * a, fps);
            layer.add(Dof::Wrist(side), stroke.0, stroke.1, -10.0 * a, fps);
        }
        if onset.strength >= style.nod_threshold {
            layer.add(Dof::HeadPitch, stroke.0, stroke.1, 3.0 * amp, fps);
        }
    }
    layer
}

/// Larger held gestures and head nods on emphasised onsets: loud ones and phrase starts.
fn emphasis(env: &SpeechEnvelope, style: &Style, rng: &mut Rng) -> (Layer, Layer) {
    let fps = env.fps;
    let mut gestures = Layer::new(OMEGA_EMPHASIS, env.len());
    let mut nods = Layer::new(OMEGA_NOD, env.len());
    let mut strengths: Vec<f64> = env.onsets.iter().map(|o| o.strength).collect();
    strengths.sort_by(f64::total_cmp);
    let loud = strengths
        .get(strengths.len() * 4 / 5)
        .copied()
        .unwrap_or(f64::INFINITY);
    let mut last: f64 = f64::NEG_INFINITY;
    for onset in &env.onsets {
        let t0 = onset.frame as f64 / fps;
        let emphasised = onset.strength >= loud || onset.pause_before >= 0.4;
        if !emphasised || t0 - last < MIN_EMPHASIS_GAP_S {
            continue;
        }
        last = t0;
        let amp = 0.6 + 0.4 * onset.strength;
        let start = t0 - 0.25;
        // Louder syllables are held longer; phrase starts get the speaker's favourite shape.
        let end = t0 + 0.5 + 0.6 * onset.strength;
        let shape = if onset.pause_before >= 0.4 {
            style.favourite_shape
        } else {
            (style.favourite_shape + 1 + usize::from(onset.strength >= 0.9)) % 3
        };
        // The sizes vary a little from gesture to gesture around the shape's typical size.
        let mut jitter = |typical: f64, spread: f64| typical + spread * (rng.unit() - 0.5);
        let mut shape_degrees: Vec<(Dof, f64)> = Vec::new();
        for (side, weight) in style.arms() {
            let mut add = |dof, deg: f64| shape_degrees.push((dof, deg * weight));
            match shape {
                0 => {
                    // Open both palms outwards ("and so…").
                    add(Dof::Spread(side), jitter(15.0, 6.0));
                    add(Dof::Lift(side), jitter(8.5, 4.0));
                    add(Dof::Wrist(side), jitter(-8.0, 4.0));
                }
                1 => {
                    // Present something in front ("this one").
                    add(Dof::Lift(side), jitter(17.0, 6.0));
                    add(Dof::Elbow(side), jitter(-17.5, 8.0));
                    add(Dof::Spread(side), jitter(4.0, 4.0));
                }
                _ => {
                    // Hand towards the chest ("I think").
                    add(Dof::Elbow(side), jitter(15.0, 6.0));
                    add(Dof::Lift(side), jitter(7.0, 4.0));
                    add(Dof::Spread(side), jitter(-7.0, 4.0));
                }
            }
            add(Dof::Shrug(side), jitter(1.5, 1.5));
        }
        for (dof, deg) in shape_degrees {
            gestures.add(dof, start, end, deg * amp, fps);
        }
        // Head and trunk turn towards the leading arm.
        let toward = if style.dominant == Side::Left {
            1.0
        } else {
            -1.0
        };
        gestures.add(Dof::HeadYaw, start, end, toward * jitter(4.0, 4.0), fps);
        gestures.add(Dof::SpineYaw, start, end, toward * jitter(1.5, 1.5), fps);
        gestures.add(Dof::SpinePitch, start, end, jitter(1.5, 1.0), fps);
        let nod = jitter(7.5, 3.0) * amp;
        nods.add(Dof::HeadPitch, t0 - 0.05, t0 + 0.18, nod, fps);
        nods.add(Dof::HeadPitch, t0 + 0.18, t0 + 0.35, -0.3 * nod, fps);
    }
    (gestures, nods)
}

/// Breathing (spine and shoulders) and slow drift of head, trunk and arms; livelier while speaking.
fn idle(out: &mut DofFrames, env: &SpeechEnvelope, style: &Style, rng: &mut Rng) {
    let fps = env.fps;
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
                        rng.range(0.03, 0.25),
                        rng.range(0.0, two_pi),
                        rng.range(0.5, 1.0),
                    )
                })
                .collect()
        })
        .collect();
    let active: Vec<f64> = env
        .active
        .iter()
        .map(|&a| if a { 1.0 } else { 0.0 })
        .collect();
    let liveliness = spring::follow(&active, OMEGA_ENGAGE, fps);
    for (i, frame) in out.iter_mut().enumerate() {
        let t = i as f64 / fps;
        let breath = (two_pi * style.breath_hz * t + breath_phase).sin();
        frame[Dof::SpinePitch.index()] += -style.breath_deg * breath;
        frame[Dof::HeadPitch.index()] += 0.5 * style.breath_deg * breath;
        frame[Dof::Shrug(Side::Right).index()] += 0.8 * style.breath_deg * breath;
        frame[Dof::Shrug(Side::Left).index()] += 0.8 * style.breath_deg * breath;
        let gain = style.drift_deg * (1.0 + 0.6 * liveliness[i]);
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
    use crate::analysis::Onset;

    fn envelope(frames: usize, speech: std::ops::Range<usize>, onsets: &[usize]) -> SpeechEnvelope {
        SpeechEnvelope {
            fps: 60.0,
            loudness: (0..frames)
                .map(|i| if speech.contains(&i) { 0.8 } else { 0.0 })
                .collect(),
            active: (0..frames).map(|i| speech.contains(&i)).collect(),
            onsets: onsets
                .iter()
                .map(|&frame| Onset {
                    frame,
                    strength: 0.8,
                    pause_before: 0.0,
                })
                .collect(),
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_plan_and_another_seed_another() {
        let env = envelope(600, 120..480, &[130, 160, 200, 250, 300, 340, 400]);
        assert_eq!(plan(&env, 5), plan(&env, 5));
        assert_ne!(plan(&env, 5), plan(&env, 6));
    }

    #[test]
    fn within_a_recording_equal_onsets_get_equal_beats_on_both_arms() {
        // Far-apart onsets of the same strength: the beat layer around each is the same shape, so
        // the gestures are a function of the audio, not of per-beat coin flips.
        let env = envelope(900, 0..900, &[150, 600]);
        let style = Style::draw(&mut Rng::new(3));
        let beats = beats(&env, &style);
        let around = |c: usize| beats.targets[c - 20..c + 20].to_vec();
        assert_eq!(around(150), around(600));
        let peak = |dof: Dof| {
            around(150)
                .iter()
                .map(|t| t[dof.index()].abs())
                .fold(0.0, f64::max)
        };
        for side in [Side::Right, Side::Left] {
            assert!(
                peak(Dof::Elbow(side)) > 2.0,
                "{side:?}: {}",
                peak(Dof::Elbow(side))
            );
        }
    }

    #[test]
    fn elbows_are_raised_during_speech_and_back_near_rest_in_long_silence() {
        let env = envelope(900, 120..480, &[]);
        let p = plan(&env, 1);
        let elbows = |f: &[f64; NUM_DOFS]| {
            f[Dof::Elbow(Side::Right).index()] + f[Dof::Elbow(Side::Left).index()]
        };
        let speaking = elbows(&p[400]);
        let resting = elbows(&p[880]);
        assert!(speaking > 20.0, "{speaking}");
        assert!(resting.abs() < 5.0, "{resting}");
    }

    #[test]
    fn every_onset_region_moves_faster_than_the_same_span_without_onsets() {
        let onsets: Vec<usize> = (130..470).step_by(15).collect();
        let with = plan(&envelope(600, 120..480, &onsets), 9);
        let without = plan(&envelope(600, 120..480, &[]), 9);
        let speed = |p: &DofFrames| -> f64 {
            p[150..450]
                .windows(2)
                .map(|w| (w[1][4] - w[0][4]).abs() + (w[1][5] - w[0][5]).abs())
                .sum()
        };
        assert!(
            speed(&with) > 3.0 * speed(&without),
            "{} vs {}",
            speed(&with),
            speed(&without)
        );
    }
}
