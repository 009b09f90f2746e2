//! `evaluate --compat genea2020`: the numbers the official GENEA 2020 numerical evaluation scripts
//! output, their quirks included.
//!
//! The default evaluation ([`crate::report`]) computes each metric as its formula intends. The
//! published scripts (genea-workshop `genea_numerical_evaluations`, branch 2020, and gesticulator's
//! `obj_evaluation/calc_errors.py`) differ from that in a few places, and papers report what the
//! scripts printed. This module reproduces those outputs from the same joint positions:
//!
//! - **20 fps** is assumed for every file (speeds ×20, accelerations ×20², jerks ×20³), whatever its
//!   `Frame Time`.
//! - **Acceleration histogram**: the scripts hand the un-flattened `(T, J−2, 3)` array to a function
//!   written for flattened rows, so each of its `(J−2) div 3` "joints" is the Frobenius norm of the
//!   second differences of three consecutive points; the last `(J−2) mod 3` points are ignored.
//! - **Hellinger**: the "wrist" histogram is CSV column −2 plus column −5 (by position, whatever
//!   joints they are), divided bin by bin by the `Total` column; an empty bin gives 0/0 = NaN, and
//!   NaN propagates to the distance.
//! - **CCA**: scikit-learn's `CCA(n_components=1)` (NIPALS, mode B, `max_iter` 500, `tol` 1e-6,
//!   `scale=True` with ddof 1, pseudo-inverses that keep singular values above `1e6·ε` of the
//!   largest) after dropping near-constant columns, then `pearsonr` of the two scores. NIPALS may stop
//!   before it converges, so this is not always the first canonical correlation. A sequence with no
//!   moving column makes scikit-learn raise, and then the scripts print nothing for that system.
//! - **APE / MAE**: the `±` is the std over every (file, joint) value, not over sequences.
//!
//! Sums follow numpy's order (pairwise over contiguous data, sequential along axis 0), so values agree
//! with the scripts' to rounding (`crates/eval/tests/genea2020.rs` checks every number of their output
//! on known inputs to 1e-9 relative).

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};

use crate::HIP_JOINTS;
use crate::error::{Error, Result};
use crate::kinematics::{self, Histogram};
use crate::motion::Motion;
use crate::report::{self, Loaded, Options, SystemFiles};

/// The frame rate the 2020 scripts hard-code.
pub const FPS: f64 = 20.0;
/// scikit-learn's `CCA` default `max_iter`.
pub const NIPALS_MAX_ITER: usize = 500;
/// scikit-learn's `CCA` default `tol`.
pub const NIPALS_TOL: f64 = 1e-6;
/// `calculate_CCA_score` drops columns whose population std is at most this.
pub const CCA_MIN_STD: f64 = 1e-8;

/// A float that serialises NaN (and infinities) as strings, the way the scripts' goldens record
/// them, instead of JSON `null`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Float(pub f64);

impl Serialize for Float {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_nan() {
            s.serialize_str("NaN")
        } else if v.is_infinite() {
            s.serialize_str(if v > 0.0 { "Infinity" } else { "-Infinity" })
        } else {
            s.serialize_f64(v)
        }
    }
}

fn floats(v: &[f64]) -> Vec<Float> {
    v.iter().copied().map(Float).collect()
}

/// A value, or the exception the scripts raise instead (serialised as `{"raises": "…"}`).
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// What the scripts compute (possibly NaN).
    Value(f64),
    /// `"<Exception>: <message>"` of what the scripts raise.
    Raises(String),
}

impl Serialize for Outcome {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            Outcome::Value(v) => Float(*v).serialize(s),
            Outcome::Raises(m) => {
                let mut map = s.serialize_map(Some(1))?;
                map.serialize_entry("raises", m)?;
                map.end()
            }
        }
    }
}

/// Jerk or acceleration (`calk_jerk_or_acceleration.py`): per joint, per sequence, over sequences.
#[derive(Debug, Clone, Serialize)]
pub struct DerivativeMeasure {
    /// Mean over sequences of the per-sequence values.
    pub mean: Float,
    /// Population std over sequences.
    pub std: Float,
    /// Mean over joints, per sequence (by stem).
    pub per_sequence: BTreeMap<String, Float>,
    /// Per joint, per sequence: the rows of the CSV it writes.
    pub per_joint: BTreeMap<String, Vec<Float>>,
    /// Per joint, mean over sequences: its `Average` row.
    pub per_joint_average_over_sequences: Vec<Float>,
}

/// A histogram as `calc_histogram.py` writes it: one row per bin, one column per histogram point
/// (or group of three points for the acceleration histogram) and `Total`.
#[derive(Debug, Clone, Serialize)]
pub struct HistogramTable {
    /// The `Total` column.
    pub total: Vec<u64>,
    /// `counts[bin][column]`, `Total` last.
    pub counts: Vec<Vec<u64>>,
}

