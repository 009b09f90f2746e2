//! The speech / pause decision of [`super::SpeechAnalysis`] from its per-frame measurements, as
//! machines that take one frame at a time and hold only a window of them: the noise floor
//! ([`NoiseFloor`]), the stretches of speech ([`SpeechRuns`]), and the exact percentiles of values
//! read in passes ([`percentiles_in_passes`]). The in-memory analysis runs them over its vectors,
//! [`super::SpeechAnalyser::finish_speech`] over what it kept in a [`crate::Spill`], so that the
//! pause hold of a recording of any length needs the same memory — and both give the same bits.

use std::collections::VecDeque;

use super::{
    ABSOLUTE_GATE_DB, BRIDGE_S, FLOOR_LIMIT_DB, FLOOR_WINDOW_S, MARGIN_FRACTION, MIN_MARGIN_DB,
    MIN_RANGE_DB, MIN_SPEECH_S, MIN_VOICED_S, VOICED_PERIODICITY, frames_of, percentile,
};
use crate::ANALYSIS_FPS;

/// Frames of the level's moving mean before the floor's percentile.
const SMOOTH_WIDTH: usize = 5;
/// Gaps inside a word (frames) closed before a stretch's voicing is counted.
const WORD_GAP_S: f64 = 0.05;

/// The noise floor of each frame, a frame at a time: the 10th percentile of the level (a moving
/// mean of [`SMOOTH_WIDTH`] frames) within ±[`FLOOR_WINDOW_S`] / 2 of an anchor every 0.5 s and at
/// the last frame, linearly interpolated in between, never below [`FLOOR_LIMIT_DB`]. A frame's
/// floor comes out about 5.5 s after the frame went in; [`NoiseFloor::finish`] gives the rest.
#[derive(Debug)]
pub(super) struct NoiseFloor {
    /// Levels pushed.
    pushed: usize,
    /// The running sum of the levels before frame `prefix_first + j` is `prefix[j]`.
    prefix: VecDeque<f64>,
    prefix_first: usize,
    /// The smoothed level of frame `smooth_first + j` is `smooth[j]`.
    smooth: VecDeque<f64>,
    smooth_first: usize,
    /// The last anchor found: its frame and floor.
    anchor: Option<(usize, f64)>,
    /// Floors given out.
    given: usize,
    half: usize,
    step: usize,
}

impl Default for NoiseFloor {
    fn default() -> Self {
        NoiseFloor {
            pushed: 0,
            prefix: VecDeque::from([0.0]),
            prefix_first: 0,
            smooth: VecDeque::new(),
            smooth_first: 0,
            anchor: None,
            given: 0,
            half: ((FLOOR_WINDOW_S * ANALYSIS_FPS) / 2.0).round() as usize,
            step: frames_of(0.5),
        }
    }
}

impl NoiseFloor {
    /// The next frame's level; `out` gets the floors that are now known, in frame order.
    pub(super) fn push(&mut self, level_db: f64, out: &mut impl FnMut(f64)) {
        let last = *self.prefix.back().expect("the sum before the first frame");
        self.prefix.push_back(last + level_db);
        self.pushed += 1;
        // Smoothed levels whose window is all in (it ends SMOOTH_WIDTH / 2 frames later).
        let half = SMOOTH_WIDTH / 2;
        while self.smooth_first + self.smooth.len() + half < self.pushed {
            self.smooth_one(self.pushed);
        }
        // Anchors whose window is all in.
        while self.next_anchor() + self.half < self.smooth_first + self.smooth.len() {
            self.anchor_at(self.next_anchor(), out);
        }
    }

    /// The end of the levels: the floors not given yet.
    pub(super) fn finish(mut self, out: &mut impl FnMut(f64)) {
        let n = self.pushed;
        if n == 0 {
            return;
        }
        while self.smooth_first + self.smooth.len() < n {
            self.smooth_one(n);
        }
        while self.next_anchor() < n {
            self.anchor_at(self.next_anchor(), out);
        }
        // The last frame is an anchor too (a second time where it falls on the grid).
        self.anchor_at(n - 1, out);
        let last = self.anchor.map_or(FLOOR_LIMIT_DB, |a| a.1);
        if self.given < n {
            out(last);
            self.given += 1;
        }
    }

    /// The frame of the next anchor on the 0.5-s grid.
    fn next_anchor(&self) -> usize {
        self.anchor.map_or(0, |(a, _)| a + self.step)
    }

