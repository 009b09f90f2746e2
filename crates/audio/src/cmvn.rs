//! Cepstral mean and variance normalisation: each MFCC coefficient of a recording shifted and
//! scaled to mean 0 and standard deviation 1 over the recording, so that the gain and the channel
//! (microphone, room, telephone band) move the features much less. Optional, recorded in a model's
//! bundle: the original FineMotion models read raw MFCCs.

use serde::{Deserialize, Serialize};

use crate::context::SILENCE_VECTOR;
use crate::mfcc::{Features, NUM_COEFFS};
use crate::spill::Spill;

/// A coefficient that varies less than this over a recording (digital silence) is only shifted.
const MIN_STD: f64 = 1e-2;

/// How MFCC frames are normalised before a model reads them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CepstralNormalisation {
    /// Raw MFCCs, as the original.
    #[default]
    None,
    /// Mean 0 and standard deviation 1 per coefficient over each whole recording.
    PerRecording,
}

impl CepstralNormalisation {
    /// Normalise `features` in place; returns the frame that pads context windows past the ends
    /// of the audio: the silence vector for raw features, else the recording's own quietest frame
    /// (lowest c0, the log energy), normalised — digital silence normalised with the recording's
    /// statistics would depend on its level, which the normalisation is there to remove.
    pub fn apply(self, features: &mut Features) -> [f64; NUM_COEFFS] {
        self.apply_with_stats(features).0
    }

    /// [`CepstralNormalisation::apply`], also returning the statistics it normalised with (for
    /// frames normalised later the same way).
    pub fn apply_with_stats(
        self,
        features: &mut Features,
    ) -> ([f64; NUM_COEFFS], Option<CepstralStats>) {
        match self {
            CepstralNormalisation::None => (SILENCE_VECTOR, None),
            CepstralNormalisation::PerRecording => {
                let stats = CepstralStats::of(features);
                let mut quietest = Quietest::default();
                for frame in features.data.chunks_exact_mut(NUM_COEFFS) {
                    stats.normalise(frame);
                    quietest.add(frame);
                }
                (quietest.frame, Some(stats))
            }
        }
    }

    /// [`CepstralNormalisation::apply_with_stats`] for frames held in a [`Spill`], which stay as
    /// they are: the padding frame and the statistics to normalise each with
    /// ([`CepstralStats::normalise`]) as it is read, in three passes over the frames. The same
    /// bits as the in-memory normalisation.
    pub fn of_spill(
        self,
        frames: &mut Spill,
    ) -> std::io::Result<([f64; NUM_COEFFS], Option<CepstralStats>)> {
        assert_eq!(frames.width(), NUM_COEFFS, "rows of MFCC frames");
        match self {
            CepstralNormalisation::None => Ok((SILENCE_VECTOR, None)),
            CepstralNormalisation::PerRecording => {
                let n = frames.rows();
                let stats = CepstralStats::of_passes(n, |f| frames.read_rows(f))?;
                let mut quietest = Quietest::default();
                let mut frame = [0.0; NUM_COEFFS];
                frames.read_rows(|r| {
                    frame.copy_from_slice(r);
                    stats.normalise(&mut frame);
                    quietest.add(&frame);
                })?;
                Ok((quietest.frame, Some(stats)))
            }
        }
    }
}

/// The first frame of lowest c0 (zeros before any frame).
#[derive(Default)]
struct Quietest {
    frame: [f64; NUM_COEFFS],
    seen: bool,
}

impl Quietest {
    fn add(&mut self, frame: &[f64]) {
        if !self.seen || frame[0].total_cmp(&self.frame[0]).is_lt() {
            self.frame.copy_from_slice(frame);
            self.seen = true;
        }
    }
}

impl std::fmt::Display for CepstralNormalisation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CepstralNormalisation::None => "none",
            CepstralNormalisation::PerRecording => "per-recording",
        })
    }
}

/// Mean and standard deviation (population) of each coefficient over a recording's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CepstralStats {
    /// Mean per coefficient.
    pub mean: [f64; NUM_COEFFS],
    /// Standard deviation per coefficient, at least [`MIN_STD`].
    pub std: [f64; NUM_COEFFS],
}

impl CepstralStats {
    /// The statistics of `features` (mean 0, std 1 without frames).
    pub fn of(features: &Features) -> CepstralStats {
        let passes = CepstralStats::of_passes(features.frames, |f| {
            features.data.chunks_exact(NUM_COEFFS).for_each(f);
            Ok::<(), std::convert::Infallible>(())
        });
        match passes {
            Ok(stats) => stats,
            Err(never) => match never {},
        }
    }

    /// The statistics of `frames` frames that `pass` gives, in order, to the function it is
    /// handed (twice: the mean, then the variance about it).
    pub fn of_passes<E>(
        frames: usize,
        mut pass: impl FnMut(&mut dyn FnMut(&[f64])) -> Result<(), E>,
    ) -> Result<CepstralStats, E> {
        let n = frames.max(1) as f64;
        let mut mean = [0.0; NUM_COEFFS];
        pass(&mut |frame| {
            for (m, v) in mean.iter_mut().zip(frame) {
                *m += v / n;
            }
        })?;
        let mut var = [0.0; NUM_COEFFS];
        pass(&mut |frame| {
            for ((s, v), m) in var.iter_mut().zip(frame).zip(&mean) {
                *s += (v - m) * (v - m) / n;
            }
        })?;
        Ok(CepstralStats {
            mean,
            std: var.map(|v| v.sqrt().max(MIN_STD)),
        })
    }

    /// `(frame − mean) / std`, in place.
    pub fn normalise(&self, frame: &mut [f64]) {
        for ((v, m), s) in frame.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }
}

