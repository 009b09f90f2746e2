//! `gesturegen evaluate`: the GENEA objective metrics of one or more systems against a ground
//! truth, and `gesturegen evaluate fgd-train`: the autoencoder that FGD needs.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{ArgAction, Args, Subcommand};

use eval::corpus::{self, Skeletal};
use eval::fgd::{FgdConfig, FgdModel};
use eval::report::{self, Options, SystemFiles};

use output::{Overwrite, check_writable, write_bytes_atomic};

/// Arguments of `evaluate`: either the metrics (flags) or a subcommand.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvaluateArgs {
    /// Train the FGD autoencoder instead of evaluating.
    #[command(subcommand)]
    pub command: Option<EvaluateCommand>,
    /// The metrics to compute.
    #[command(flatten)]
    pub metrics: MetricsArgs,
}

/// Subcommands of `evaluate`.
#[derive(Debug, Subcommand)]
pub enum EvaluateCommand {
    /// Train the GENEA-style FGD autoencoder on ground-truth BVH files.
    FgdTrain(FgdTrainArgs),
}

/// Arguments of the metrics run.
#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// Ground-truth BVH files, or directories of them.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR|FILES")]
    pub gt: Vec<PathBuf>,
    /// The systems (`--pred`, repeatable).
    #[command(flatten)]
    pub pred: PredArgs,
    /// Names of the systems, in `--pred` order (default: the directory or file name).
    #[arg(long, num_args = 1.., value_name = "NAME")]
    pub name: Vec<String>,
    /// Frame rate of every file, instead of the BVH frame times.
    #[arg(long, value_name = "F")]
    pub fps: Option<f64>,
    /// Joints (or `<joint>_Nub` end sites) to evaluate, comma-separated; the first two count as the
    /// hips that the histograms drop. Default: every joint of the first ground-truth file.
    #[arg(long, value_delimiter = ',', value_name = "J1,J2,…")]
    pub joints: Option<Vec<String>>,
    /// Directory of `<stem>.wav` speech files, or the WAV of a single ground-truth file: adds beat
    /// consistency.
    #[arg(long, value_name = "DIR|FILE.wav")]
    pub audio: Option<PathBuf>,
    /// An autoencoder from `evaluate fgd-train`: adds FGD.
    #[arg(long, value_name = "F")]
    pub fgd: Option<PathBuf>,
    /// Also write every metric, per sequence and per system, as JSON.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Also draw the speed histograms of every system against the ground truth as a PNG.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Replace existing --json / --plot outputs.
    #[arg(long)]
    pub force: bool,
    /// Reproduce the numbers of published evaluation scripts, quirks included, instead of the
    /// metrics as their formulas intend (see docs/cli.md).
    #[arg(long, value_enum, value_name = "SCRIPTS")]
    pub compat: Option<Compat>,
}

/// Published evaluation code whose outputs `--compat` reproduces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Compat {
    /// The GENEA 2020 numerical evaluation scripts (jerk, acceleration, histograms, Hellinger, CCA)
    /// and gesticulator's calc_errors.py (APE, MAE), at their fixed 20 fps.
    Genea2020,
}

/// `--pred DIR|FILES`, repeatable: one group of files per occurrence. clap's derive only groups
/// occurrences (`Vec<Vec<_>>`) behind an unstable feature, so this argument is declared by hand.
#[derive(Debug, Clone, Default)]
pub struct PredArgs {
    /// The files or directories of each system, in the order given.
    pub systems: Vec<Vec<PathBuf>>,
}

impl clap::FromArgMatches for PredArgs {
    fn from_arg_matches(m: &clap::ArgMatches) -> std::result::Result<Self, clap::Error> {
        let systems = m
            .get_occurrences::<PathBuf>("pred")
            .map(|o| o.map(|vals| vals.cloned().collect()).collect())
            .unwrap_or_default();
        Ok(PredArgs { systems })
    }

    fn update_from_arg_matches(
        &mut self,
        m: &clap::ArgMatches,
    ) -> std::result::Result<(), clap::Error> {
        *self = PredArgs::from_arg_matches(m)?;
        Ok(())
    }
}

impl Args for PredArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        cmd.arg(
            clap::Arg::new("pred")
                .long("pred")
                .required(true)
                .num_args(1..)
                .action(ArgAction::Append)
                .value_name("DIR|FILES")
                .value_parser(clap::value_parser!(PathBuf))
                .help("One system's BVH files or directory, paired with the ground truth by file stem (files given one by one whose stems share none with the ground truth pair by position); repeat --pred to compare several systems in one table"),
        )
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        PredArgs::augment_args(cmd)
    }
}

/// Arguments of `evaluate fgd-train`.
#[derive(Debug, Args)]
pub struct FgdTrainArgs {
    /// Ground-truth BVH files, or directories of them (the autoencoder's training data).
    #[arg(long, required = true, num_args = 1.., value_name = "DIR|FILES")]
    pub data: Vec<PathBuf>,
    /// Output file.
    #[arg(short, long, value_name = "fgd.safetensors")]
    pub output: PathBuf,
    /// Joints whose positions the autoencoder reads, comma-separated (default: every joint of the
    /// first file). Evaluated files must have them.
    #[arg(long, value_delimiter = ',', value_name = "J1,J2,…")]
    pub joints: Option<Vec<String>>,
    /// Frame rate of every file, instead of the BVH frame times.
    #[arg(long, value_name = "F")]
    pub fps: Option<f64>,
    /// Frames per window.
    #[arg(long, default_value_t = 30)]
    pub window: usize,
    /// Frame rate the motion is resampled to before windowing.
    #[arg(long, default_value_t = 20.0)]
    pub window_fps: f64,
    /// Training epochs.
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Windows per batch.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Seed of the initialisation and shuffling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Run `evaluate` or its subcommand.
pub fn run(args: EvaluateArgs) -> Result<()> {
    match args.command {
        Some(EvaluateCommand::FgdTrain(a)) => fgd_train(a),
        None => metrics(args.metrics),
    }
}

fn default_name(inputs: &[PathBuf], index: usize) -> String {
    match inputs {
        [one] => {
            let name = if one.is_dir() {
                one.file_name()
            } else {
                one.file_stem()
            };
            name.map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("system {}", index + 1))
        }
        _ => format!("system {}", index + 1),
    }
}

