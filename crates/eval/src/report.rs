//! One evaluation of several systems against a ground truth: every metric, per sequence and
//! aggregated, with a terminal table and a serde (JSON) form.

use std::collections::BTreeMap;
use std::path::PathBuf;

use rayon::prelude::*;
use serde::Serialize;

use crate::HIP_JOINTS;
use crate::beat;
use crate::cca;
use crate::corpus::{self, Skeletal};
use crate::error::{Error, Result};
use crate::fgd::{FgdModel, FgdScore};
use crate::kinematics::{self, Histogram};
use crate::motion::Motion;
use crate::positional;
use crate::stats::{MeanStd, weighted_mean};

/// The columns both evaluation tables start with (the GENEA 2020 metrics).
pub(crate) const METRIC_COLUMNS: [&str; 8] = [
    "system",
    "seqs",
    "jerk (cm/s³)",
    "accel (cm/s²)",
    "APE (cm)",
    "MAE (cm)",
    "CCA",
    "Hellinger",
];

/// Width (cm/s) of the speed histogram bins and their upper end (the GENEA 2020 scripts: `np.arange(0, 59 + w, w)`, w = 1).
pub const BIN_WIDTH: f64 = 1.0;
/// Upper end of the histogram bins.
pub const BIN_UPPER: f64 = 59.0;

/// The files of one system to evaluate.
#[derive(Debug, Clone)]
pub struct SystemFiles {
    /// Name shown in the table.
    pub name: String,
    /// Its BVH files (paired with the ground truth by stem, see [`Options::pair_by_position`]).
    pub files: Vec<PathBuf>,
}

/// What to evaluate and how.
#[derive(Debug, Default)]
pub struct Options<'a> {
    /// Frame rate for every file instead of the BVH frame times.
    pub fps: Option<f64>,
    /// Points to evaluate (default: every joint of the first ground-truth file, end sites excluded).
    pub joints: Option<Vec<String>>,
    /// Directory of `<stem>.wav` files, or the WAV of a single ground-truth file: adds beat
    /// consistency.
    pub audio: Option<PathBuf>,
    /// A trained autoencoder: adds FGD.
    pub fgd: Option<&'a FgdModel>,
    /// Files were given one by one (no directory): a system whose stems share none with the ground
    /// truth pairs by position instead ([`corpus::pair_files`]).
    pub pair_by_position: bool,
}

/// The metrics of one sequence.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceReport {
    /// File stem.
    pub stem: String,
    /// Frames.
    pub frames: usize,
    /// Frame rate used.
    pub fps: f64,
    /// Average jerk.
    pub jerk: f64,
    /// Average acceleration.
    pub acceleration: f64,
    /// Average position error against the ground truth (`None` for the ground truth itself).
    pub ape: Option<f64>,
    /// Mean absolute error against the ground truth.
    pub mae: Option<f64>,
    /// First canonical correlation with the ground truth.
    pub cca: Option<f64>,
    /// L1 diversity.
    pub l1_diversity: f64,
    /// Beat consistency with the audio onsets (`--audio`).
    pub beat_consistency: Option<f64>,
}

/// The metrics of one system over all sequences.
#[derive(Debug, Clone, Serialize)]
pub struct SystemReport {
    /// Name.
    pub name: String,
    /// Whether this is the ground truth itself.
    pub ground_truth: bool,
    /// Sequences.
    pub sequences: usize,
    /// Frames over all sequences.
    pub frames: usize,
    /// Average jerk (cm/s³ for Trinity): mean ± population std over sequences.
    pub jerk: MeanStd,
    /// Average acceleration (cm/s²).
    pub acceleration: MeanStd,
    /// APE (cm).
    pub ape: Option<MeanStd>,
    /// MAE (cm).
    pub mae: Option<MeanStd>,
    /// CCA.
    pub cca: Option<MeanStd>,
    /// Hellinger distance of the summed wrist speed histograms to the ground truth's.
    pub hellinger_wrist_speed: Option<f64>,
    /// L1 diversity, averaged over sequences weighted by frames.
    pub l1_diversity: f64,
    /// Beat consistency, averaged over sequences weighted by frames.
    pub beat_consistency: Option<f64>,
    /// FGD against the ground truth.
    pub fgd: Option<FgdScore>,
    /// Speed histogram counts summed over the histogram joints ("Total").
    pub speed_histogram: Vec<u64>,
    /// Acceleration histogram counts summed over the histogram joints.
    pub acceleration_histogram: Vec<u64>,
    /// Speed histogram of the two wrists summed (what the Hellinger distance compares).
    pub wrist_speed_histogram: Option<Vec<u64>>,
    /// Every sequence.
    pub per_sequence: Vec<SequenceReport>,
}

