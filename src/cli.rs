//! Argument parsing, dispatch, error reporting and exit codes shared by every binary.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::cmd;

/// Speech to upper-body gesture motion (BVH): a faithful, fast port of FineMotion (GENEA 2020).
#[derive(Debug, Parser)]
#[command(name = "gesturegen", version, long_version = long_version(), about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Every subcommand of `gesturegen`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect, re-save and compute positions of BVH files.
    #[command(subcommand)]
    Bvh(cmd::bvh::BvhCommand),
    /// FineMotion motion features: BVH ⇄ (N, 45) exp-map arrays at 20 fps, normalisation statistics.
    #[command(subcommand)]
    Motion(cmd::motion::MotionCommand),
    /// Objective metrics of systems against a ground truth (GENEA: jerk, acceleration, speed
    /// histograms, Hellinger, APE/MAE, CCA, beat consistency, diversity, FGD).
    Evaluate(cmd::evaluate::EvaluateArgs),
    /// Convert an original FineMotion checkpoint + mean_pose.npz into one model bundle.
    Convert(cmd::convert::ConvertArgs),
    /// Compute the 20-fps MFCC features of a WAV (FineMotion's model input) as .npy.
    Features(cmd::features::FeaturesArgs),
    /// Watch BVH files as stick figures (live reload, audio), or render a frame to a PNG.
    Preview(cmd::preview::PreviewArgs),
    /// Procedural, audio-driven gestures on the Trinity skeleton (a rule-based baseline).
    Synth(cmd::synth::SynthArgs),
    /// Speech WAV (+ transcript) → BVH motion with a model bundle; many files in parallel.
    Generate(cmd::generate::GenerateArgs),
    /// Play speech as if live (a WAV, raw PCM on stdin, the microphone) and generate motion chunk
    /// by chunk: shown in a window, recorded, sent to an avatar (--vmc).
    Live(cmd::live::LiveArgs),
    /// Retarget motion onto a standard humanoid skeleton (Unity / VRM / Mixamo bone names).
    Retarget(cmd::retarget::RetargetArgs),
    /// Send a BVH file to an avatar app over the VMC protocol (OSC over UDP), in real time.
    Stream(cmd::stream::StreamArgs),
    /// Train a FineMotion generator on a GENEA-layout dataset (Audio/*.wav + Motion/*.bvh).
    Train(cmd::train::TrainArgs),
}

/// What `--version` prints: the version, the built-in default model and whether the previewer has
/// sound in this build.
pub fn long_version() -> &'static str {
    static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TEXT.get_or_init(|| {
        use crate::pipeline::{DEFAULT_MODEL, DEFAULT_MODEL_NAME};
        // Built with every command's arguments: the metadata only, not the tensors.
        let model = match model::ModelBundle::info_from_bytes(
            DEFAULT_MODEL,
            std::path::Path::new(DEFAULT_MODEL_NAME),
        ) {
            Ok(info) => format!(
                "{} model, {}{}",
                info.hparams.kind,
                info.provenance.source,
                if info.pause_hold.is_some() {
                    ", pause hold (--no-pause-hold turns it off)"
                } else {
                    ""
                }
            ),
            Err(e) => format!("unreadable ({e})"),
        };
        let sound = if cfg!(feature = "sound") {
            "yes"
        } else {
            "no (build with --features sound, which needs libasound2-dev)"
        };
        format!(
            "{}\n{DEFAULT_MODEL_NAME}: {model}\nsound in the previewer: {sound}",
            env!("CARGO_PKG_VERSION")
        )
    })
}

/// Exit code for work that failed (bad input file, I/O error…). Usage errors exit with 2 (clap).
pub const EXIT_FAILURE: u8 = 1;

/// Exit code for usage errors: clap's, and a command's own checks of how its arguments combine.
pub const EXIT_USAGE: u8 = 2;

/// A wrong combination of arguments found by a command itself (reported with exit code 2).
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Run a parsed command line and turn its outcome into an exit code, printing errors as one line.
pub fn run(cli: Cli) -> ExitCode {
    // The commands that stop cleanly at their safe points (see crate::interrupt); the others keep
    // the default action of the signals.
    if matches!(
        cli.command,
        Command::Generate(_) | Command::Train(_) | Command::Live(_) | Command::Stream(_)
    ) {
        crate::interrupt::install();
    }
    let result = match cli.command {
        Command::Bvh(c) => cmd::bvh::run(c),
        Command::Motion(c) => cmd::motion::run(c),
        Command::Evaluate(a) => cmd::evaluate::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Features(a) => cmd::features::run(a),
        Command::Preview(a) => cmd::preview::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Generate(a) => cmd::generate::run(a),
        Command::Live(a) => cmd::live::run(a),
        Command::Retarget(a) => cmd::retarget::run(a),
        Command::Stream(a) => cmd::stream::run(a),
        Command::Train(a) => cmd::train::run(a),
    };
    report(result)
}

/// Print an error (with its chain of causes on the same line) and map it to an exit code.
pub fn report(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            if let Some(i) = err.downcast_ref::<crate::interrupt::Interrupted>() {
                eprintln!("{i}");
                return ExitCode::from(i.exit_code());
            }
            eprintln!("error: {}", one_line(&err));
            let usage = err.downcast_ref::<UsageError>().is_some();
            ExitCode::from(if usage { EXIT_USAGE } else { EXIT_FAILURE })
        }
    }
}

/// `outer: cause: root cause`, without backtraces.
pub fn one_line(err: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in err.chain() {
        let s = cause.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}

/// Entry point of the `gesturegen` binary.
pub fn main() -> ExitCode {
    run(Cli::parse())
}