fn metrics(args: MetricsArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    for out in [&args.json, &args.plot].into_iter().flatten() {
        check_writable(out, overwrite)?;
    }
    if args.name.len() > args.pred.systems.len() {
        return Err(crate::cli::UsageError(format!(
            "{} names given for {} --pred systems",
            args.name.len(),
            args.pred.systems.len()
        ))
        .into());
    }
    let gt_files = corpus::list_bvh(&args.gt).context("--gt")?;
    let mut systems = Vec::new();
    for (i, inputs) in args.pred.systems.iter().enumerate() {
        let name = args
            .name
            .get(i)
            .cloned()
            .unwrap_or_else(|| default_name(inputs, i));
        let files = corpus::list_bvh(inputs).with_context(|| format!("--pred ({name})"))?;
        systems.push(SystemFiles { name, files });
    }
    let fgd = match &args.fgd {
        Some(p) => Some(FgdModel::load(p)?),
        None => None,
    };
    let given_as_files = args
        .gt
        .iter()
        .chain(args.pred.systems.iter().flatten())
        .all(|p| !p.is_dir());
    if args.compat == Some(Compat::Genea2020) {
        let unsupported: Vec<&str> = [
            (args.fps.is_some(), "--fps (the 2020 scripts assume 20 fps)"),
            (
                args.audio.is_some(),
                "--audio (no beat consistency in the 2020 scripts)",
            ),
            (args.fgd.is_some(), "--fgd (no FGD in the 2020 scripts)"),
            (args.plot.is_some(), "--plot"),
        ]
        .iter()
        .filter(|(given, _)| *given)
        .map(|(_, what)| *what)
        .collect();
        if !unsupported.is_empty() {
            return Err(crate::cli::UsageError(format!(
                "--compat genea2020 computes the 2020 scripts' metrics only; remove {}",
                unsupported.join(", ")
            ))
            .into());
        }
    }
    let options = Options {
        fps: args.fps,
        joints: args.joints.clone(),
        audio: args.audio.clone(),
        fgd: fgd.as_ref(),
        pair_by_position: given_as_files,
    };
    if args.compat == Some(Compat::Genea2020) {
        let numbers = eval::genea2020::evaluate(&gt_files, &systems, &options)?;
        for w in &numbers.warnings {
            eprintln!("warning: {w}");
        }
        print!("{}", numbers.to_table());
        if let Some(path) = &args.json {
            let mut text = serde_json::to_string_pretty(&numbers).context("JSON encoding")?;
            text.push('\n');
            write_bytes_atomic(path, overwrite, text.as_bytes())?;
        }
        return Ok(());
    }
    let evaluation = report::evaluate(&gt_files, &systems, &options)?;
    for w in &evaluation.warnings {
        eprintln!("warning: {w}");
    }
    print!("{}", evaluation.to_table());
    if let Some(path) = &args.json {
        let mut text = serde_json::to_string_pretty(&evaluation).context("JSON encoding")?;
        text.push('\n');
        write_bytes_atomic(path, overwrite, text.as_bytes())?;
    }
    if let Some(path) = &args.plot {
        let png = eval::plot::speed_histograms_png(&evaluation, path)?;
        write_bytes_atomic(path, overwrite, &png)?;
    }
    Ok(())
}

fn describe(inputs: &[PathBuf]) -> String {
    inputs
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn fgd_train(args: FgdTrainArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let files = corpus::list_bvh(&args.data).context("--data")?;
    let skeletal: Vec<Skeletal> = files
        .iter()
        .map(|p| Skeletal::load(p, args.fps))
        .collect::<eval::Result<_>>()?;
    let joints = match &args.joints {
        Some(j) => j.clone(),
        None => skeletal[0].joint_names(),
    };
    let motions: Vec<eval::Motion> = skeletal
        .iter()
        .map(|s| s.select(&joints))
        .collect::<eval::Result<_>>()?;
    drop(skeletal);
    let frames: usize = motions.iter().map(eval::Motion::num_frames).sum();
    let training_data = format!(
        "{} BVH files ({frames} frames) from {}",
        motions.len(),
        describe(&args.data)
    );
    let config = FgdConfig {
        n_frames: args.window,
        fps: args.window_fps,
        stride: args.window / 2,
        epochs: args.epochs,
        batch_size: args.batch_size,
        seed: args.seed,
        ..FgdConfig::default()
    };
    eprintln!(
        "training the FGD autoencoder on {training_data}: {} joints, windows of {} frames at {} fps",
        joints.len(),
        config.n_frames,
        config.fps
    );
    let model = FgdModel::train(&motions, joints, training_data, &config, |epoch, loss| {
        eprintln!("epoch {}/{}: loss {loss:.4}", epoch + 1, config.epochs);
    })?;
    write_bytes_atomic(&args.output, overwrite, &model.to_bytes()?)?;
    eprintln!(
        "wrote {} (FGD values depend on this autoencoder and its training data: compare only numbers from the same file)",
        args.output.display()
    );
    Ok(())
}