/// [`CepstralStats`] of the frames seen so far, for audio that has no end yet (a live source):
/// Welford's running mean and (population) variance per coefficient.
#[derive(Debug, Clone, Default)]
pub struct RunningCepstralStats {
    count: usize,
    mean: [f64; NUM_COEFFS],
    m2: [f64; NUM_COEFFS],
}

impl RunningCepstralStats {
    /// Add one frame.
    pub fn push(&mut self, frame: &[f64]) {
        self.count += 1;
        let n = self.count as f64;
        for ((m, s), &v) in self.mean.iter_mut().zip(&mut self.m2).zip(frame) {
            let d = v - *m;
            *m += d / n;
            *s += d * (v - *m);
        }
    }

    /// Frames seen.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The statistics so far (mean 0, std 1 before any frame).
    pub fn current(&self) -> CepstralStats {
        if self.count == 0 {
            return CepstralStats {
                mean: [0.0; NUM_COEFFS],
                std: [1.0; NUM_COEFFS],
            };
        }
        let n = self.count as f64;
        CepstralStats {
            mean: self.mean,
            std: self.m2.map(|s| (s / n).sqrt().max(MIN_STD)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_statistics_converge_to_the_recording_statistics() {
        let f = features(&[[1.0, 4.0], [3.0, -2.0], [8.0, 0.5], [-1.0, 2.0]]);
        let mut running = RunningCepstralStats::default();
        for frame in f.data.chunks_exact(NUM_COEFFS) {
            running.push(frame);
        }
        let (a, b) = (running.current(), CepstralStats::of(&f));
        for k in 0..NUM_COEFFS {
            assert!((a.mean[k] - b.mean[k]).abs() < 1e-12);
            assert!((a.std[k] - b.std[k]).abs() < 1e-12);
        }
        assert_eq!(
            RunningCepstralStats::default().current().std,
            [1.0; NUM_COEFFS]
        );
    }

    #[test]
    fn a_spill_normalises_to_the_bits_of_the_features_in_memory() {
        // ties for the quietest frame (c0 = -4 twice: the first is the padding), values whose
        // sums round, and frames to the file and in memory
        let rows: Vec<[f64; 2]> = (0..5000)
            .map(|i| {
                let x = f64::from(i);
                [
                    if i % 997 == 3 {
                        -4.0
                    } else {
                        (x * 0.37).sin() * 3.1
                    },
                    x.sqrt() * 1e-3 + 0.1,
                ]
            })
            .collect();
        for recipe in [
            CepstralNormalisation::None,
            CepstralNormalisation::PerRecording,
        ] {
            for limit in [0, usize::MAX] {
                let mut f = features(&rows);
                let mut spill = Spill::with_limit(NUM_COEFFS, limit);
                spill.push(&f.data).unwrap();
                let (want_padding, want_stats) = recipe.apply_with_stats(&mut f);
                let (padding, stats) = recipe.of_spill(&mut spill).unwrap();
                assert_eq!(padding.map(f64::to_bits), want_padding.map(f64::to_bits));
                assert_eq!(stats, want_stats);
                let mut normalised = spill.to_vec().unwrap();
                if let Some(stats) = stats {
                    normalised
                        .chunks_exact_mut(NUM_COEFFS)
                        .for_each(|r| stats.normalise(r));
                }
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&normalised), bits(&f.data), "{recipe} limit {limit}");
            }
        }
    }

    fn features(rows: &[[f64; 2]]) -> Features {
        let data = rows
            .iter()
            .flat_map(|r| {
                let mut f = [7.0; NUM_COEFFS];
                f[0] = r[0];
                f[1] = r[1];
                f
            })
            .collect();
        Features {
            frames: rows.len(),
            data,
        }
    }

    #[test]
    fn each_coefficient_gets_mean_zero_and_unit_deviation() {
        let mut f = features(&[[1.0, 10.0], [3.0, 20.0], [5.0, 30.0], [7.0, 40.0]]);
        let padding = CepstralNormalisation::PerRecording.apply(&mut f);
        // c0: mean 4, population std √5; c1: mean 25, std √125; the constant 7s become 0.
        let s5 = 5f64.sqrt();
        assert!((f.frame(0)[0] + 3.0 / s5).abs() < 1e-12);
        assert!((f.frame(3)[1] - 15.0 / 125f64.sqrt()).abs() < 1e-12);
        assert!(
            f.data
                .chunks(NUM_COEFFS)
                .all(|r| r[2..].iter().all(|&v| v == 0.0))
        );
        // The padding is the quietest frame (c0 = 1), normalised.
        assert_eq!(padding, *f.frame(0).first_chunk::<NUM_COEFFS>().unwrap());
    }

    #[test]
    fn a_gain_change_leaves_the_normalised_cepstrum_unchanged() {
        // A gain of g adds 2·ln g to c0 (the log energy) and shifts the log filterbank, which the DCT
        // puts into c0 only: per-recording normalisation removes both.
        let rows = [[1.0, 10.0], [3.0, 20.0], [5.0, 35.0]];
        let mut a = features(&rows);
        let mut b = features(&rows.map(|r| [r[0] + 2.0 * 4.0f64.ln(), r[1]]));
        let pa = CepstralNormalisation::PerRecording.apply(&mut a);
        let pb = CepstralNormalisation::PerRecording.apply(&mut b);
        for (x, y) in a.data.iter().zip(&b.data).chain(pa.iter().zip(&pb)) {
            assert!((x - y).abs() < 1e-12);
        }
    }

    #[test]
    fn none_leaves_the_features_and_pads_with_the_silence_vector() {
        let mut f = features(&[[1.0, 2.0]]);
        let before = f.clone();
        assert_eq!(CepstralNormalisation::None.apply(&mut f), SILENCE_VECTOR);
        assert_eq!(f, before);
    }
}