    /// The smoothed level of the next frame, `n` the frames known to exist.
    fn smooth_one(&mut self, n: usize) {
        let i = self.smooth_first + self.smooth.len();
        let half = SMOOTH_WIDTH / 2;
        let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
        let at = |k: usize| self.prefix[k - self.prefix_first];
        self.smooth.push_back((at(b) - at(a)) / (b - a) as f64);
        // the next frame's window starts at most one frame later
        let keep_from = (i + 1).saturating_sub(half);
        while self.prefix_first < keep_from {
            self.prefix.pop_front();
            self.prefix_first += 1;
        }
    }

    /// The anchor at frame `i`, and the floors from the previous anchor up to it.
    fn anchor_at(&mut self, i: usize, out: &mut impl FnMut(f64)) {
        let known = self.smooth_first + self.smooth.len();
        let (a, b) = (i.saturating_sub(self.half), (i + self.half + 1).min(known));
        let first = self.smooth_first;
        let window = &self.smooth.make_contiguous()[a - first..b - first];
        let p = percentile(window, 0.10).unwrap_or(FLOOR_LIMIT_DB);
        let fb = p.max(FLOOR_LIMIT_DB);
        if let Some((a, fa)) = self.anchor {
            for k in a..i {
                out(fa + (fb - fa) * (k - a) as f64 / (i - a).max(1) as f64);
            }
            self.given += i - a;
        }
        self.anchor = Some((i, fb));
        // The next anchor's window, or the last frame's, starts no earlier than this one's.
        while self.smooth_first < a {
            self.smooth.pop_front();
            self.smooth_first += 1;
        }
    }
}

/// The stretches of speech, a frame at a time (with its level, floor and periodicity): frames
/// above the floor by the margin, gaps inside words closed, kept where enough of them are voiced,
/// then gaps under [`BRIDGE_S`] bridged and stretches under [`MIN_SPEECH_S`] dropped. It holds the
/// kept stretches (a few a second of speech), not the frames.
#[derive(Debug)]
pub(super) struct SpeechRuns {
    /// The recording's loud level; `None`: too little range above its floor for any speech.
    loud: Option<f64>,
    frame: usize,
    /// Voiced frames before `frame`.
    voiced: usize,
    /// The active stretch going on: its first frame and the voiced frames before it.
    open: Option<(usize, usize)>,
    /// The last active stretch (gaps inside words closed), which the next may still join:
    /// (first, voiced before, after, voiced before after).
    pending: Option<(usize, usize, usize, usize)>,
    kept: Vec<(usize, usize)>,
}

impl SpeechRuns {
    /// For a recording whose floors have the median `floor_typ` and whose levels the 97th
    /// percentile `loud` (dB).
    pub(super) fn new(floor_typ: f64, loud: f64) -> SpeechRuns {
        let too_flat = loud - floor_typ < MIN_RANGE_DB || loud < ABSOLUTE_GATE_DB;
        SpeechRuns {
            loud: (!too_flat).then_some(loud),
            frame: 0,
            voiced: 0,
            open: None,
            pending: None,
            kept: Vec::new(),
        }
    }

    /// The next frame.
    pub(super) fn push(&mut self, level_db: f64, floor_db: f64, periodicity: f64) {
        let Some(loud) = self.loud else {
            self.frame += 1;
            return;
        };
        let margin = MIN_MARGIN_DB.max(MARGIN_FRACTION * (loud - floor_db));
        let active = level_db > floor_db + margin && level_db > ABSOLUTE_GATE_DB;
        match (active, self.open) {
            (true, None) => self.open = Some((self.frame, self.voiced)),
            (false, Some(_)) => self.close(),
            _ => {}
        }
        self.voiced += usize::from(periodicity >= VOICED_PERIODICITY);
        self.frame += 1;
    }

    /// The end of the recording: the stretches of speech as (first frame, frame after).
    pub(super) fn finish(mut self) -> Vec<(usize, usize)> {
        self.close();
        self.flush();
        let mut bridged: Vec<(usize, usize)> = Vec::with_capacity(self.kept.len());
        for (a, b) in self.kept {
            match bridged.last_mut() {
                Some(last) if a - last.1 < frames_of(BRIDGE_S) => last.1 = b,
                _ => bridged.push((a, b)),
            }
        }
        bridged.retain(|&(a, b)| b - a >= frames_of(MIN_SPEECH_S));
        bridged
    }

    /// The active stretch going on ends before this frame.
    fn close(&mut self) {
        let Some((a, va)) = self.open.take() else {
            return;
        };
        let (b, vb) = (self.frame, self.voiced);
        match &mut self.pending {
            Some(p) if a - p.2 < frames_of(WORD_GAP_S) => (p.2, p.3) = (b, vb),
            _ => {
                self.flush();
                self.pending = Some((a, va, b, vb));
            }
        }
    }