/// CCA (`calc_cca.py` + `cca.py`).
#[derive(Debug, Clone, Serialize)]
pub struct CcaMeasure {
    /// Mean over sequences, or what the scripts raise (the first raising sequence stops them).
    pub mean: Outcome,
    /// Population std over sequences, likewise.
    pub std: Outcome,
    /// Each sequence's `calculate_CCA_score`.
    pub per_sequence: BTreeMap<String, Outcome>,
    /// NIPALS iterations of each sequence that got that far.
    pub iterations: BTreeMap<String, usize>,
    /// The warnings scikit-learn gives (`ConvergenceWarning` where NIPALS hit `max_iter`).
    pub sklearn_warnings: Vec<String>,
}

/// APE or MAE (gesticulator `calc_errors.py`).
#[derive(Debug, Clone, Serialize)]
pub struct ErrorMeasure {
    /// `np.mean` over every (file, joint) value.
    pub mean: Float,
    /// `np.std` over every (file, joint) value: the script's `±`.
    pub std: Float,
    /// The line the script prints.
    pub printed: String,
    /// Mean over joints, per sequence.
    pub per_sequence: BTreeMap<String, Float>,
    /// Per joint, per sequence.
    pub per_joint: BTreeMap<String, Vec<Float>>,
}

/// Every number the scripts give for one system.
#[derive(Debug, Clone, Serialize)]
pub struct SystemNumbers {
    /// Name.
    pub name: String,
    /// Whether this is the ground truth itself.
    pub ground_truth: bool,
    /// Stems of its sequences, in the order evaluated.
    pub sequences: Vec<String>,
    /// Average jerk.
    pub jerk: DerivativeMeasure,
    /// Average acceleration.
    pub acceleration: DerivativeMeasure,
    /// Speed histogram.
    pub speed_histogram: HistogramTable,
    /// Acceleration histogram (groups of three points).
    pub acceleration_histogram: HistogramTable,
    /// Hellinger distance of its "wrist" speed histogram to the ground truth's.
    pub hellinger: Outcome,
    /// CCA against the ground truth (not for the ground truth itself).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cca: Option<CcaMeasure>,
    /// APE against the ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ape: Option<ErrorMeasure>,
    /// MAE against the ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mae: Option<ErrorMeasure>,
}

/// A whole `--compat genea2020` evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Genea2020 {
    /// Always `"genea2020"`.
    pub compat: &'static str,
    /// The evaluated points, in column order.
    pub joints: Vec<String>,
    /// The points of the speed histogram (the first two dropped).
    pub speed_histogram_joints: Vec<String>,
    /// Columns of the speed histogram: those points, then `Total`.
    pub speed_histogram_columns: Vec<String>,
    /// Columns of the acceleration histogram: groups of three points, then `Total`.
    pub acceleration_histogram_columns: Vec<String>,
    /// What CSV columns −2 and −5 (the Hellinger "wrists") are.
    pub hellinger_columns: BTreeMap<String, String>,
    /// Histogram bin edges (`np.arange(0, 60)`).
    pub bin_edges: Vec<f64>,
    /// The ground truth first, then every system in the order given.
    pub systems: Vec<SystemNumbers>,
    /// Files whose frame rate is not 20 fps, and what the BVH reader accepted anyway.
    pub warnings: Vec<String>,
}

/// Evaluate every system against the ground truth as the 2020 scripts do. `opts.fps`, `audio` and
/// `fgd` are not used (the scripts assume 20 fps and have neither).
pub fn evaluate(
    gt_files: &[std::path::PathBuf],
    systems: &[SystemFiles],
    opts: &Options,
) -> Result<Genea2020> {
    let opts = Options {
        fps: Some(FPS),
        joints: opts.joints.clone(),
        audio: None,
        fgd: None,
        pair_by_position: opts.pair_by_position,
    };
    let report::Prepared {
        gt: gt_sorted,
        systems: paired,
        joints,
    } = report::prepare(gt_files, systems, &opts)?;
    if joints.len() <= HIP_JOINTS {
        return Err(Error::Shape(format!(
            "the GENEA 2020 histograms drop the first {HIP_JOINTS} points: {} evaluated points leave none",
            joints.len()
        )));
    }
    let hist_joints: Vec<String> = joints[HIP_JOINTS..].to_vec();
    let mut speed_columns = hist_joints.clone();
    speed_columns.push("Total".into());
    let mut accel_columns: Vec<String> = hist_joints.chunks_exact(3).map(|g| g.join("+")).collect();
    accel_columns.push("Total".into());
    // The CSV as pandas reads it: the bin edge first, then the columns.
    let csv_columns: Vec<String> = std::iter::once("(bin edge)".to_string())
        .chain(speed_columns.iter().cloned())
        .collect();
    let hellinger_columns: BTreeMap<String, String> = [2usize, 5]
        .iter()
        .filter(|&&k| k <= csv_columns.len())
        .map(|&k| (format!("-{k}"), csv_columns[csv_columns.len() - k].clone()))
        .collect();
    let edges = kinematics::bin_edges(report::BIN_WIDTH, report::BIN_UPPER);

    let mut warnings = Vec::new();
    let gt = report::load_all(&gt_sorted, &joints, &opts)?;
    note_files(&gt, &mut warnings);
    let mut out = vec![numbers("ground truth", &gt, None, &edges)?];
    for (s, files) in systems.iter().zip(&paired) {
        let pred = report::load_all(files, &joints, &opts)?;
        note_files(&pred, &mut warnings);
        out.push(numbers(&s.name, &pred, Some(&gt), &edges)?);
    }
    let gt_wrist = wrist_histogram(&out[0].speed_histogram, &edges);
    for s in &mut out {
        s.hellinger = match (&gt_wrist, &wrist_histogram(&s.speed_histogram, &edges)) {
            (Ok(g), Ok(p)) => Outcome::Value(hellinger(g, p)),
            (Err(e), _) | (_, Err(e)) => Outcome::Raises(e.clone()),
        };
    }
    Ok(Genea2020 {
        compat: "genea2020",
        joints,
        speed_histogram_joints: hist_joints,
        speed_histogram_columns: speed_columns,
        acceleration_histogram_columns: accel_columns,
        hellinger_columns,
        bin_edges: edges,
        systems: out,
        warnings,
    })
}