/// The autoencoder an FGD came from.
#[derive(Debug, Clone, Serialize)]
pub struct FgdInfo {
    /// Joints it reads.
    pub joints: Vec<String>,
    /// Frames per window.
    pub n_frames: usize,
    /// Window frame rate.
    pub fps: f64,
    /// What it was trained on: FGD values are only comparable with the same autoencoder.
    pub training_data: String,
}

/// A whole evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The evaluated points.
    pub joints: Vec<String>,
    /// The points of the histograms (the first [`HIP_JOINTS`] dropped).
    pub histogram_joints: Vec<String>,
    /// The wrists of the Hellinger distance, if found.
    pub wrists: Option<[String; 2]>,
    /// Where the frame rate came from.
    pub fps_source: String,
    /// Histogram bin edges (cm/s for speed, cm/s² for acceleration).
    pub bin_edges: Vec<f64>,
    /// The FGD autoencoder, with `--fgd`.
    pub fgd_model: Option<FgdInfo>,
    /// The ground truth first, then every system in the order given.
    pub systems: Vec<SystemReport>,
    /// What the BVH parser accepted in the files anyway (e.g. extra motion lines), one line each.
    pub warnings: Vec<String>,
}

/// One evaluated file: its positions of the evaluated points.
pub(crate) struct Loaded {
    pub(crate) stem: String,
    pub(crate) path: PathBuf,
    pub(crate) motion: Motion,
    pub(crate) fgd_motion: Option<Motion>,
    pub(crate) file_fps: f64,
    pub(crate) warnings: Vec<String>,
}

/// Load `files` (in parallel) and select `joints` from each.
pub(crate) fn load_all(
    files: &[PathBuf],
    joints: &[String],
    opts: &Options,
) -> Result<Vec<Loaded>> {
    files
        .par_iter()
        .map(|p| {
            let sk = Skeletal::load(p, opts.fps)?;
            let fgd_motion = opts.fgd.map(|m| sk.select(m.joints())).transpose()?;
            Ok(Loaded {
                stem: corpus::stem(p),
                path: p.clone(),
                motion: sk.select(joints)?,
                fgd_motion,
                file_fps: sk.file_fps,
                warnings: sk.warnings,
            })
        })
        .collect()
}

/// The files of an evaluation, paired, and the points to evaluate.
pub(crate) struct Prepared {
    /// The ground-truth files in stem order.
    pub(crate) gt: Vec<PathBuf>,
    /// Each system's files, in the ground truth's order.
    pub(crate) systems: Vec<Vec<PathBuf>>,
    /// `opts.joints`, or every joint of the first ground-truth file.
    pub(crate) joints: Vec<String>,
}

/// Pair every system with the ground truth before any work, so that a naming problem is reported
/// first.
pub(crate) fn prepare(
    gt_files: &[PathBuf],
    systems: &[SystemFiles],
    opts: &Options,
) -> Result<Prepared> {
    if gt_files.is_empty() {
        return Err(Error::Unpaired("no ground-truth file given".into()));
    }
    let mut paired: Vec<Vec<PathBuf>> = Vec::new();
    for s in systems {
        paired.push(
            corpus::pair_files(gt_files, &s.files, &s.name, opts.pair_by_position)?
                .into_iter()
                .map(|(_, p)| p)
                .collect(),
        );
    }
    let mut gt_sorted = gt_files.to_vec();
    gt_sorted.sort_by_key(|p| corpus::stem(p));
    let joints = match &opts.joints {
        Some(j) => j.clone(),
        None => Skeletal::load(&gt_sorted[0], opts.fps)?.joint_names(),
    };
    Ok(Prepared {
        gt: gt_sorted,
        systems: paired,
        joints,
    })
}

