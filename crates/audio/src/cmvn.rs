//! Cepstral mean and variance normalisation: each MFCC coefficient of a recording shifted and
//! scaled to mean 0 and standard deviation 1 over the recording, so that the gain and the channel
//! (microphone, room, telephone band) move the features much less. Optional, recorded in a model's
//! bundle: the original FineMotion models read raw MFCCs.

use serde::{Deserialize, Serialize};

use crate::context::SILENCE_VECTOR;
use crate::mfcc::{Features, NUM_COEFFS};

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
                for frame in features.data.chunks_exact_mut(NUM_COEFFS) {
                    stats.normalise(frame);
                }
                let mut padding = [0.0; NUM_COEFFS];
                if let Some(quietest) = features
                    .data
                    .chunks_exact(NUM_COEFFS)
                    .min_by(|a, b| a[0].total_cmp(&b[0]))
                {
                    padding.copy_from_slice(quietest);
                }
                (padding, Some(stats))
            }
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
        let n = features.frames.max(1) as f64;
        let mut mean = [0.0; NUM_COEFFS];
        for frame in features.data.chunks_exact(NUM_COEFFS) {
            for (m, v) in mean.iter_mut().zip(frame) {
                *m += v / n;
            }
        }
        let mut var = [0.0; NUM_COEFFS];
        for frame in features.data.chunks_exact(NUM_COEFFS) {
            for ((s, v), m) in var.iter_mut().zip(frame).zip(&mean) {
                *s += (v - m) * (v - m) / n;
            }
        }
        CepstralStats {
            mean,
            std: var.map(|v| v.sqrt().max(MIN_STD)),
        }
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
