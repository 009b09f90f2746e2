//! `gesturegen live`: a WAV played as if it were live speech (or raw PCM from standard input),
//! motion generated chunk by chunk as the audio arrives: shown in a window as it comes (the
//! figure, the audio so far, the latency), or headless; the motion goes to `--record`, latency
//! statistics to stderr and `--stats-json`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::live::{self, Pacing};
use crate::pipeline::{Options, Pipeline};
use output::{Overwrite, check_writable};

/// Arguments of `live`.
#[derive(Debug, Args)]
pub struct LiveArgs {
    /// A WAV file played as if live: fed in 10-ms blocks at real time (or `--speed` times faster).
    /// Without --input or --stdin: the microphone.
    #[arg(long, value_name = "speech.wav", conflicts_with = "stdin")]
    pub input: Option<PathBuf>,
    /// The microphone to record from, by name (see --list-devices; default: the system's default
    /// input device).
    #[arg(long, value_name = "NAME", conflicts_with_all = ["input", "stdin"])]
    pub device: Option<String>,
    /// List the audio input devices and exit.
    #[arg(long)]
    pub list_devices: bool,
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
    /// Run without a window.
    #[arg(long)]
    pub headless: bool,
    /// Without a window, render the live viewer as it is when the run ends (with --until: at
    /// that time) to this PNG.
    #[arg(long, value_name = "OUT.png", conflicts_with = "headless")]
    pub screenshot: Option<PathBuf>,
    /// Stop after this many seconds of the --input file.
    #[arg(long, value_name = "SECONDS", requires = "input")]
    pub until: Option<f64>,
    /// Send the motion to an avatar app over the VMC protocol (OSC over UDP) as it is produced:
    /// HOST:PORT, or HOST for port 39539 (VSeeFace, Warudo, VMagicMirror, EVMC4U).
    #[arg(long, value_name = "HOST:PORT")]
    pub vmc: Option<String>,
    /// VMC bundles per second: between the 20-fps poses, rotations are interpolated (slerp).
    #[arg(long, value_name = "FPS", default_value_t = 60.0, requires = "vmc")]
    pub vmc_fps: f64,
    /// Leave the model's motion as it comes in pauses (see `generate --no-pause-hold`).
    #[arg(long)]
    pub no_pause_hold: bool,
    /// Replace existing --record / --stats-json outputs.
    #[arg(long)]
    pub force: bool,
}

/// How long the VMC playout waits after the first pose before it plays it: motion comes a chunk
/// at a time, and this absorbs the jitter of the chunks' arrival, so the avatar does not hold a
/// pose waiting for the next chunk.
const VMC_START_DELAY: std::time::Duration = std::time::Duration::from_millis(250);

/// This build reads no microphone: the error says what to do instead.
#[cfg(not(feature = "sound"))]
fn no_microphone() -> anyhow::Error {
    crate::cli::UsageError(
        "this build reads no microphone (build with --features sound, which needs libasound2-dev); \
         play a file with --input FILE.wav, or pipe raw PCM with --stdin s16le:RATE:CHANNELS"
            .into(),
    )
    .into()
}