/// Evaluate every system against the ground truth.
pub fn evaluate(
    gt_files: &[PathBuf],
    systems: &[SystemFiles],
    opts: &Options,
) -> Result<Evaluation> {
    let Prepared {
        gt: gt_sorted,
        systems: paired,
        joints,
    } = prepare(gt_files, systems, opts)?;
    let gt = load_all(&gt_sorted, &joints, opts)?;
    let onsets = match &opts.audio {
        Some(audio) => Some(load_onsets(audio, &gt)?),
        None => None,
    };
    let mean_speed = beat::mean_joint_speeds(gt.iter().map(|l| &l.motion));
    let hist_joints: Vec<String> = joints.iter().skip(HIP_JOINTS).cloned().collect();
    let wrists = corpus::find_wrists(&hist_joints);
    let edges = kinematics::bin_edges(BIN_WIDTH, BIN_UPPER);
    let ctx = Context {
        edges: &edges,
        wrists,
        mean_speed: &mean_speed,
        onsets: onsets.as_ref(),
        fgd: opts.fgd,
    };

    let gt_report = system_report("ground truth", true, &gt, None, &ctx)?;
    let mut reports = vec![gt_report];
    let mut warnings: Vec<String> = gt.iter().flat_map(|l| l.warnings.clone()).collect();
    for (s, files) in systems.iter().zip(&paired) {
        let pred = load_all(files, &joints, opts)?;
        warnings.extend(pred.iter().flat_map(|l| l.warnings.clone()));
        let report = system_report(&s.name, false, &pred, Some(&gt), &ctx)?;
        reports.push(report);
    }
    let gt_wrist = reports[0].wrist_speed_histogram.clone();
    for r in &mut reports {
        r.hellinger_wrist_speed = match (&gt_wrist, &r.wrist_speed_histogram) {
            (Some(g), Some(p)) => kinematics::hellinger(g, p),
            _ => None,
        };
    }
    Ok(Evaluation {
        wrists: wrists.map(|w| w.map(|i| hist_joints[i].clone())),
        joints,
        histogram_joints: hist_joints,
        fps_source: match opts.fps {
            Some(f) => format!("--fps {f}"),
            None => "BVH frame time".into(),
        },
        bin_edges: edges,
        fgd_model: opts.fgd.map(|m| FgdInfo {
            joints: m.joints().to_vec(),
            n_frames: m.n_frames(),
            fps: m.fps(),
            training_data: m.training_data().to_string(),
        }),
        systems: reports,
        warnings,
    })
}

/// Onset times of each ground-truth sequence's speech: `audio` is a directory of `<stem>.wav`, or the
/// one WAV of a single sequence.
fn load_onsets(audio: &std::path::Path, gt: &[Loaded]) -> Result<BTreeMap<String, Vec<f64>>> {
    let wav_of = |l: &Loaded| {
        if audio.is_dir() {
            audio.join(format!("{}.wav", l.stem))
        } else {
            audio.to_path_buf()
        }
    };
    if !audio.is_dir() {
        if !audio.is_file() {
            return Err(Error::Input {
                path: audio.to_path_buf(),
                message: "no such file or directory".into(),
            });
        }
        if gt.len() != 1 {
            return Err(Error::Input {
                path: audio.to_path_buf(),
                message: format!(
                    "one WAV for {} ground-truth sequences: give a directory of <stem>.wav instead",
                    gt.len()
                ),
            });
        }
    }
    let missing: Vec<&str> = gt
        .iter()
        .filter(|l| !wav_of(l).is_file())
        .map(|l| l.stem.as_str())
        .collect();
    if !missing.is_empty() {
        return Err(Error::Input {
            path: audio.to_path_buf(),
            message: format!("no <stem>.wav for: {}", missing.join(", ")),
        });
    }
    gt.par_iter()
        .map(|l| {
            let (samples, sr) = beat::read_wav(&wav_of(l))?;
            Ok((l.stem.clone(), beat::onset_times(&samples, sr)))
        })
        .collect()
}

struct Context<'a> {
    edges: &'a [f64],
    wrists: Option<[usize; 2]>,
    mean_speed: &'a [f64],
    onsets: Option<&'a BTreeMap<String, Vec<f64>>>,
    fgd: Option<&'a FgdModel>,
}