/// One warning per file whose frame rate is not 20 fps (one line for all of them when there are
/// many), then what the BVH reader accepted anyway.
fn note_files(files: &[Loaded], warnings: &mut Vec<String>) {
    let off: Vec<&Loaded> = files
        .iter()
        .filter(|l| (l.file_fps - FPS).abs() > 1e-6 * FPS)
        .collect();
    let consequence = "the GENEA 2020 scripts assume 20 fps: speeds, accelerations and jerks are scaled as if it were 20 fps";
    match off.as_slice() {
        [] => {}
        few if few.len() <= 3 => {
            for l in few {
                warnings.push(format!(
                    "{}: {} fps, but {consequence}",
                    l.path.display(),
                    l.file_fps
                ));
            }
        }
        many => warnings.push(format!(
            "{} files are not at 20 fps ({}: {} fps, …), but {consequence}",
            many.len(),
            many[0].path.display(),
            many[0].file_fps
        )),
    }
    for l in files {
        warnings.extend(l.warnings.iter().cloned());
    }
}

fn numbers(
    name: &str,
    seqs: &[Loaded],
    gt: Option<&[Loaded]>,
    edges: &[f64],
) -> Result<SystemNumbers> {
    let stems: Vec<String> = seqs.iter().map(|l| l.stem.clone()).collect();
    let jerk = derivative_measure(seqs, 3);
    let acceleration = derivative_measure(seqs, 2);
    let (speed_histogram, acceleration_histogram) = histograms(seqs, edges)?;
    let (cca, ape, mae) = match gt {
        Some(gt) => {
            let pairs: Vec<(&Loaded, &Loaded)> = gt.iter().zip(seqs).collect();
            (
                Some(cca_measure(&pairs)),
                Some(error_measure("APE", &pairs, ape_per_joint)),
                Some(error_measure("MAE", &pairs, mae_per_joint)),
            )
        }
        None => (None, None, None),
    };
    Ok(SystemNumbers {
        name: name.to_string(),
        ground_truth: gt.is_none(),
        sequences: stems,
        jerk,
        acceleration,
        speed_histogram,
        acceleration_histogram,
        hellinger: Outcome::Value(f64::NAN),
        cca,
        ape,
        mae,
    })
}

// ---- numpy's arithmetic -------------------------------------------------------------------------

