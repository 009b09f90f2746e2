//! Average jerk / acceleration and the histograms of moving distance (the GENEA 2020 scripts
//! `calk_jerk_or_acceleration.py`, `calc_histogram.py`, `hellinger_distance.py`).

use serde::Serialize;

use crate::error::{Error, Result};
use crate::motion::Motion;

/// `||Δⁿ p[t, j]|| · fpsⁿ` for every frame t of `np.diff(P, n, axis=0)` and joint j,
/// row-major `(T − n, J)`: speed (n = 1, cm/s), acceleration (n = 2), jerk (n = 3).
pub fn derivative_norms(motion: &Motion, order: usize) -> Vec<f64> {
    let t_len = motion.num_frames();
    let j_len = motion.num_joints();
    if t_len <= order {
        return Vec::new();
    }
    // np.diff(n) applied n times: binomial weights with alternating signs.
    let weights: Vec<f64> = (0..=order)
        .map(|k| {
            let binom = (0..k).fold(1.0, |acc, i| acc * (order - i) as f64 / (i + 1) as f64);
            if (order - k).is_multiple_of(2) {
                binom
            } else {
                -binom
            }
        })
        .collect();
    let scale = motion.fps().powi(order as i32);
    let mut out = Vec::with_capacity((t_len - order) * j_len);
    for t in 0..t_len - order {
        for j in 0..j_len {
            let mut d = [0.0; 3];
            for (k, w) in weights.iter().enumerate() {
                let p = motion.frame(t + k)[j];
                for c in 0..3 {
                    d[c] += w * p[c];
                }
            }
            out.push((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * scale);
        }
    }
    out
}

/// Mean over frames of `||Δⁿ p||·fpsⁿ` per joint, then mean over all joints (hips included).
pub fn average_derivative(motion: &Motion, order: usize, what: &str) -> Result<f64> {
    if motion.num_frames() <= order {
        return Err(Error::TooShort {
            what: what.to_string(),
            frames: motion.num_frames(),
            needed: order + 1,
        });
    }
    let norms = derivative_norms(motion, order);
    let rows = (norms.len() / motion.num_joints()) as f64;
    // Mean over t per joint then over joints equals the grand mean (equal counts per joint);
    // spelled out to mirror the reference's order of operations.
    let j_len = motion.num_joints();
    let per_joint: Vec<f64> = (0..j_len)
        .map(|j| norms.iter().skip(j).step_by(j_len).sum::<f64>() / rows)
        .collect();
    Ok(per_joint.iter().sum::<f64>() / j_len as f64)
}

/// Average jerk of one sequence (cm/s³).
pub fn average_jerk(motion: &Motion, what: &str) -> Result<f64> {
    average_derivative(motion, 3, what)
}

/// Average acceleration of one sequence (cm/s²).
pub fn average_acceleration(motion: &Motion, what: &str) -> Result<f64> {
    average_derivative(motion, 2, what)
}

/// `np.arange(0, upper + width, width)`: the bin edges of the reference (upper = 59 in 2020).
pub fn bin_edges(width: f64, upper: f64) -> Vec<f64> {
    let stop = upper + width;
    let n = (stop / width).ceil().max(0.0) as usize;
    (0..n).map(|i| i as f64 * width).collect()
}

/// Per-joint histograms of a derivative norm, accumulated over files, as `np.histogram` counts
/// (`[e_i, e_i+1)`, the last bin closed, values outside the edges dropped).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Histogram {
    /// Bin edges (`bins + 1` values).
    pub edges: Vec<f64>,
    /// `counts[j][b]`: joint j, bin b.
    pub counts: Vec<Vec<u64>>,
}

impl Histogram {
    /// Empty histograms for `num_joints` joints over `edges`.
    pub fn new(edges: Vec<f64>, num_joints: usize) -> Histogram {
        let bins = edges.len().saturating_sub(1);
        Histogram {
            edges,
            counts: vec![vec![0; bins]; num_joints],
        }
    }

    /// Add the derivative norms of one file, dropping its first `skip_joints` joints
    /// (the GENEA 2020 scripts: `[:, 2:]`, "hips which are fixed").
    pub fn add(&mut self, motion: &Motion, order: usize, skip_joints: usize) -> Result<()> {
        let j_len = motion.num_joints();
        if j_len < skip_joints || j_len - skip_joints != self.counts.len() {
            return Err(Error::Shape(format!(
                "histogram of {} joints cannot take a motion of {j_len} joints minus {skip_joints}",
                self.counts.len()
            )));
        }
        let norms = derivative_norms(motion, order);
        for row in norms.chunks_exact(j_len) {
            for (j, &v) in row[skip_joints..].iter().enumerate() {
                self.count(j, v);
            }
        }
        Ok(())
    }