    /// The last active stretch can join no other: kept if enough of it is voiced.
    fn flush(&mut self) {
        if let Some((a, va, b, vb)) = self.pending.take()
            && vb - va >= frames_of(MIN_VOICED_S)
        {
            self.kept.push((a, b));
        }
    }
}

/// `frames` flags, true inside the `runs` (first, after).
pub(super) fn mask_of(runs: &[(usize, usize)], frames: usize) -> Vec<bool> {
    let mut mask = vec![false; frames];
    for &(a, b) in runs {
        mask[a..b].iter_mut().for_each(|s| *s = true);
    }
    mask
}

/// Values that compare as `f64::total_cmp` compares them, as unsigned integers.
fn key(v: f64) -> u64 {
    let bits = v.to_bits();
    if bits >> 63 == 1 {
        !bits
    } else {
        bits | 1 << 63
    }
}

fn value(key: u64) -> f64 {
    f64::from_bits(if key >> 63 == 1 {
        key & !(1 << 63)
    } else {
        !key
    })
}

/// Groups of values at most this large are collected and selected in memory.
const COLLECT: usize = 1 << 16;
/// Bits of the key a histogram pass looks at.
const RADIX_BITS: u32 = 16;

/// The percentiles `qs` (as [`percentile`]: linear interpolation between order statistics) of
/// `n` values that `pass` reads out, as often as asked, in the same order each time, holding a
/// few hundred kilobytes whatever `n`: a histogram of the top 16 bits of each value's order key
/// finds the group of each wanted order statistic, the next pass narrows it (or collects it, once
/// it is small). `None` for each `q` without values; the bits of the in-memory percentiles.
pub(super) fn percentiles_in_passes<E>(
    n: usize,
    qs: &[f64],
    mut pass: impl FnMut(&mut dyn FnMut(f64)) -> Result<(), E>,
) -> Result<Vec<Option<f64>>, E> {
    if n == 0 {
        return Ok(vec![None; qs.len()]);
    }
    let positions: Vec<(usize, f64)> = qs
        .iter()
        .map(|q| {
            let pos = q.clamp(0.0, 1.0) * (n - 1) as f64;
            (pos.floor() as usize, pos.fract())
        })
        .collect();
    let mut ranks: Vec<usize> = positions
        .iter()
        .flat_map(|&(i, _)| [i, (i + 1).min(n - 1)])
        .collect();
    ranks.sort_unstable();
    ranks.dedup();
    let stats = order_statistics(n, &ranks, &mut pass)?;
    let at = |rank: usize| value(stats[ranks.binary_search(&rank).expect("a wanted rank")]);
    Ok(positions
        .iter()
        .map(|&(i, frac)| {
            let v = at(i);
            Some(if i + 1 < n {
                v + frac * (at(i + 1) - v)
            } else {
                v
            })
        })
        .collect())
}

/// What a pass does for one wanted order statistic.
enum Narrowing {
    Histogram(Vec<u64>),
    Collect(Vec<u64>),
}