/// `np.sum` of a contiguous float64 array: numpy's pairwise summation (blocks of 128 summed with
/// eight accumulators, halves above that), so that results agree to the last bit where it matters
/// (a Hellinger distance of identical histograms is exactly 0 only in numpy's order).
pub fn np_sum(v: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = v.len();
    if n < 8 {
        // numpy starts from -0.0 here, which only differs from 0.0 for an all-negative-zero input.
        return v.iter().fold(-0.0, |acc, x| acc + x);
    }
    if n <= BLOCK {
        let mut r = [v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]];
        let mut i = 8;
        while i < n - n % 8 {
            for (k, acc) in r.iter_mut().enumerate() {
                *acc += v[i + k];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for x in &v[i..] {
            res += x;
        }
        return res;
    }
    let mut half = n / 2;
    half -= half % 8;
    np_sum(&v[..half]) + np_sum(&v[half..])
}

/// `np.mean` of a contiguous array (NaN when empty).
fn np_mean(v: &[f64]) -> f64 {
    np_sum(v) / v.len() as f64
}

/// `np.std` (ddof 0) of a contiguous array.
fn np_std(v: &[f64]) -> f64 {
    let m = np_mean(v);
    let sq: Vec<f64> = v.iter().map(|x| (x - m) * (x - m)).collect();
    (np_sum(&sq) / v.len() as f64).sqrt()
}

/// `np.mean(rows, axis=0)` of a C-contiguous 2-D array: each column summed row by row.
fn mean_axis0(rows: &[Vec<f64>], width: usize) -> Vec<f64> {
    let mut sum = vec![0.0; width];
    for r in rows {
        for (s, v) in sum.iter_mut().zip(r) {
            *s += v;
        }
    }
    sum.iter().map(|s| s / rows.len() as f64).collect()
}

/// `np.linalg.norm` of a small vector.
fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// `np.diff(a, n, axis=0)` of a C-contiguous `(rows, width)` array: n passes of first differences.
fn diff(a: &[f64], width: usize, n: usize) -> Vec<f64> {
    let mut cur = a.to_vec();
    for _ in 0..n {
        let rows = cur.len() / width;
        if rows == 0 {
            break;
        }
        cur = (0..(rows - 1) * width)
            .map(|i| cur[i + width] - cur[i])
            .collect();
    }
    cur
}

/// Multiply by 20, `times` times, as the scripts write `x * 20 * 20 …`.
fn scaled(mut v: f64, times: usize) -> f64 {
    for _ in 0..times {
        v *= FPS;
    }
    v
}

// ---- jerk and acceleration ----------------------------------------------------------------------

/// `compute_jerks` / `compute_acceleration` of one sequence: per joint, the mean over frames of the
/// norm of the n-th difference, ×20ⁿ (NaN for a sequence of at most n frames, as numpy gives).
fn per_joint_derivative(m: &Motion, order: usize) -> Vec<f64> {
    let j = m.num_joints();
    let d = diff(m.data().as_flattened(), 3 * j, order);
    let rows = d.len() / (3 * j).max(1);
    let norms: Vec<Vec<f64>> = d
        .chunks_exact(3 * j)
        .map(|r| r.chunks_exact(3).map(norm).collect())
        .collect();
    let avg = if rows == 0 {
        vec![f64::NAN; j]
    } else {
        mean_axis0(&norms, j)
    };
    avg.into_iter().map(|v| scaled(v, order)).collect()
}

fn derivative_measure(seqs: &[Loaded], order: usize) -> DerivativeMeasure {
    let per_joint: Vec<Vec<f64>> = seqs
        .iter()
        .map(|l| per_joint_derivative(&l.motion, order))
        .collect();
    let per_seq: Vec<f64> = per_joint.iter().map(|v| np_mean(v)).collect();
    let width = per_joint.first().map_or(0, Vec::len);
    DerivativeMeasure {
        mean: Float(np_mean(&per_seq)),
        std: Float(np_std(&per_seq)),
        per_sequence: seqs
            .iter()
            .zip(&per_seq)
            .map(|(l, &v)| (l.stem.clone(), Float(v)))
            .collect(),
        per_joint: seqs
            .iter()
            .zip(&per_joint)
            .map(|(l, v)| (l.stem.clone(), floats(v)))
            .collect(),
        per_joint_average_over_sequences: floats(&mean_axis0(&per_joint, width)),
    }
}

// ---- histograms and Hellinger -------------------------------------------------------------------

fn table(h: &Histogram) -> HistogramTable {
    let total = h.total();
    let bins = total.len();
    let counts = (0..bins)
        .map(|b| {
            h.counts
                .iter()
                .map(|c| c[b])
                .chain(std::iter::once(total[b]))
                .collect()
        })
        .collect();
    HistogramTable { total, counts }
}

/// `make_histogram(…, 'velocity')` and `(…, 'acceleration')` of one system: all its sequences,
/// the first two points dropped; speeds per point, accelerations per group of three points.
fn histograms(seqs: &[Loaded], edges: &[f64]) -> Result<(HistogramTable, HistogramTable)> {
    let j = seqs.first().map_or(0, |l| l.motion.num_joints());
    let points = j.saturating_sub(HIP_JOINTS);
    let groups = points / 3;
    let mut speed = Histogram::new(edges.to_vec(), points);
    let mut accel = Histogram::new(edges.to_vec(), groups);
    for l in seqs {
        if l.motion.num_joints() != j {
            return Err(Error::Input {
                path: l.path.clone(),
                message: format!("{} points, the first file {j}", l.motion.num_joints()),
            });
        }
        // `np.load(f)[:, 2:]`: (T, J − 2, 3), row-major.
        let kept: Vec<f64> = (0..l.motion.num_frames())
            .flat_map(|t| l.motion.frame(t)[HIP_JOINTS..].iter().flatten().copied())
            .collect();
        let width = 3 * points;
        for row in diff(&kept, width, 1).chunks_exact(width) {
            for (p, v) in row.chunks_exact(3).enumerate() {
                speed.count(p, norm(v) * FPS);
            }
        }
        // The quirk: `accs[i, 3g:3g+3]` of the (T − 2, J − 2, 3) array is three points' 3×3 block.
        for row in diff(&kept, width, 2).chunks_exact(width) {
            for (g, block) in row.chunks_exact(9).take(groups).enumerate() {
                accel.count(g, norm(block) * FPS * FPS);
            }
        }
    }
    Ok((table(&speed), table(&accel)))
}

/// `get_histograms` of `hellinger_distance.py`: `(column −2 + column −5) / column −1` per bin of the
/// CSV as pandas reads it (the bin edge is its first column); the IndexError where there is no
/// column −5.
fn wrist_histogram(h: &HistogramTable, edges: &[f64]) -> std::result::Result<Vec<f64>, String> {
    h.counts
        .iter()
        .zip(edges)
        .map(|(row, &edge)| {
            let csv: Vec<f64> = std::iter::once(edge)
                .chain(row.iter().map(|&c| c as f64))
                .collect();
            let n = csv.len();
            if n < 5 {
                return Err(format!(
                    "IndexError: index -5 is out of bounds for axis 1 with size {n}"
                ));
            }
            Ok((csv[n - 2] + csv[n - 5]) / csv[n - 1])
        })
        .collect()
}

/// `hellinger(hist1, hist2)` of `hellinger_distance.py`, in numpy's order of operations.
pub fn hellinger(a: &[f64], b: &[f64]) -> f64 {
    let sa = np_sum(a);
    let sb = np_sum(b);
    let prod: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| ((x / sa) * (y / sb)).sqrt())
        .collect();
    (1.0 - np_sum(&prod)).sqrt()
}