fn system_report(
    name: &str,
    is_gt: bool,
    seqs: &[Loaded],
    gt: Option<&[Loaded]>,
    ctx: &Context,
) -> Result<SystemReport> {
    let num_hist = seqs
        .first()
        .map_or(0, |s| s.motion.num_joints().saturating_sub(HIP_JOINTS));
    let mut speed = Histogram::new(ctx.edges.to_vec(), num_hist);
    let mut accel = Histogram::new(ctx.edges.to_vec(), num_hist);
    // The histograms accumulate over files in order; the per-sequence metrics run in parallel.
    for s in seqs {
        if num_hist > 0 {
            let at = |e: Error| Error::Input {
                path: s.path.clone(),
                message: e.to_string(),
            };
            speed.add(&s.motion, 1, HIP_JOINTS).map_err(at)?;
            accel.add(&s.motion, 2, HIP_JOINTS).map_err(at)?;
        }
    }
    let per_sequence: Vec<SequenceReport> = seqs
        .par_iter()
        .enumerate()
        .map(|(i, s)| sequence_report(s, gt.map(|g| &g[i]), ctx))
        .collect::<Result<_>>()?;
    let col = |f: fn(&SequenceReport) -> Option<f64>| -> Option<MeanStd> {
        let v: Vec<f64> = per_sequence.iter().filter_map(f).collect();
        MeanStd::of(&v)
    };
    let frames: Vec<f64> = per_sequence.iter().map(|s| s.frames as f64).collect();
    let l1: Vec<f64> = per_sequence.iter().map(|s| s.l1_diversity).collect();
    let (bc_vals, bc_w): (Vec<f64>, Vec<f64>) = per_sequence
        .iter()
        .filter_map(|s| s.beat_consistency.map(|b| (b, s.frames as f64)))
        .unzip();
    let fgd = match (ctx.fgd, gt) {
        (Some(model), Some(g)) => {
            let gm: Vec<Motion> = g.iter().filter_map(|l| l.fgd_motion.clone()).collect();
            let pm: Vec<Motion> = seqs.iter().filter_map(|l| l.fgd_motion.clone()).collect();
            Some(model.score(&gm, &pm)?)
        }
        _ => None,
    };
    let none_err = || Error::TooShort {
        what: format!("{name}: no sequence"),
        frames: 0,
        needed: 1,
    };
    Ok(SystemReport {
        name: name.to_string(),
        ground_truth: is_gt,
        sequences: seqs.len(),
        frames: per_sequence.iter().map(|s| s.frames).sum(),
        jerk: col(|s| Some(s.jerk)).ok_or_else(none_err)?,
        acceleration: col(|s| Some(s.acceleration)).ok_or_else(none_err)?,
        ape: col(|s| s.ape),
        mae: col(|s| s.mae),
        cca: col(|s| s.cca),
        hellinger_wrist_speed: None,
        l1_diversity: weighted_mean(&l1, &frames).unwrap_or(0.0),
        beat_consistency: weighted_mean(&bc_vals, &bc_w),
        fgd,
        speed_histogram: speed.total(),
        acceleration_histogram: accel.total(),
        wrist_speed_histogram: ctx.wrists.map(|w| speed.sum_of(&w)),
        per_sequence,
    })
}

fn sequence_report(s: &Loaded, gt: Option<&Loaded>, ctx: &Context) -> Result<SequenceReport> {
    let what = s.path.display().to_string();
    let m = &s.motion;
    let (ape, mae, cca) = match gt {
        Some(gl) => {
            let g = &gl.motion;
            if (g.fps() - m.fps()).abs() > 1e-9 * g.fps() {
                return Err(Error::Input {
                    path: s.path.clone(),
                    message: format!(
                        "{} fps, but its ground truth {} is {} fps (pass --fps to treat both alike)",
                        m.fps(),
                        gl.path.display(),
                        g.fps()
                    ),
                });
            }
            let at = |e: Error| Error::Input {
                path: s.path.clone(),
                message: e.to_string(),
            };
            (
                Some(positional::ape(g, m).map_err(at)?),
                Some(positional::mae(g, m).map_err(at)?),
                cca::cca(g, m).map_err(at)?,
            )
        }
        None => (None, None, None),
    };
    let bc = match ctx.onsets {
        // The onsets belong to the ground truth's recording (files paired by position may have
        // other stems).
        Some(on) => {
            let stem = gt.map_or(&s.stem, |g| &g.stem);
            beat::beat_consistency(m, &on[stem], ctx.mean_speed, HIP_JOINTS)?
        }
        None => None,
    };
    Ok(SequenceReport {
        stem: s.stem.clone(),
        frames: m.num_frames(),
        fps: m.fps(),
        jerk: kinematics::average_jerk(m, &what)?,
        acceleration: kinematics::average_acceleration(m, &what)?,
        ape,
        mae,
        cca,
        l1_diversity: kinematics::l1_diversity(m),
        beat_consistency: bc,
    })
}