/// Run `live`.
pub fn run(args: LiveArgs) -> Result<()> {
    if args.list_devices {
        #[cfg(feature = "sound")]
        for name in crate::mic::list_devices()? {
            println!("{name}");
        }
        #[cfg(not(feature = "sound"))]
        return Err(no_microphone());
        #[cfg(feature = "sound")]
        return Ok(());
    }
    let overwrite = Overwrite::from_force(args.force);
    for out in [&args.record, &args.stats_json, &args.screenshot]
        .into_iter()
        .flatten()
    {
        check_writable(out, overwrite)?;
    }
    if let Some(s) = args.until
        && !(s.is_finite() && s >= 0.0)
    {
        return Err(
            crate::cli::UsageError(format!("--until {s}: must be a number of seconds")).into(),
        );
    }
    let window = !args.headless && args.screenshot.is_none();
    if window && let Err(viewer::Error::NoDisplay { reason }) = viewer::check_display() {
        // before any audio is played
        return Err(crate::cli::UsageError(format!(
            "no display for the live window ({reason}); run with --headless, render it with \
             --screenshot OUT.png, or start it on a virtual X display: `xvfb-run -a gesturegen live …`"
        ))
        .into());
    }
    let pipeline = Pipeline::load(
        args.model.as_deref(),
        args.template.as_deref(),
        Options {
            pause_hold: !args.no_pause_hold,
            ..Options::default()
        },
    )?;
    // kept while the run lasts: dropping it stops the recording
    #[cfg(feature = "sound")]
    let mut _mic: Option<cpal::Stream> = None;
    let input = match (&args.input, args.stdin) {
        (Some(path), _) => live::Input::File {
            path,
            pacing: Pacing {
                speed: args.speed,
                until_s: args.until,
            },
        },
        (None, Some(format)) => live::Input::Stdin(format),
        #[cfg(feature = "sound")]
        (None, None) => {
            let mic = crate::mic::open(args.device.as_deref())?;
            let source = mic.source;
            _mic = Some(mic.stream);
            eprintln!(
                "recording from {} at {} Hz; Ctrl-C stops",
                source.name, source.rate
            );
            live::Input::Blocks(source)
        }
        #[cfg(not(feature = "sound"))]
        (None, None) => return Err(no_microphone()),
    };
    let record = args.record.as_deref().map(|p| (p, overwrite));
    let playout = match &args.vmc {
        Some(spec) => {
            let template = pipeline.template();
            // a file plays at --speed, and so does its motion
            let speed = if args.input.is_some() {
                args.speed
            } else {
                1.0
            };
            let options = crate::cmd::stream::playout_options(
                template.fps(),
                ("--vmc-fps", args.vmc_fps),
                speed,
                VMC_START_DELAY,
            )?;
            let playout = crate::cmd::stream::start_playout(spec, template, options)?;
            eprintln!(
                "sending the motion to {spec} over VMC at {} fps",
                args.vmc_fps
            );
            Some(playout)
        }
        None => None,
    };
    let vmc = playout.as_ref();
    let stats = if window {
        // The chain on a thread of its own, the window on this one; closing the window stops the
        // chain, and the window stays open after the input ends.
        let (tx, rx) = std::sync::mpsc::channel();
        let template = pipeline.template().clone();
        std::thread::scope(|scope| {
            let chain = scope.spawn(|| live::run(&pipeline, input, record, Some(tx), vmc));
            // Ctrl-C closes the window too
            let shown = viewer::run_live(template, rx, [1280, 720], || {
                crate::interrupt::received().is_some()
            });
            let stats = chain.join().expect("the live chain panicked");
            shown?;
            stats
        })?
    } else if let Some(png) = &args.screenshot {
        let (tx, rx) = std::sync::mpsc::channel();
        let stats = live::run(&pipeline, input, record, Some(tx), vmc)?;
        let mut state = viewer::LiveState::new(pipeline.template().clone());
        for update in rx.try_iter() {
            state.apply(update);
        }
        let (image, _) = viewer::render(state.viewer()?, [1280, 720])?;
        output::write_bytes_atomic(png, overwrite, &viewer::encode_png(&image)?)?;
        eprintln!("wrote {}", png.display());
        stats
    } else {
        live::run(&pipeline, input, record, None, vmc)?
    };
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
    if let (Some(playout), Some(spec)) = (playout, &args.vmc) {
        // the poses still queued play out (a Ctrl-C cuts them short)
        let sent = playout.finish()?;
        eprintln!("{}", crate::cmd::stream::report(spec, &sent));
    }
    if let Some(path) = &args.stats_json {
        live::write_stats(&stats, path, overwrite)?;
    }
    match crate::interrupt::received() {
        Some(signal) if stats.interrupted => Err(signal.into()),
        _ => Ok(()),
    }
}
