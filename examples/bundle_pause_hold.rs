//! Set (or remove) the pause hold of a model bundle: the motion stage that damps the model's
//! motion about its slow trend where the speech analysis finds a pause (`smooth::PauseHold`).
//!
//! ```text
//! cargo run --release --example bundle_pause_hold -- IN.safetensors OUT.safetensors \
//!     [--pause-gain 0.15] [--trend-rate 0.1] [--ramp-rate 0.3] | --off
//! ```
//! The weights, normalisation and everything else of the bundle stay as they are; a provenance
//! note records the change. This is how the shipped default model got its hold
//! ([docs/default-model.md](../docs/default-model.md)).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Parser;

#[derive(Parser)]
#[command(about = "Set or remove the pause hold of a model bundle")]
struct Args {
    /// The bundle to read.
    input: PathBuf,
    /// Where to write the changed bundle (not the input).
    output: PathBuf,
    /// How much of the motion about its trend passes in a pause.
    #[arg(long, default_value_t = 0.15)]
    pause_gain: f64,
    /// How fast the trend follows the poses (per frame).
    #[arg(long, default_value_t = 0.1)]
    trend_rate: f64,
    /// How fast the gain moves between speech and pause (per frame).
    #[arg(long, default_value_t = 0.3)]
    ramp_rate: f64,
    /// Remove the pause hold instead.
    #[arg(long)]
    off: bool,
}

fn main() -> ExitCode {
    gesturegen::cli::report(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    if args.input == args.output {
        bail!(
            "write the changed bundle to another file than {}",
            args.input.display()
        );
    }
    let mut bundle = model::ModelBundle::load(&args.input)?;
    let recipe = model::PauseHoldRecipe {
        pause_gain: args.pause_gain,
        trend_rate: args.trend_rate,
        ramp_rate: args.ramp_rate,
    };
    if !args.off && !recipe.filter().is_valid() {
        bail!("every pause-hold parameter must be in [0, 1]: {recipe:?}");
    }
    bundle.info.pause_hold = (!args.off).then_some(recipe);
    bundle.info.provenance.notes.push(match bundle.info.pause_hold {
        Some(r) => format!(
            "pause hold: gain {} in pauses, trend rate {}, ramp rate {} (set by examples/bundle_pause_hold.rs)",
            r.pause_gain, r.trend_rate, r.ramp_rate
        ),
        None => "pause hold removed (examples/bundle_pause_hold.rs)".to_string(),
    });
    bundle.save(&args.output)?;
    eprintln!("wrote {}", args.output.display());
    Ok(())
}
