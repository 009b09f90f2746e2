//! `gesturegen features IN.wav -o OUT.npy`: the 20-fps MFCC features FineMotion's models take.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, ValueEnum};

use output::{Overwrite, check_writable};

/// How stereo is mixed to mono.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StereoMixArg {
    /// As the original: 16-bit channels summed in int16 (wrapping on overflow), then halved.
    Wrap,
    /// The true average of the two channels.
    Average,
}

impl From<StereoMixArg> for audio::StereoMix {
    fn from(mix: StereoMixArg) -> Self {
        match mix {
            StereoMixArg::Wrap => audio::StereoMix::Wrap,
            StereoMixArg::Average => audio::StereoMix::Average,
        }
    }
}

/// Arguments of `features`.
#[derive(Debug, Args)]
pub struct FeaturesArgs {
    /// Speech recording (WAV: PCM 8/16/24/32-bit or float 32-bit, 8–192 kHz, any channel count).
    #[arg(value_name = "IN.wav")]
    pub input: PathBuf,
    /// Output array: float64 (N, 26), or (N, 61, 26) with --context.
    #[arg(short, long, value_name = "OUT.npy")]
    pub output: PathBuf,
    /// Write the 61-frame context windows (30 silence frames of padding on each side).
    #[arg(long)]
    pub context: bool,
    /// Stereo to mono mix.
    #[arg(long, value_enum, default_value_t = StereoMixArg::Wrap)]
    pub stereo_mix: StereoMixArg,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Compute the features of one recording and write them as .npy.
pub fn run(args: FeaturesArgs) -> Result<()> {
    // The blocks of bytes and samples a file passes through are served from the heap and reused
    // instead of being page-faulted in afresh (docs/performance.md).
    model::train::keep_freed_memory();
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    // Read a block at a time (no copy of the whole signal) wherever `audio::WavStream` can.
    // The features of a long recording are kept in a temporary file, and the output is written
    // as it is read back: memory does not grow with the length, with --context neither.
    let audio::FileFeatures {
        mut features,
        duration_s,
        sample_rate,
        channels,
        encoding,
    } = audio::file_features(&args.input, args.stereo_mix.into())?;
    let frames = features.rows();
    if frames == 0 {
        eprintln!(
            "warning: {}: {duration_s:.3} s of audio is shorter than one 20-fps feature frame; writing 0 frames",
            args.input.display(),
        );
    }
    let shape = if args.context {
        let width = 2 * audio::CONTEXT_HALF_WIDTH + 1;
        vec![frames, width, audio::NUM_COEFFS]
    } else {
        vec![frames, audio::NUM_COEFFS]
    };
    crate::npy::write_pieces(&args.output, &shape, overwrite, |put| {
        if !args.context {
            return features.for_each_block(put);
        }
        let mut windows =
            audio::ContextWindowStream::new(audio::CONTEXT_HALF_WIDTH, audio::SILENCE_VECTOR);
        features.for_each_row(|row| put(&windows.push(row.try_into().expect("whole frames"))))?;
        put(&windows.finish())
    })?;
    eprintln!(
        "wrote {} {:?} ({:.2} s, {} Hz, {} ch {})",
        args.output.display(),
        shape,
        duration_s,
        sample_rate,
        channels,
        encoding
    );
    Ok(())
}