// ---- APE and MAE --------------------------------------------------------------------------------

/// `APE(original, predicted)`: per joint, the mean over frames of the Euclidean distance.
fn ape_per_joint(gt: &Motion, pred: &Motion, frames: usize) -> Vec<f64> {
    let rows: Vec<Vec<f64>> = (0..frames)
        .map(|t| {
            gt.frame(t)
                .iter()
                .zip(pred.frame(t))
                .map(|(a, b)| norm(&[a[0] - b[0], a[1] - b[1], a[2] - b[2]]))
                .collect()
        })
        .collect();
    mean_axis0(&rows, gt.num_joints())
}

/// `MAE(original, predicted)`: sklearn's per-coordinate mean absolute error, averaged per joint.
fn mae_per_joint(gt: &Motion, pred: &Motion, frames: usize) -> Vec<f64> {
    let rows: Vec<Vec<f64>> = (0..frames)
        .map(|t| {
            gt.frame(t)
                .iter()
                .zip(pred.frame(t))
                .flat_map(|(a, b)| (0..3).map(move |c| (b[c] - a[c]).abs()))
                .collect()
        })
        .collect();
    let per_coord = mean_axis0(&rows, 3 * gt.num_joints());
    per_coord.chunks_exact(3).map(np_mean).collect()
}

fn error_measure(
    label: &str,
    pairs: &[(&Loaded, &Loaded)],
    f: fn(&Motion, &Motion, usize) -> Vec<f64>,
) -> ErrorMeasure {
    let per_joint: Vec<Vec<f64>> = pairs
        .iter()
        .map(|(g, p)| {
            let t = g.motion.num_frames().min(p.motion.num_frames());
            f(&g.motion, &p.motion, t)
        })
        .collect();
    let all: Vec<f64> = per_joint.iter().flatten().copied().collect();
    let (mean, std) = (np_mean(&all), np_std(&all));
    ErrorMeasure {
        mean: Float(mean),
        std: Float(std),
        printed: format!("{label}: {mean:.2} +- {std:.2}"),
        per_sequence: pairs
            .iter()
            .zip(&per_joint)
            .map(|((_, p), v)| (p.stem.clone(), Float(np_mean(v))))
            .collect(),
        per_joint: pairs
            .iter()
            .zip(&per_joint)
            .map(|((_, p), v)| (p.stem.clone(), floats(v)))
            .collect(),
    }
}

// ---- CCA ----------------------------------------------------------------------------------------

fn cca_measure(pairs: &[(&Loaded, &Loaded)]) -> CcaMeasure {
    let mut per_sequence = BTreeMap::new();
    let mut iterations = BTreeMap::new();
    let mut sklearn_warnings = Vec::new();
    let mut values = Vec::new();
    let mut first_raise: Option<String> = None;
    // Independent fits, in parallel; collected in sequence order.
    let scores: Vec<std::result::Result<CcaScore, String>> = pairs
        .par_iter()
        .map(|(g, p)| {
            let t = g.motion.num_frames().min(p.motion.num_frames());
            let (dx, dy) = (3 * g.motion.num_joints(), 3 * p.motion.num_joints());
            cca_score(
                &g.motion.data().as_flattened()[..t * dx],
                dx,
                &p.motion.data().as_flattened()[..t * dy],
                dy,
            )
        })
        .collect();
    for ((_, p), score) in pairs.iter().zip(scores) {
        let outcome = match score {
            Ok(s) => {
                iterations.insert(p.stem.clone(), s.iterations);
                sklearn_warnings.extend(s.warnings);
                values.push(s.r);
                Outcome::Value(s.r)
            }
            Err(e) => {
                first_raise.get_or_insert_with(|| e.clone());
                Outcome::Raises(e)
            }
        };
        per_sequence.insert(p.stem.clone(), outcome);
    }
    let (mean, std) = match first_raise {
        Some(e) => (Outcome::Raises(e.clone()), Outcome::Raises(e)),
        None => (
            Outcome::Value(np_mean(&values)),
            Outcome::Value(np_std(&values)),
        ),
    };
    CcaMeasure {
        mean,
        std,
        per_sequence,
        iterations,
        sklearn_warnings,
    }
}

