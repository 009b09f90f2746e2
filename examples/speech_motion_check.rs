//! Does the motion gesture like a person talking? For every recording, the measures of the issue
//! "The shipped model must gesture on real human speech" ([`eval::gesture`]) of the motion of the
//! built-in default model, of `gesturegen synth` and of each `--model`, then a summary per system
//! against the issue's acceptance criteria.
//!
//! ```text
//! cargo run --release --example speech_motion_check -- DIR|FILE.wav… [--model BUNDLE]… \
//!     [--no-default] [--no-synth] [--no-smooth] [--no-pause-hold] [--seed N] [--json OUT.json]
//! ```
//! A folder gives its `*.wav`, sorted. Speech and pauses come from `NAME.words.tsv` beside the WAV
//! (`word<TAB>start_s<TAB>end_s`, `<sil>` rows are silences), else from a GENEA transcript
//! `NAME.json`, else from the audio. Text models run only on recordings with a `NAME.json`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Parser;
use eval::gesture::{GestureStats, GestureSummary, gesture_stats, speech_mask, summarise};
use gesturegen::pipeline::{Options, Pipeline};

/// The issue's acceptance criteria.
const MIN_SPEED_RATIO: f64 = 2.0;
const MIN_ELBOW_SD_DEG: f64 = 12.0;
const MIN_WRIST_RANGE_CM: f64 = 20.0;
const MAX_BAND_SHARE: f64 = 0.25;
/// Gaps between words shorter than this stay speech.
const WORD_GAP_BRIDGE_S: f64 = 0.25;
/// Frame rate of the speech labels.
const LABEL_FPS: f64 = 20.0;

#[derive(Parser)]
#[command(about = "Motion-quality measures of generated gestures on a folder of speech recordings")]
struct Args {
    /// WAV files, or folders whose *.wav are taken (sorted).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// A model bundle to measure too (repeatable).
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// Leave out the built-in default model.
    #[arg(long)]
    no_default: bool,
    /// Leave out `synth`.
    #[arg(long)]
    no_synth: bool,
    /// The models' motion without the Savitzky–Golay (9, 3) smoothing (`generate --no-smooth`).
    #[arg(long)]
    no_smooth: bool,
    /// The models' motion without the pause hold of their bundles (`generate --no-pause-hold`).
    #[arg(long)]
    no_pause_hold: bool,
    /// Seed of `synth`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write every figure to this JSON file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// A recording with its speech labels at [`LABEL_FPS`].
struct Recording {
    name: String,
    wav: PathBuf,
    speech: Vec<bool>,
    /// Where the labels come from: "words", "transcript" or "audio".
    labels: &'static str,
}

/// What makes motion from speech.
enum System {
    Model {
        name: String,
        pipeline: Box<Pipeline>,
    },
    Synth {
        seed: u64,
    },
}

impl System {
    fn name(&self) -> String {
        match self {
            System::Model { name, .. } => name.clone(),
            System::Synth { seed } => format!("synth (seed {seed})"),
        }
    }