impl Evaluation {
    /// A plain-text table of the aggregated metrics, with a header saying what was measured.
    pub fn to_table(&self) -> String {
        let ms = |m: &Option<MeanStd>, prec: usize| {
            m.map_or("-".to_string(), |m| {
                format!("{:.prec$} ± {:.prec$}", m.mean, m.std)
            })
        };
        let opt =
            |v: Option<f64>, prec: usize| v.map_or("-".to_string(), |v| format!("{v:.prec$}"));
        let mut header = METRIC_COLUMNS.to_vec();
        header.push("L1Div");
        let with_bc = self.systems.iter().any(|s| s.beat_consistency.is_some());
        let with_fgd = self.fgd_model.is_some();
        if with_bc {
            header.push("BC");
        }
        if with_fgd {
            header.extend(["FGD", "FGD raw"]);
        }
        let mut rows: Vec<Vec<String>> = vec![header.iter().map(|s| s.to_string()).collect()];
        for s in &self.systems {
            let mut r = vec![
                s.name.clone(),
                s.sequences.to_string(),
                ms(&Some(s.jerk), 1),
                ms(&Some(s.acceleration), 1),
                ms(&s.ape, 2),
                ms(&s.mae, 2),
                ms(&s.cca, 3),
                opt(s.hellinger_wrist_speed, 4),
                format!("{:.2}", s.l1_diversity),
            ];
            if with_bc {
                r.push(opt(s.beat_consistency, 3));
            }
            if with_fgd {
                r.push(opt(s.fgd.map(|f| f.latent), 3));
                r.push(opt(s.fgd.and_then(|f| f.raw), 2));
            }
            rows.push(r);
        }
        let mut out = String::new();
        out.push_str(&format!(
            "{} points evaluated ({}); frame rate from {}; histograms without the first {HIP_JOINTS} (hips); Hellinger on wrist speed ({})\n",
            self.joints.len(),
            abbreviate(&self.joints),
            self.fps_source,
            self.wrists.as_ref().map_or("no wrist joints found".to_string(), |w| w.join(" + ")),
        ));
        if let Some(f) = &self.fgd_model {
            out.push_str(&format!(
                "FGD: windows of {} frames at {} fps; depends on the autoencoder's training data: {}\n",
                f.n_frames, f.fps, f.training_data
            ));
        }
        out.push_str(&render_table(&rows));
        out
    }
}

/// Rows as aligned columns (the first left-aligned, the others right-aligned), a rule under the
/// header row.
pub(crate) fn render_table(rows: &[Vec<String>]) -> String {
    let Some(first) = rows.first() else {
        return String::new();
    };
    let widths: Vec<usize> = (0..first.len())
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for (i, r) in rows.iter().enumerate() {
        let cells: Vec<String> = r
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(c, (v, w))| {
                let pad = w - v.chars().count();
                if c == 0 {
                    format!("{v}{}", " ".repeat(pad))
                } else {
                    format!("{}{v}", " ".repeat(pad))
                }
            })
            .collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
        if i == 0 {
            out.push_str(
                &widths
                    .iter()
                    .map(|w| "-".repeat(*w))
                    .collect::<Vec<_>>()
                    .join("  "),
            );
            out.push('\n');
        }
    }
    out
}

pub(crate) fn abbreviate(names: &[String]) -> String {
    if names.len() <= 6 {
        names.join(", ")
    } else {
        format!(
            "{}, …, {}",
            names[..3].join(", "),
            names[names.len() - 2..].join(", ")
        )
    }
}