/// One `calculate_CCA_score`.
#[derive(Debug, Clone, PartialEq)]
pub struct CcaScore {
    /// `pearsonr` of the two canonical scores.
    pub r: f64,
    /// NIPALS iterations.
    pub iterations: usize,
    /// scikit-learn's warnings.
    pub warnings: Vec<String>,
}

/// `calculate_CCA_score(x, y, CCA(n_components=1))` on row-major `(T, dx)` and `(T, dy)` arrays of
/// equal T: the columns of each with a population std ≤ 1e-8 dropped, scikit-learn's fit and
/// transform, `pearsonr` of the scores. `Err` carries what scikit-learn raises.
pub fn cca_score(
    x: &[f64],
    dx: usize,
    y: &[f64],
    dy: usize,
) -> std::result::Result<CcaScore, String> {
    let t = x
        .len()
        .checked_div(dx)
        .or(y.len().checked_div(dy))
        .unwrap_or(0);
    let xs = moving_columns(x, dx, t);
    let ys = moving_columns(y, dy, t);
    // check_array on X (with the estimator's name), then on Y: samples before features.
    let shape_error = |what: &str, n: usize, cols: usize, min: usize, ctx: &str| {
        format!(
            "ValueError: Found array with {n} {what}(s) (shape=({t}, {cols})) while a minimum of {min} is required{ctx}."
        )
    };
    if t < 2 {
        return Err(shape_error("sample", t, xs.ncols(), 2, " by CCA"));
    }
    if xs.ncols() == 0 {
        return Err(shape_error("feature", 0, 0, 1, " by CCA"));
    }
    if ys.ncols() == 0 {
        return Err(shape_error("feature", 0, 0, 1, ""));
    }
    let xk = center_scale(xs);
    let mut yk = center_scale(ys);
    let eps = f64::EPSILON;
    for mut c in yk.column_iter_mut() {
        if c.iter().all(|v| v.abs() < 10.0 * eps) {
            c.fill(0.0);
        }
    }
    let mut warnings = Vec::new();
    let Some(first) = yk
        .column_iter()
        .position(|c| c.iter().any(|v| v.abs() > eps))
    else {
        // scikit-learn stops fitting with zero weights; the scores are then constant.
        warnings.push("UserWarning: Y residual is constant at iteration 0".into());
        return Ok(CcaScore {
            r: f64::NAN,
            iterations: 0,
            warnings,
        });
    };
    let x_pinv = pinv(&xk);
    let y_pinv = pinv(&yk);
    let mut y_score = yk.column(first).into_owned();
    let mut x_weights_old: Option<nalgebra::DVector<f64>> = None;
    let mut x_weights = nalgebra::DVector::zeros(xk.ncols());
    let mut y_weights = nalgebra::DVector::zeros(yk.ncols());
    let mut iterations = 0;
    for i in 0..NIPALS_MAX_ITER {
        iterations = i + 1;
        x_weights = &x_pinv * &y_score;
        x_weights /= x_weights.dot(&x_weights).sqrt() + eps;
        let x_score = &xk * &x_weights;
        y_weights = &y_pinv * &x_score;
        y_weights /= y_weights.dot(&y_weights).sqrt() + eps;
        y_score = (&yk * &y_weights) / (y_weights.dot(&y_weights) + eps);
        // `x_weights_old = 100` at first: the difference from a scalar 100.
        let diff2: f64 = match &x_weights_old {
            Some(old) => (&x_weights - old).norm_squared(),
            None => x_weights.iter().map(|w| (w - 100.0) * (w - 100.0)).sum(),
        };
        if diff2 < NIPALS_TOL || yk.ncols() == 1 {
            break;
        }
        x_weights_old = Some(x_weights.clone());
    }
    if iterations == NIPALS_MAX_ITER {
        warnings.push("ConvergenceWarning: Maximum number of iterations reached".into());
    }
    // transform(): the standardised data times the weights (the rotation's 1×1 factor,
    // `pinv(loadingsᵀ weights)`, is 1 up to rounding and positive, so r does not see it).
    let u = &xk * &x_weights;
    let v = &yk * &y_weights;
    Ok(CcaScore {
        r: pearson(u.as_slice(), v.as_slice()),
        iterations,
        warnings,
    })
}

