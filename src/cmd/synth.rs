//! `gesturegen synth IN.wav -o OUT.bvh`: procedural, audio-driven gestures (the rule-based baseline
//! and the demo corpus's motion).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use output::{Overwrite, check_writable, write_atomic};

/// Arguments of `synth`.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Speech recording (WAV; stereo is averaged to mono).
    #[arg(value_name = "IN.wav")]
    pub input: PathBuf,
    /// Output motion (BVH on the template's skeleton).
    #[arg(short, long, value_name = "OUT.bvh")]
    pub output: PathBuf,
    /// Seed of the speaker's habits and every random choice: the same seed gives the same motion.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Output frames per second.
    #[arg(long, value_name = "FPS", default_value_t = 60.0)]
    pub fps: f64,
    /// Skeleton and fixed channels (legs, fingers, Hips) to use instead of the built-in Trinity template.
    #[arg(long, value_name = "T.bvh")]
    pub template: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Synthesise motion for one recording and write it.
pub fn run(args: SynthArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let template = match &args.template {
        Some(path) => crate::input::read_bvh(path)
            .with_context(|| format!("{}: cannot read the template", path.display()))?,
        None => bvh::features::trinity_template(),
    };
    let wav = audio::Wav::read_with(&args.input, audio::StereoMix::Average)?;
    let options = synth::SynthOptions {
        seed: args.seed,
        fps: args.fps,
    };
    let motion =
        synth::synthesize(&wav, &template, &options).with_context(|| match &args.template {
            Some(t) => format!("{} with template {}", args.input.display(), t.display()),
            None => args.input.display().to_string(),
        })?;
    write_atomic(&args.output, overwrite, |w| Ok(motion.write_to(w)?))?;
    eprintln!(
        "wrote {} ({} frames, {:.2} s at {} fps, seed {})",
        args.output.display(),
        motion.num_frames(),
        motion.duration(),
        args.fps,
        args.seed
    );
    Ok(())
}