    /// Count one value of column `column` (dropped outside the edges).
    pub fn count(&mut self, column: usize, value: f64) {
        if let Some(b) = bin_of(&self.edges, value) {
            self.counts[column][b] += 1;
        }
    }

    /// The "Total" column: counts summed over joints.
    pub fn total(&self) -> Vec<u64> {
        self.sum_of(&(0..self.counts.len()).collect::<Vec<_>>())
    }

    /// Counts summed over the given joints (e.g. the two wrists).
    pub fn sum_of(&self, joints: &[usize]) -> Vec<u64> {
        let bins = self.edges.len().saturating_sub(1);
        let mut out = vec![0; bins];
        for &j in joints {
            for (o, c) in out.iter_mut().zip(&self.counts[j]) {
                *o += c;
            }
        }
        out
    }
}

/// The bin of `v` with numpy's rule: `e_i ≤ v < e_i+1`, and `v == e_last` in the last bin.
fn bin_of(edges: &[f64], v: f64) -> Option<usize> {
    let last = *edges.last()?;
    if edges.len() < 2 || v.is_nan() || v < edges[0] || v > last {
        return None;
    }
    if v == last {
        return Some(edges.len() - 2);
    }
    Some(edges.partition_point(|&e| e <= v) - 1)
}

/// Hellinger distance `sqrt(1 − Σ sqrt(p̂·q̂))` with `p̂ = h / Σh`; `None` if a histogram is empty.
/// The sum is computed as `Σ sqrt(a·b) / sqrt(Σa·Σb)` so that identical histograms give exactly 0
/// (numpy's order of operations leaves ~1e-8 there from rounding), and clamped at 0 against NaN.
pub fn hellinger(a: &[u64], b: &[u64]) -> Option<f64> {
    let sa: u64 = a.iter().sum();
    let sb: u64 = b.iter().sum();
    if sa == 0 || sb == 0 || a.len() != b.len() {
        return None;
    }
    let bc: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 * y as f64).sqrt())
        .sum::<f64>()
        / (sa as f64 * sb as f64).sqrt();
    Some((1.0 - bc).max(0.0).sqrt())
}