/// The columns of a row-major `(t, d)` array whose population std exceeds [`CCA_MIN_STD`], as a
/// `t × k` matrix.
fn moving_columns(a: &[f64], d: usize, t: usize) -> DMatrix<f64> {
    let keep: Vec<usize> = (0..d)
        .filter(|&c| {
            let col: Vec<f64> = (0..t).map(|r| a[r * d + c]).collect();
            // np.std(axis=0): the column mean summed row by row.
            let mean = col.iter().sum::<f64>() / t as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / t as f64;
            var.sqrt() > CCA_MIN_STD
        })
        .collect();
    DMatrix::from_fn(t, keep.len(), |r, k| a[r * d + keep[k]])
}

/// scikit-learn's `_center_scale_xy` with `scale=True`: centre, divide by the ddof-1 std (0 → 1).
fn center_scale(mut m: DMatrix<f64>) -> DMatrix<f64> {
    let t = m.nrows() as f64;
    for mut c in m.column_iter_mut() {
        let mean = c.iter().sum::<f64>() / t;
        c.add_scalar_mut(-mean);
        let m2 = c.iter().sum::<f64>() / t;
        let var = c.iter().map(|v| (v - m2) * (v - m2)).sum::<f64>() / (t - 1.0);
        let std = if var == 0.0 { 1.0 } else { var.sqrt() };
        c /= std;
    }
    m
}

/// scikit-learn's `_pinv2_old`: the pseudo-inverse from an SVD, keeping singular values above
/// `max(s) · 1e6 · ε`.
fn pinv(a: &DMatrix<f64>) -> DMatrix<f64> {
    let svd = a.clone().svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        unreachable!("an SVD asked for both factors returns them")
    };
    let s = svd.singular_values;
    let cond = s.max() * 1e6 * f64::EPSILON;
    let keep: Vec<usize> = (0..s.len()).filter(|&k| s[k] > cond).collect();
    let mut us = u.select_columns(&keep);
    for (j, &k) in keep.iter().enumerate() {
        us.column_mut(j).unscale_mut(s[k]);
    }
    (us * v_t.select_rows(&keep)).transpose()
}

/// `scipy.stats.pearsonr(x, y).statistic` (NaN when either is constant).
fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let prep = |v: &[f64]| -> Option<Vec<f64>> {
        let m = np_mean(v);
        let c: Vec<f64> = v.iter().map(|x| x - m).collect();
        let max = c.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        if max == 0.0 {
            return None;
        }
        let c: Vec<f64> = c.iter().map(|x| x / max).collect();
        let n = norm(&c);
        Some(c.iter().map(|x| x / n).collect())
    };
    match (prep(x), prep(y)) {
        (Some(a), Some(b)) => {
            let prod: Vec<f64> = a.iter().zip(&b).map(|(p, q)| p * q).collect();
            np_sum(&prod).clamp(-1.0, 1.0)
        }
        _ => f64::NAN,
    }
}

// ---- the table ----------------------------------------------------------------------------------

impl Genea2020 {
    /// A plain-text table of what the scripts print, with a header saying what was computed.
    pub fn to_table(&self) -> String {
        let two = |m: f64, s: f64| format!("{} ± {}", fmt(m, 2), fmt(s, 2));
        let outcome = |o: &Outcome, prec: usize| match o {
            Outcome::Value(v) => fmt(*v, prec),
            Outcome::Raises(_) => "raises".to_string(),
        };
        let mut rows: Vec<Vec<String>> = vec![
            report::METRIC_COLUMNS
                .iter()
                .map(|s| s.to_string())
                .collect(),
        ];
        let mut notes = Vec::new();
        for s in &self.systems {
            let cca = s
                .cca
                .as_ref()
                .map_or("-".to_string(), |c| match (&c.mean, &c.std) {
                    (Outcome::Value(m), Outcome::Value(sd)) => format!("{} ± {sd:.1e}", fmt(*m, 7)),
                    (Outcome::Raises(e), _) | (_, Outcome::Raises(e)) => {
                        notes.push(format!("{}: CCA raises {e}", s.name));
                        "raises".to_string()
                    }
                });
            if let Outcome::Raises(e) = &s.hellinger {
                notes.push(format!("{}: Hellinger raises {e}", s.name));
            }
            rows.push(vec![
                s.name.clone(),
                s.sequences.len().to_string(),
                two(s.jerk.mean.0, s.jerk.std.0),
                two(s.acceleration.mean.0, s.acceleration.std.0),
                s.ape
                    .as_ref()
                    .map_or("-".to_string(), |e| two(e.mean.0, e.std.0)),
                s.mae
                    .as_ref()
                    .map_or("-".to_string(), |e| two(e.mean.0, e.std.0)),
                cca,
                outcome(&s.hellinger, 4),
            ]);
        }
        let wrists = ["-2", "-5"]
            .iter()
            .filter_map(|k| self.hellinger_columns.get(*k).map(|n| format!("{k} ({n})")))
            .collect::<Vec<_>>()
            .join(" + ");
        let mut out = format!(
            "GENEA 2020 scripts' numbers (--compat genea2020): {} points ({}); 20 fps assumed; histograms without the first {HIP_JOINTS} points; Hellinger on CSV columns {wrists} divided by Total; APE/MAE ± over files × joints\n",
            self.joints.len(),
            report::abbreviate(&self.joints),
        );
        out.push_str(&report::render_table(&rows));
        for n in notes {
            out.push_str(&n);
            out.push('\n');
        }
        out
    }
}

