//! `gesturegen motion …`: FineMotion's motion features (BVH ⇄ (N, 45) exp-map arrays at 20 fps) and
//! their normalisation statistics.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use output::{Overwrite, check_writable, write_atomic, write_bytes_atomic};

/// Motion-feature subcommands.
#[derive(Debug, Subcommand)]
pub enum MotionCommand {
    /// BVH (Trinity skeleton, any multiple of 20 fps) → (N, 45) float64 features at 20 fps.
    Encode(EncodeArgs),
    /// (N, 45) features → a full-skeleton BVH at 20 fps (root at 0, other channels from the template).
    Decode(DecodeArgs),
    /// Normalisation statistics (max |Y| and mean over all frames of all files) → mean_pose.npz.
    Stats(StatsArgs),
    /// The mean-pose baseline: for each input, an array of its length holding the mean pose of all
    /// frames of all inputs (a "system" that never moves, for `gesturegen evaluate`).
    MeanPose(MeanPoseArgs),
}

/// Arguments of `motion encode`.
#[derive(Debug, Args)]
pub struct EncodeArgs {
    /// Motion on the Trinity skeleton.
    #[arg(value_name = "IN.bvh")]
    pub input: PathBuf,
    /// Output features, float64 (N, 45), columns LeftHand α β γ … Spine α β γ.
    #[arg(short, long, value_name = "FEATS.npy")]
    pub output: PathBuf,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `motion decode`.
#[derive(Debug, Args)]
pub struct DecodeArgs {
    /// Features, float64 or float32 (N, 45).
    #[arg(value_name = "FEATS.npy")]
    pub input: PathBuf,
    /// Output BVH.
    #[arg(short, long, value_name = "OUT.bvh")]
    pub output: PathBuf,
    /// Skeleton and fill values (first frame) to use instead of the built-in Trinity template.
    #[arg(long, value_name = "T.bvh")]
    pub template: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `motion stats`.
#[derive(Debug, Args)]
pub struct StatsArgs {
    /// Feature arrays (N, 45) — the original uses every training file, i.e. all but the dev recording.
    #[arg(value_name = "FEATS.npy", required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output statistics with keys max_val and mean_pose.
    #[arg(short, long, value_name = "mean_pose.npz")]
    pub output: PathBuf,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `motion mean-pose`.
#[derive(Debug, Args)]
pub struct MeanPoseArgs {
    /// Feature arrays (N, 45), e.g. the ground truth of the sequences to evaluate.
    #[arg(value_name = "FEATS.npy", required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder (created if needed): one float64 (N, 45) array per input, same file name.
    #[arg(short, long, value_name = "OUT_DIR")]
    pub output: PathBuf,
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
}

/// Run a `motion` subcommand.
pub fn run(cmd: MotionCommand) -> Result<()> {
    match cmd {
        MotionCommand::Encode(a) => encode(a),
        MotionCommand::Decode(a) => decode(a),
        MotionCommand::Stats(a) => stats(a),
        MotionCommand::MeanPose(a) => mean_pose(a),
    }
}

/// Read an (N, 45) feature array.
fn read_features(path: &Path) -> Result<bvh::ExpMapFeatures> {
    let a = crate::npy::read(path)?;
    if a.shape.len() != 2 || a.shape[1] != bvh::features::NUM_FEATURES {
        bail!(
            "{}: expected an (N, {}) array of motion features, found shape {:?}",
            path.display(),
            bvh::features::NUM_FEATURES,
            a.shape
        );
    }
    bvh::ExpMapFeatures::new(a.data).with_context(|| path.display().to_string())
}

fn encode(args: EncodeArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let b = crate::input::read_bvh(&args.input)?;
    let f = bvh::features::encode(&b).with_context(|| args.input.display().to_string())?;
    crate::npy::write(&args.output, &f.shape(), f.as_slice(), overwrite)?;
    eprintln!(
        "wrote {} {:?} ({} frames at {} fps in)",
        args.output.display(),
        f.shape(),
        b.num_frames(),
        b.fps()
    );
    Ok(())
}

fn decode(args: DecodeArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let template = match &args.template {
        Some(path) => crate::input::read_bvh(path).context("cannot read the template")?,
        None => bvh::features::trinity_template(),
    };
    let f = read_features(&args.input)?;
    let b = bvh::features::decode(&f, &template).with_context(|| match &args.template {
        Some(t) => format!("{} with template {}", args.input.display(), t.display()),
        None => args.input.display().to_string(),
    })?;
    write_atomic(&args.output, overwrite, |w| Ok(b.write_to(w)?))?;
    eprintln!(
        "wrote {} ({} frames at 20 fps)",
        args.output.display(),
        b.num_frames()
    );
    Ok(())
}

fn stats(args: StatsArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let arrays = args
        .inputs
        .iter()
        .map(|p| read_features(p))
        .collect::<Result<Vec<_>>>()?;
    let slices: Vec<&[f64]> = arrays.iter().map(|a| a.as_slice()).collect();
    let n = bvh::Normalisation::fit(&slices, bvh::features::NUM_FEATURES)?;
    let bytes = n
        .to_npz_bytes()
        .with_context(|| format!("{}: cannot encode the statistics", args.output.display()))?;
    write_bytes_atomic(&args.output, overwrite, &bytes)?;
    let frames: usize = arrays.iter().map(|a| a.num_frames()).sum();
    eprintln!(
        "wrote {} (max_val, mean_pose over {frames} frames of {} files)",
        args.output.display(),
        arrays.len()
    );
    Ok(())
}

fn mean_pose(args: MeanPoseArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    let mut outputs = Vec::with_capacity(args.inputs.len());
    for input in &args.inputs {
        let name = input
            .file_name()
            .with_context(|| format!("{}: not a file name", input.display()))?;
        let out = args.output.join(name);
        if outputs.contains(&out) {
            bail!(
                "{}: two inputs share this file name, their outputs would collide",
                input.display()
            );
        }
        outputs.push(out);
    }
    let arrays = args
        .inputs
        .iter()
        .map(|p| read_features(p))
        .collect::<Result<Vec<_>>>()?;
    let dim = bvh::features::NUM_FEATURES;
    let frames: usize = arrays.iter().map(|a| a.num_frames()).sum();
    if frames == 0 {
        bail!("the inputs hold no frames, so they have no mean pose");
    }
    // Sequential sums over all rows of all inputs, then / N (numpy's mean over axis 0 of the
    // concatenation, up to its pairwise summation).
    let mut mean = vec![0.0; dim];
    for a in &arrays {
        for row in a.as_slice().chunks_exact(dim) {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += v;
            }
        }
    }
    for m in &mut mean {
        *m /= frames as f64;
    }
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("{}: cannot create the folder", args.output.display()))?;
    for out in &outputs {
        check_writable(out, overwrite)?;
    }
    for (a, out) in arrays.iter().zip(&outputs) {
        let data = mean.repeat(a.num_frames());
        crate::npy::write(out, &[a.num_frames(), dim], &data, overwrite)?;
    }
    eprintln!(
        "wrote {} arrays to {} (the mean pose of {frames} frames of {} files)",
        outputs.len(),
        args.output.display(),
        arrays.len()
    );
    Ok(())
}