/// L1 diversity of one sequence: `Σ_t Σ_d |x_td − mean_t(x_d)| / T` over the flattened positions
/// (BEAT's `L1div`).
pub fn l1_diversity(motion: &Motion) -> f64 {
    let t_len = motion.num_frames();
    if t_len == 0 {
        return 0.0;
    }
    let j_len = motion.num_joints();
    let mut mean = vec![[0.0; 3]; j_len];
    for t in 0..t_len {
        for (m, p) in mean.iter_mut().zip(motion.frame(t)) {
            for c in 0..3 {
                m[c] += p[c];
            }
        }
    }
    for m in &mut mean {
        for v in m.iter_mut() {
            *v /= t_len as f64;
        }
    }
    let mut sum = 0.0;
    for t in 0..t_len {
        for (m, p) in mean.iter().zip(motion.frame(t)) {
            sum += (0..3).map(|c| (p[c] - m[c]).abs()).sum::<f64>();
        }
    }
    sum / t_len as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(fps: f64, frames: usize, velocity: [f64; 3]) -> Motion {
        let data = (0..frames)
            .flat_map(|t| {
                let t = t as f64 / fps;
                [
                    [velocity[0] * t, velocity[1] * t, velocity[2] * t],
                    [1.0, 2.0, 3.0],
                ]
            })
            .collect();
        Motion::new(fps, 2, data).unwrap()
    }

    #[test]
    fn constant_velocity_has_zero_acceleration_and_jerk() {
        let m = line(20.0, 12, [3.0, -4.0, 0.0]);
        assert!(average_acceleration(&m, "seq").unwrap().abs() < 1e-9);
        assert!(average_jerk(&m, "seq").unwrap().abs() < 1e-9);
        // speed of joint 0 is 5 cm/s, joint 1 is still.
        let v = derivative_norms(&m, 1);
        assert_eq!(v.len(), 11 * 2);
        assert!(
            v.chunks(2)
                .all(|r| (r[0] - 5.0).abs() < 1e-9 && r[1] == 0.0)
        );
    }

    #[test]
    fn jerk_of_a_cubic_is_six_times_its_coefficient() {
        // x = c·t³ → jerk 6c everywhere; joint 1 still → mean over joints = 3c.
        let fps = 10.0;
        let c = 2.0;
        let data = (0..8)
            .flat_map(|t| {
                let t = t as f64 / fps;
                [[c * t * t * t, 0.0, 0.0], [0.0; 3]]
            })
            .collect();
        let m = Motion::new(fps, 2, data).unwrap();
        assert!((average_jerk(&m, "cubic").unwrap() - 3.0 * c).abs() < 1e-9);
        // acceleration of x = c t³ is 6ct; the second difference at frame k is 6c(k+1)h³ / h².
        let acc = average_acceleration(&m, "cubic").unwrap();
        let want: f64 = (0..6).map(|k| 6.0 * c * (k + 1) as f64 / fps).sum::<f64>() / 6.0 / 2.0;
        assert!((acc - want).abs() < 1e-9, "{acc} vs {want}");
    }

    #[test]
    fn too_short_sequences_name_themselves() {
        let m = line(20.0, 3, [1.0, 0.0, 0.0]);
        let err = average_jerk(&m, "a.bvh").unwrap_err();
        assert_eq!(err.to_string(), "a.bvh: 3 frames, at least 4 needed");
    }

    #[test]
    fn bin_edges_match_numpy_arange() {
        let e = bin_edges(1.0, 59.0);
        assert_eq!(e.len(), 60);
        assert_eq!((e[0], e[59]), (0.0, 59.0));
        assert_eq!(bin_edges(0.5, 2.0), vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    }

    #[test]
    fn histogram_counts_known_speeds_with_numpy_edge_rules() {
        // Speeds of joint 2 (after dropping 2 hips): 0.5, 1.0, 3.75, 59.0, 70 → bins 0, 1, 3, 58, dropped.
        let fps = 1.0;
        let xs = [0.0, 0.5, 1.5, 5.25, 64.25, 134.25];
        let data = xs
            .iter()
            .flat_map(|&x| [[0.0; 3], [0.0; 3], [x, 0.0, 0.0]])
            .collect();
        let m = Motion::new(fps, 3, data).unwrap();
        let mut h = Histogram::new(bin_edges(1.0, 59.0), 1);
        h.add(&m, 1, 2).unwrap();
        let mut want = vec![0u64; 59];
        want[0] = 1;
        want[1] = 1;
        want[3] = 1;
        want[58] = 1;
        assert_eq!(h.counts[0], want);
        assert_eq!(h.total(), want);
    }

    #[test]
    fn hellinger_of_known_histograms() {
        assert_eq!(hellinger(&[1, 2, 3], &[1, 2, 3]), Some(0.0));
        assert_eq!(
            hellinger(&[2, 4, 6], &[1, 2, 3]).map(|h| h < 1e-7),
            Some(true)
        );
        assert_eq!(
            hellinger(&[3, 17, 250, 1, 9], &[3, 17, 250, 1, 9]),
            Some(0.0)
        );
        // disjoint supports → 1
        assert_eq!(hellinger(&[1, 0], &[0, 1]), Some(1.0));
        // p = (1/2, 1/2), q = (1, 0): sqrt(1 − sqrt(1/2))
        let h = hellinger(&[1, 1], &[1, 0]).unwrap();
        assert!((h - (1.0 - 0.5f64.sqrt()).sqrt()).abs() < 1e-15);
        assert_eq!(hellinger(&[0, 0], &[1, 0]), None);
    }

    #[test]
    fn l1_diversity_of_a_two_frame_motion() {
        // Frames x = 0 and x = 2 (one joint): mean 1, Σ|x − 1| = 2 over 2 frames → 1.
        let m = Motion::new(20.0, 1, vec![[0.0, 5.0, 0.0], [2.0, 5.0, 0.0]]).unwrap();
        assert_eq!(l1_diversity(&m), 1.0);
        let still = Motion::new(20.0, 1, vec![[1.0, 2.0, 3.0]; 4]).unwrap();
        assert_eq!(l1_diversity(&still), 0.0);
    }
}