    fn motion(&self, wav: &Path) -> Result<bvh::Bvh> {
        match self {
            System::Model { name, pipeline } => {
                let transcript = wav.with_extension("json");
                let transcript = if pipeline.needs_transcript() {
                    if !transcript.is_file() {
                        bail!(
                            "{}: {name} reads a transcript and there is no {}; this check runs \
                             audio-only models, and text models only on recordings with a GENEA \
                             transcript",
                            wav.display(),
                            transcript.display()
                        );
                    }
                    Some(transcript.as_path())
                } else {
                    None
                };
                Ok(pipeline.generate(wav, transcript)?.bvh)
            }
            System::Synth { seed } => {
                let audio = audio::Wav::read_with(wav, audio::StereoMix::Average)?;
                let options = synth::SynthOptions {
                    seed: *seed,
                    fps: LABEL_FPS,
                };
                synth::synthesize(&audio, &bvh::features::trinity_template(), &options)
                    .with_context(|| format!("{}: synth", wav.display()))
            }
        }
    }
}

fn main() -> ExitCode {
    gesturegen::cli::report(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let recordings = wav_files(&args.inputs)?
        .into_iter()
        .map(|wav| recording(&wav))
        .collect::<Result<Vec<_>>>()?;
    let options = Options {
        smooth: !args.no_smooth,
        pause_hold: !args.no_pause_hold,
        ..Options::default()
    };
    let mut systems = Vec::new();
    if !args.no_default {
        let pipeline = Box::new(Pipeline::load(None, None, options)?);
        systems.push(System::Model {
            name: "default model".into(),
            pipeline,
        });
    }
    if !args.no_synth {
        systems.push(System::Synth { seed: args.seed });
    }
    for path in &args.models {
        let pipeline = Box::new(Pipeline::load(Some(path), None, options)?);
        systems.push(System::Model {
            name: path.display().to_string(),
            pipeline,
        });
    }
    if systems.is_empty() {
        bail!("nothing to measure: --no-default and --no-synth without a --model");
    }

    let width = recordings
        .iter()
        .map(|r| r.name.len())
        .max()
        .unwrap_or(0)
        .max(9);
    let mut results = Vec::new();
    for system in &systems {
        let name = system.name();
        eprintln!("measuring {name} on {} recordings…", recordings.len());
        let stats = recordings
            .iter()
            .map(|r| {
                let motion = system.motion(&r.wav)?;
                Ok(gesture_stats(
                    &motion,
                    &r.speech,
                    LABEL_FPS,
                    &r.wav.display().to_string(),
                )?)
            })
            .collect::<Result<Vec<GestureStats>>>()?;
        let summary = summarise(&stats).context("no recording")?;
        print_system(&name, &recordings, &stats, &summary, width);
        results.push((name, stats, summary));
    }
    print_summary(&results);

    if let Some(path) = &args.json {
        let json = report(&recordings, &results);
        std::fs::write(path, serde_json::to_string_pretty(&json)? + "\n")
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    Ok(())
}

/// Everything measured, as JSON (NaN and infinite figures become `null`).
fn report(
    recordings: &[Recording],
    results: &[(String, Vec<GestureStats>, GestureSummary)],
) -> serde_json::Value {
    let systems: Vec<serde_json::Value> = results
        .iter()
        .map(|(name, stats, summary)| {
            let clips: Vec<serde_json::Value> = recordings
                .iter()
                .zip(stats)
                .map(|(r, s)| {
                    serde_json::json!({ "name": r.name, "wav": r.wav, "labels": r.labels, "stats": s })
                })
                .collect();
            let pass: serde_json::Map<String, serde_json::Value> = verdicts(summary)
                .iter()
                .map(|(k, ok)| (k.to_string(), (*ok).into()))
                .collect();
            serde_json::json!({ "name": name, "recordings": clips, "summary": summary, "pass": pass })
        })
        .collect();
    serde_json::json!({
        "criteria": {
            "min_speed_ratio": MIN_SPEED_RATIO,
            "min_elbow_sd_deg": MIN_ELBOW_SD_DEG,
            "min_wrist_range_cm": MIN_WRIST_RANGE_CM,
            "max_pooled_band_share": MAX_BAND_SHARE,
        },
        "systems": systems,
    })
}

/// The WAV files of the inputs: files as given, folders' `*.wav` sorted.
fn wav_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("{}: cannot list", input.display()))?
                .map(|e| e.map(|e| e.path()))
                .collect::<std::io::Result<_>>()
                .with_context(|| format!("{}: cannot list", input.display()))?;
            found.retain(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("wav")));
            found.sort();
            if found.is_empty() {
                bail!("{}: no .wav file in this folder", input.display());
            }
            out.extend(found);
        } else {
            out.push(input.clone());
        }
    }
    Ok(out)
}

/// A recording and its speech labels: from `NAME.words.tsv`, else `NAME.json`, else the audio.
fn recording(wav_path: &Path) -> Result<Recording> {
    let wav = audio::Wav::read_with(wav_path, audio::StereoMix::Average)?;
    let frames = (wav.duration_seconds() * LABEL_FPS).ceil() as usize;
    let words_tsv = wav_path.with_extension("words.tsv");
    let transcript = wav_path.with_extension("json");
    let (speech, labels) = if words_tsv.is_file() {
        let words = read_words_tsv(&words_tsv)?;
        (
            speech_mask(&words, frames, LABEL_FPS, WORD_GAP_BRIDGE_S),
            "words",
        )
    } else if transcript.is_file() {
        let words: Vec<(f64, f64)> = text::Transcript::from_path(&transcript)?
            .words
            .iter()
            .map(|w| (w.start, w.end))
            .collect();
        (
            speech_mask(&words, frames, LABEL_FPS, WORD_GAP_BRIDGE_S),
            "transcript",
        )
    } else {
        (speech_from_audio(&wav, frames, wav_path)?, "audio")
    };
    let name = wav_path.file_stem().map_or_else(
        || wav_path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    );
    Ok(Recording {
        name,
        wav: wav_path.to_path_buf(),
        speech,
        labels,
    })
}

/// Speech labels of a recording without word timings: the audio crate's speech activity.
fn speech_from_audio(wav: &audio::Wav, frames: usize, path: &Path) -> Result<Vec<bool>> {
    let analysis = audio::SpeechAnalysis::analyse(&wav.samples, wav.sample_rate)
        .with_context(|| path.display().to_string())?;
    Ok(analysis.speech_at(LABEL_FPS, frames))
}