/// A number as the table shows it: NaN as `NaN`.
fn fmt(v: f64, prec: usize) -> String {
    if v.is_nan() {
        "NaN".to_string()
    } else {
        format!("{v:.prec$}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairwise_sum_matches_numpy_order() {
        // 1e16 + 1 + … : numpy's eight accumulators keep the ones that a running sum loses.
        let mut v = vec![1.0; 16];
        v[0] = 1e16;
        // accumulators: r0 = 1e16 + 1, r1..r7 = 2 → ((1e16+1 + 2) + 4) + (4 + 4) = 1e16 + 14 (1e16+1
        // rounds to 1e16, then 1e16 + 2 + 4 + 8 = 1e16 + 14).
        assert_eq!(np_sum(&v), 1e16 + 14.0);
        assert_eq!(v.iter().sum::<f64>(), 1e16);
        assert_eq!(np_sum(&[1.0, 2.0, 3.0]), 6.0);
        let long: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        assert_eq!(np_sum(&long), 499_500.0);
    }

    #[test]
    fn diff_repeats_first_differences() {
        // one column: 0, 1, 4, 9, 16 → 1, 3, 5, 7 → 2, 2, 2
        let a = [0.0, 1.0, 4.0, 9.0, 16.0];
        assert_eq!(diff(&a, 1, 1), vec![1.0, 3.0, 5.0, 7.0]);
        assert_eq!(diff(&a, 1, 2), vec![2.0, 2.0, 2.0]);
        assert!(diff(&a, 1, 5).is_empty());
    }

    #[test]
    fn hellinger_follows_numpy_nan_rules() {
        assert_eq!(hellinger(&[1.0, 0.0], &[1.0, 0.0]), 0.0);
        let h = hellinger(&[1.0, 1.0], &[1.0, 0.0]);
        assert!((h - (1.0 - 0.5f64.sqrt()).sqrt()).abs() < 1e-15);
        assert!(hellinger(&[f64::NAN, 1.0], &[1.0, 0.0]).is_nan());
    }

    #[test]
    fn wrist_histogram_divides_by_total_and_needs_five_columns() {
        // columns: edge, a, b, c, d, Total → (d + a) / Total
        let h = HistogramTable {
            total: vec![10, 0],
            counts: vec![vec![1, 2, 3, 4, 10], vec![0, 0, 0, 0, 0]],
        };
        let w = wrist_histogram(&h, &[0.0, 1.0, 2.0]).unwrap();
        assert_eq!(w[0], 0.5);
        assert!(w[1].is_nan());
        let short = HistogramTable {
            total: vec![3],
            counts: vec![vec![1, 2, 3]],
        };
        assert_eq!(
            wrist_histogram(&short, &[0.0, 1.0]).unwrap_err(),
            "IndexError: index -5 is out of bounds for axis 1 with size 4"
        );
    }

    #[test]
    fn cca_of_one_column_each_is_abs_pearson_after_one_iteration() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let y = [2.0, 1.0, 4.0, 3.0, 7.0, 5.0];
        let s = cca_score(&x, 1, &y, 1).unwrap();
        assert_eq!(s.iterations, 1);
        // Σ(x−3.5)(y−ȳ) = 16, Σ(x−3.5)² = 17.5, Σ(y−ȳ)² = 104 − 6·(11/3)² = 70/3
        // → r = 16 / sqrt(17.5 · 70/3) = 0.7918…
        let want = 16.0 / (17.5f64 * (70.0 / 3.0)).sqrt();
        assert!((s.r - want).abs() < 1e-12, "{} vs {want}", s.r);
    }

    #[test]
    fn cca_raises_as_scikit_learn_does() {
        let moving: Vec<f64> = (0..6).map(|i| i as f64).collect();
        let still = [1.0; 6];
        assert_eq!(
            cca_score(&moving, 1, &still, 1).unwrap_err(),
            "ValueError: Found array with 0 feature(s) (shape=(6, 0)) while a minimum of 1 is required."
        );
        assert_eq!(
            cca_score(&still, 1, &moving, 1).unwrap_err(),
            "ValueError: Found array with 0 feature(s) (shape=(6, 0)) while a minimum of 1 is required by CCA."
        );
        assert_eq!(
            cca_score(&[1.0], 1, &[2.0], 1).unwrap_err(),
            "ValueError: Found array with 1 sample(s) (shape=(1, 0)) while a minimum of 2 is required by CCA."
        );
    }
}