/// The keys of the values at `ranks` (0-based, in sorted order) of the `n` values `pass` reads.
fn order_statistics<E>(
    n: usize,
    ranks: &[usize],
    pass: &mut impl FnMut(&mut dyn FnMut(f64)) -> Result<(), E>,
) -> Result<Vec<u64>, E> {
    // per rank: the key bits known (prefix, how many), the rank inside the values that share
    // them, and how many do
    let mut state: Vec<(u64, u32, usize, usize)> = ranks.iter().map(|&r| (0, 0, r, n)).collect();
    let mut found: Vec<Option<u64>> = vec![None; ranks.len()];
    while found.iter().any(Option::is_none) {
        let mut work: Vec<(usize, Narrowing)> = (0..ranks.len())
            .filter(|&k| found[k].is_none())
            .map(|k| {
                let group = state[k].3;
                let narrowing = if group <= COLLECT {
                    Narrowing::Collect(Vec::with_capacity(group))
                } else {
                    Narrowing::Histogram(vec![0; 1 << RADIX_BITS])
                };
                (k, narrowing)
            })
            .collect();
        pass(&mut |v| {
            let key = key(v);
            for (k, narrowing) in &mut work {
                let (prefix, bits, _, _) = state[*k];
                if bits > 0 && key >> (64 - bits) != prefix >> (64 - bits) {
                    continue;
                }
                match narrowing {
                    Narrowing::Collect(keys) => keys.push(key),
                    Narrowing::Histogram(counts) => {
                        counts[((key >> (64 - RADIX_BITS - bits)) & 0xffff) as usize] += 1;
                    }
                }
            }
        })?;
        for (k, narrowing) in work {
            let (prefix, bits, rank, _) = state[k];
            match narrowing {
                Narrowing::Collect(mut keys) => {
                    assert!(rank < keys.len(), "a pass read fewer values than the last");
                    found[k] = Some(*keys.select_nth_unstable(rank).1);
                }
                Narrowing::Histogram(counts) => {
                    let mut below = 0;
                    let (bucket, count) = counts
                        .iter()
                        .enumerate()
                        .find_map(|(b, &c)| {
                            let c = c as usize;
                            if rank < below + c {
                                Some((b, c))
                            } else {
                                below += c;
                                None
                            }
                        })
                        .expect("a pass read fewer values than the last");
                    let bits = bits + RADIX_BITS;
                    let prefix = prefix | (bucket as u64) << (64 - bits);
                    state[k] = (prefix, bits, rank - below, count);
                    if bits == 64 {
                        found[k] = Some(prefix);
                    }
                }
            }
        }
    }
    Ok(found.into_iter().map(|k| k.expect("found")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u64) -> Vec<f64> {
        let mut state = seed;
        (0..len)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                match state >> 60 {
                    0 => -95.0,
                    1 => -0.0,
                    2 => 0.0,
                    3 => f64::NEG_INFINITY,
                    _ => -60.0 + (state >> 11) as f64 / (1u64 << 53) as f64 * 50.0,
                }
            })
            .collect()
    }

    #[test]
    fn percentiles_in_passes_are_the_in_memory_percentiles() {
        let qs = [0.0, 0.1, 0.5, 0.95, 0.97, 1.0];
        // small (collected at once), and larger than a collected group (a histogram pass first)
        for (len, seed) in [(1, 1), (2, 2), (7, 3), (1000, 4), (3 * COLLECT + 17, 5)] {
            let v = values(len, seed);
            let mut passes = 0;
            let got = percentiles_in_passes(v.len(), &qs, |f| {
                passes += 1;
                v.iter().for_each(|&x| f(x));
                Ok::<(), ()>(())
            })
            .unwrap();
            for (q, got) in qs.iter().zip(got) {
                let want = percentile(&v, *q).unwrap();
                assert_eq!(
                    got.unwrap().to_bits(),
                    want.to_bits(),
                    "{len} values, q {q}"
                );
            }
            assert!(
                passes <= if len > COLLECT { 4 } else { 1 },
                "{passes} passes"
            );
        }
        // many equal values: the histograms narrow down to the last bit
        let v = vec![-42.5; COLLECT + 5];
        let got = percentiles_in_passes(v.len(), &[0.5], |f| {
            v.iter().for_each(|&x| f(x));
            Ok::<(), ()>(())
        });
        assert_eq!(got, Ok(vec![Some(-42.5)]));
        assert_eq!(
            percentiles_in_passes(0, &[0.5], |_| Ok::<(), ()>(())),
            Ok(vec![None])
        );
    }

    #[test]
    fn the_order_key_sorts_as_total_cmp() {
        let mut v = values(5000, 9);
        v.extend([
            f64::INFINITY,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            f64::NAN,
        ]);
        let mut by_key = v.clone();
        by_key.sort_by_key(|&x| key(x));
        v.sort_by(f64::total_cmp);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&by_key), bits(&v));
        assert!(v.iter().all(|&x| value(key(x)).to_bits() == x.to_bits()));
    }

    #[test]
    fn gaps_inside_words_and_short_pauses_are_bridged_and_short_stretches_dropped() {
        // floor -60 dB, loud -20 dB: frames at -30 dB are active (margin 8 dB)
        let mut runs = SpeechRuns::new(-60.0, -20.0);
        let pattern: Vec<(bool, f64)> = [
            // 10 voiced active frames, a 4-frame gap (a word's), 10 more: one stretch
            (10, true, 0.9),
            (4, false, 0.0),
            (10, true, 0.9),
            // a 20-frame pause (under the 25-frame bridge), then 12 frames
            (20, false, 0.0),
            (12, true, 0.9),
            // a long pause, then a short active burst: voiced, but alone under 0.1 s
            (100, false, 0.0),
            (8, true, 0.9),
            (100, false, 0.0),
            // loud but unvoiced: not speech
            (30, true, 0.1),
            (5, false, 0.0),
        ]
        .iter()
        .flat_map(|&(n, active, p)| std::iter::repeat_n((active, p), n))
        .collect();
        for &(active, p) in &pattern {
            runs.push(if active { -30.0 } else { -60.0 }, -60.0, p);
        }
        assert_eq!(runs.finish(), [(0, 56)]);
        // without the range for speech, nothing is
        let mut flat = SpeechRuns::new(-60.0, -55.0);
        for _ in 0..50 {
            flat.push(-30.0, -60.0, 0.9);
        }
        assert!(flat.finish().is_empty());
    }
}