/// The time spans of the words (not `<sil>`) of a `word<TAB>start_s<TAB>end_s` file.
fn read_words_tsv(path: &Path) -> Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let mut words = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split('\t').collect();
        let span = match fields[..] {
            [word, start, end] => start
                .trim()
                .parse::<f64>()
                .ok()
                .zip(end.trim().parse::<f64>().ok())
                .map(|span| (word, span)),
            _ => None,
        };
        let Some((word, span)) = span else {
            bail!(
                "{}:{}: expected word<TAB>start_s<TAB>end_s, found {line:?}",
                path.display(),
                i + 1
            );
        };
        if word != "<sil>" {
            words.push(span);
        }
    }
    Ok(words)
}

/// One system's table: a row per recording and the summary row.
fn print_system(
    name: &str,
    recordings: &[Recording],
    stats: &[GestureStats],
    summary: &GestureSummary,
    width: usize,
) {
    println!("\n{name}");
    println!(
        "{:<width$} {:>7} {:>7} {:>7} {:>7} {:>6} {:>7} {:>7} {:>6} {:>6}  labels",
        "recording",
        "s",
        "speech%",
        "speech",
        "pause",
        "ratio",
        "elbowSD",
        "rangecm",
        "domHz",
        "band%"
    );
    // seconds, speech %, speech and pause speed (cm/s), ratio, elbow SD (°), range (cm), Hz, band %
    let row = |label: &str, v: [f64; 9], tail: &str| {
        println!(
            "{label:<width$} {:>7.1} {:>7.0} {:>7.2} {:>7.2} {:>6.2} {:>7.1} {:>7.1} {:>6.2} {:>6.0}  {tail}",
            v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]
        );
    };
    for (r, s) in recordings.iter().zip(stats) {
        let v = [
            s.seconds,
            100.0 * s.speech_seconds / s.seconds,
            s.speech_speed,
            s.pause_speed,
            s.speed_ratio,
            s.elbow_sd_deg,
            s.wrist_range_cm,
            s.dominant_hz,
            100.0 * s.max_band_share,
        ];
        row(&r.name, v, r.labels);
    }
    let s = summary;
    let v = [
        s.seconds,
        100.0 * s.speech_seconds / s.seconds,
        s.speech_speed,
        s.pause_speed,
        s.speed_ratio,
        s.elbow_sd_deg,
        s.wrist_range_cm,
        s.dominant_hz,
        100.0 * s.max_band_share,
    ];
    let pooled = format!(
        "pooled: {:.2} Hz, band {:.0}%",
        s.pooled_dominant_hz,
        100.0 * s.pooled_max_band_share
    );
    row(&format!("all ({})", s.clips), v, &pooled);
}

/// Whether a summary meets each of the issue's criteria.
fn verdicts(s: &GestureSummary) -> [(&'static str, bool); 4] {
    [
        ("speed_ratio", s.speed_ratio >= MIN_SPEED_RATIO),
        ("elbow_sd", s.elbow_sd_deg >= MIN_ELBOW_SD_DEG),
        ("wrist_range", s.wrist_range_cm >= MIN_WRIST_RANGE_CM),
        (
            "pooled_band_share",
            s.pooled_max_band_share <= MAX_BAND_SHARE,
        ),
    ]
}

/// The summary table: a row per system against the criteria.
fn print_summary(results: &[(String, Vec<GestureStats>, GestureSummary)]) {
    let width = results.iter().map(|r| r.0.len()).max().unwrap_or(0).max(6);
    let mark = |ok: bool| if ok { "PASS" } else { "FAIL" };
    println!(
        "\nsummary (criteria: ratio ≥ {MIN_SPEED_RATIO}, elbow SD ≥ {MIN_ELBOW_SD_DEG}°, range ≥ \
         {MIN_WRIST_RANGE_CM} cm, pooled band ≤ {:.0} %)",
        100.0 * MAX_BAND_SHARE
    );
    println!(
        "{:<width$} {:>6} {:>11} {:>13} {:>13} {:>12} {:>16}  verdict",
        "system", "s", "ratio", "elbow SD °", "range cm", "dom Hz", "band % (pooled)"
    );
    for (name, _, s) in results {
        let v = verdicts(s);
        println!(
            "{name:<width$} {:>6.1} {:>6.2} {} {:>8.1} {} {:>8.1} {} {:>5.2}/{:<5.2} {:>5.0}/{:>3.0} {}  {}",
            s.seconds,
            s.speed_ratio,
            mark(v[0].1),
            s.elbow_sd_deg,
            mark(v[1].1),
            s.wrist_range_cm,
            mark(v[2].1),
            s.dominant_hz,
            s.pooled_dominant_hz,
            100.0 * s.max_band_share,
            100.0 * s.pooled_max_band_share,
            mark(v[3].1),
            mark(v.iter().all(|(_, ok)| *ok)),
        );
    }
}
