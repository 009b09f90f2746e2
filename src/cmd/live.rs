//! `gesturegen live`: a WAV played as if it were live speech, motion generated chunk by chunk as
//! the audio arrives (headless: the motion goes to `--record`, latency statistics to stderr and
//! `--stats-json`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::live::{self, Pacing};
use crate::output::{Overwrite, check_writable};
use crate::pipeline::{Options, Pipeline};

/// Arguments of `live`.
#[derive(Debug, Args)]
pub struct LiveArgs {
    /// A WAV file played as if live: fed in 10-ms blocks at real time (or `--speed` times faster).
    #[arg(
        long,
        value_name = "speech.wav",
        required_unless_present = "stdin",
        conflicts_with = "stdin"
    )]
    pub input: Option<PathBuf>,
    /// Raw PCM read from standard input as it arrives, `s16le:RATE:CHANNELS` (e.g.
    /// `ffmpeg -i IN -f s16le -ac 1 -ar 44100 - | gesturegen live --stdin s16le:44100:1 …`).
    #[arg(long, value_name = "s16le:RATE:CHANNELS")]
    pub stdin: Option<live::RawFormat>,
    /// Play the input this many times faster than real time.
    #[arg(long, default_value_t = 1.0, value_name = "N")]
    pub speed: f64,
    /// Model bundle (default: the built-in model). Audio-only models only.
    #[arg(long, value_name = "M.safetensors")]
    pub model: Option<PathBuf>,
    /// Output skeleton (default: the bundle's, else the Trinity template).
    #[arg(long, value_name = "T.bvh")]
    pub template: Option<PathBuf>,
    /// Write the motion as it is produced; the file is complete (header frame count right) when
    /// the input ends or a Ctrl-C stops the run.
    #[arg(long, value_name = "OUT.bvh")]
    pub record: Option<PathBuf>,
    /// Also write the run's statistics (frames, chunks, latency percentiles) as JSON.
    #[arg(long, value_name = "F.json")]
    pub stats_json: Option<PathBuf>,
    /// Run without a window (the only mode so far: the live viewer is not built yet).
    #[arg(long)]
    pub headless: bool,
    /// Replace existing --record / --stats-json outputs.
    #[arg(long)]
    pub force: bool,
}

/// Run `live`.
pub fn run(args: LiveArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    if !args.headless {
        eprintln!("note: the live viewer is not built yet; running headless (--headless)");
    }
    for out in [&args.record, &args.stats_json].into_iter().flatten() {
        check_writable(out, overwrite)?;
    }
    let pipeline = Pipeline::load(
        args.model.as_deref(),
        args.template.as_deref(),
        Options::default(),
    )?;
    let input = match (&args.input, args.stdin) {
        (Some(path), _) => live::Input::File {
            path,
            pacing: Pacing { speed: args.speed },
        },
        (None, Some(format)) => live::Input::Stdin(format),
        (None, None) => {
            return Err(
                crate::cli::UsageError("give --input FILE.wav or --stdin FORMAT".into()).into(),
            );
        }
    };
    let stats = live::run(
        &pipeline,
        input,
        args.record.as_deref().map(|p| (p, overwrite)),
    )?;
    for n in &stats.notices {
        eprintln!("note: {n}");
    }
    let written = args
        .record
        .as_ref()
        .map_or(String::new(), |p| format!("; wrote {}", p.display()));
    eprintln!(
        "{}{} s of audio at {}× in {:.2} s: {} frames in {} chunks; latency p50 {:.0} ms, p95 {:.0} ms, max {:.0} ms{written}",
        if stats.interrupted {
            "stopped after "
        } else {
            ""
        },
        format_args!("{:.2}", stats.audio_seconds),
        stats.speed,
        stats.wall_seconds,
        stats.frames,
        stats.chunks,
        stats.latency_ms.p50,
        stats.latency_ms.p95,
        stats.latency_ms.max,
    );
    if let Some(path) = &args.stats_json {
        live::write_stats(&stats, path, overwrite)?;
    }
    match crate::interrupt::received() {
        Some(signal) if stats.interrupted => Err(signal.into()),
        _ => Ok(()),
    }
}
