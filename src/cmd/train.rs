//! `gesturegen train DATASET_DIR -o RUN_DIR`: train a FineMotion generator on a GENEA-layout
//! dataset as the original does (spec §7); the run itself is the `train` crate's. This command
//! parses the flags into the run's settings, prints its progress, and stops it at the next
//! training step on SIGINT / SIGTERM.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::{Args, ValueEnum};
use model::ModelKind;
use model::dataset::PrevPose;
use model::train::TrainConfig;
use train::{Event, Run, RunSettings};

use crate::cli::UsageError;

/// The models `train` can train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrainModel {
    /// ContextSeq2Seq (spec §6.2): audio context + per-frame words; needs Transcripts/*.json and
    /// --embedding.
    Context,
    /// Audio-only Seq2Seq on the centre-frame MFCCs (spec §6.4).
    Seq2seq,
    /// Audio-only Seq2Seq with the context encoder (`--with_context`), the best audio-only model.
    #[value(name = "seq2seq-context")]
    Seq2seqContext,
    /// WordsSeq2Seq (spec §6.3): 2-layer MFCC encoder + the chunk's words within ±2 s with a
    /// second attention; needs Transcripts/*.json and --embedding.
    Words,
    /// WordsSeq2Seq with the context GRU (`--with_context`, the authors' recipe).
    #[value(name = "words-context")]
    WordsContext,
}

impl TrainModel {
    fn kind(self) -> ModelKind {
        match self {
            TrainModel::Context => ModelKind::Context,
            TrainModel::Seq2seq => ModelKind::Seq2Seq,
            TrainModel::Seq2seqContext => ModelKind::Seq2SeqContext,
            TrainModel::Words => ModelKind::Words,
            TrainModel::WordsContext => ModelKind::WordsContext,
        }
    }
}

/// Previous poses of the windows that start before frame 10.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PrevPoseArg {
    /// The original's AVERAGE_POSE (raw exp-map values fed to a normalised model, spec §7.1).
    Average,
    /// The normalised training mean (zeros): the corrected choice.
    #[value(name = "normalised-mean")]
    NormalisedMean,
}

/// `--cepstral-normalisation`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CepstralArg {
    /// Raw MFCCs, as the original.
    None,
    /// Mean 0 and standard deviation 1 per coefficient over each recording.
    #[value(name = "per-recording")]
    PerRecording,
}

impl From<CepstralArg> for audio::CepstralNormalisation {
    fn from(c: CepstralArg) -> Self {
        match c {
            CepstralArg::None => audio::CepstralNormalisation::None,
            CepstralArg::PerRecording => audio::CepstralNormalisation::PerRecording,
        }
    }
}

/// Arguments of `gesturegen train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder in the GENEA 2020 layout: Audio/*.wav and Motion/*.bvh matched by file name.
    #[arg(value_name = "DATASET_DIR")]
    pub dataset: PathBuf,
    /// Run folder: last/best model bundles, log.csv, the training state (created if needed).
    #[arg(short, long, value_name = "RUN_DIR")]
    pub output: PathBuf,
    /// Which generator to train.
    #[arg(long, value_enum, default_value = "seq2seq-context")]
    pub model: TrainModel,
    /// GloVe text file (glove.6B.100d.txt) for the text models (context, words, words-context):
    /// its vocabulary and the initial, trainable embedding table.
    #[arg(long, value_name = "glove.txt")]
    pub embedding: Option<PathBuf>,
    /// Train against the conv discriminator of the seq2seq_gan branch (spec §6.5, §7.3), WEIGHT on
    /// the generator's adversarial loss (the original used 0.01); both Adams then use betas
    /// (0.5, 0.9). For the audio-only models (seq2seq, seq2seq-context).
    #[arg(long, value_name = "WEIGHT")]
    pub adversarial: Option<f64>,
    /// Validation recordings (stems or file names); default: the first recording, as the original.
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub val: Vec<String>,
    /// Poses the decoder generates per chunk, from the 10 previous ones (the original's 20, 1 s).
    /// Fewer give a lower live latency (`gesturegen live`): the audio-only model reads only the
    /// chunk's own frames, so a chunk of N frames waits for N/20 s of audio. Use --stride N (or
    /// less) with it, so that the windows cover the recordings.
    #[arg(long, default_value_t = 20, value_name = "N", value_parser = clap::value_parser!(u64).range(2..=200))]
    pub chunk: u64,
    /// Frames between the starts of two training windows.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
    pub stride: u64,
    /// Windows per batch.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..))]
    pub batch_size: u64,
    /// Weight of the velocity term of the loss.
    #[arg(long, default_value_t = model::loss::DEFAULT_ALPHA)]
    pub alpha: f64,
    /// Weight of the time-L2 reward of the loss.
    #[arg(long, default_value_t = model::loss::DEFAULT_BETA)]
    pub beta: f64,
    /// Weight of a loss term the original does not have: the L1 distance between the output's
    /// and the target's frame-to-frame velocities (moving where the target holds still costs as
    /// much as holding still where it moves). 0 keeps the original's loss.
    #[arg(long, default_value_t = 0.0, value_name = "WEIGHT")]
    pub velocity_match: f64,
    /// Start from the weights of this bundle (a model of the same --model, e.g. a previous run's
    /// last.safetensors, to fine-tune it with other settings) instead of a random
    /// initialisation; its motion normalisation is kept, and its feature recipe must match.
    #[arg(long, value_name = "BUNDLE")]
    pub init: Option<PathBuf>,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Stop after this many epochs in total (the authors ran 100).
    #[arg(long, default_value_t = 100)]
    pub max_epochs: u64,
    /// Do not start an epoch that would end after this much time (e.g. 90s, 30m, 2h, 1h30m).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    pub time_limit: Option<Duration>,
    /// Seed of the initialisation, the dropout masks and the batch order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Continue the run in RUN_DIR with its saved settings (only --max-epochs and --time-limit
    /// are taken from this command line).
    #[arg(long)]
    pub resume: bool,
    /// Previous poses of the windows before frame 10.
    #[arg(long, value_enum, default_value = "average")]
    pub prev_pose: PrevPoseArg,
    /// How the MFCC frames are normalised before the model reads them: per-recording cepstral
    /// mean and variance normalisation (the default: the features then move much less with gain,
    /// microphone and room), or none, as the original. Recorded in the bundles.
    #[arg(long, value_enum, default_value = "per-recording")]
    pub cepstral_normalisation: CepstralArg,
    /// Folder for the prepared data (default: RUN_DIR/prepared); share it between runs.
    #[arg(long, value_name = "DIR")]
    pub prepared: Option<PathBuf>,
    /// Compute threads: candle's matrix products and the fused training operations (default:
    /// RAYON_NUM_THREADS or CANDLE_NUM_THREADS if set, else every core; docs/training.md#speed has
    /// the figures). Batches are assembled on their own thread either way. Results do not depend
    /// on it.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub threads: Option<u64>,
}

/// Make candle's products and rayon use `threads` compute threads (candle reads RAYON_NUM_THREADS
/// whenever it runs a product, rayon when it builds its pool); by default every core. Candle's
/// element-wise operations (its own pool, CANDLE_NUM_THREADS) run on the calling thread unless
/// CANDLE_NUM_THREADS is set: they are a few per cent of a step, and the workers of that pool
/// spin between them, taking the cores from the fused operations (docs/training.md#speed).
fn set_compute_threads(threads: Option<u64>) {
    let from_env = std::env::var("RAYON_NUM_THREADS")
        .or_else(|_| std::env::var("CANDLE_NUM_THREADS"))
        .ok();
    let default = || {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .to_string()
    };
    let n = threads.map_or_else(|| from_env.unwrap_or_else(default), |n| n.to_string());
    // SAFETY: called before this command starts any other thread (only state.json has been read).
    unsafe {
        std::env::set_var("RAYON_NUM_THREADS", &n);
        if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
            std::env::set_var("CANDLE_NUM_THREADS", "1");
        }
    }
}

/// `30m`, `90s`, `2h`, `1h30m`, or plain seconds.
fn parse_duration(text: &str) -> std::result::Result<Duration, String> {
    let bad = || format!("`{text}` is not a duration like 90s, 30m, 2h or 1h30m");
    if let Ok(secs) = text.parse::<f64>() {
        return (secs >= 0.0 && secs.is_finite())
            .then(|| Duration::from_secs_f64(secs))
            .ok_or_else(bad);
    }
    let mut total = 0.0;
    let mut number = String::new();
    for c in text.chars() {
        if c.is_ascii_digit() || c == '.' {
            number.push(c);
            continue;
        }
        let unit = match c {
            'h' => 3600.0,
            'm' => 60.0,
            's' => 1.0,
            _ => return Err(bad()),
        };
        let n: f64 = number.parse().map_err(|_| bad())?;
        total += n * unit;
        number.clear();
    }
    if !number.is_empty() || text.is_empty() {
        return Err(bad());
    }
    Ok(Duration::from_secs_f64(total))
}

/// The settings of a new run from the command line.
fn settings_from_args(a: &TrainArgs) -> RunSettings {
    RunSettings {
        model: a.model.kind(),
        embedding: a.embedding.clone(),
        val: a.val.clone(),
        chunk: a.chunk as usize,
        stride: a.stride as usize,
        batch_size: a.batch_size as usize,
        config: TrainConfig {
            alpha: a.alpha,
            beta: a.beta,
            velocity_match: a.velocity_match,
            lr: a.lr,
            adversarial: a.adversarial,
        },
        seed: a.seed,
        prev_pose: match a.prev_pose {
            PrevPoseArg::Average => PrevPose::Average,
            PrevPoseArg::NormalisedMean => PrevPose::NormalisedMean,
        },
        cepstral: a.cepstral_normalisation.into(),
        init: a.init.clone(),
    }
}

/// Run `gesturegen train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let run_dir = &args.output;
    let run = if args.resume {
        Run::resume(run_dir)
    } else {
        Run::new(run_dir, settings_from_args(&args))
    }
    .map_err(command_error)?;
    // before anything starts a thread (reading state.json does not)
    set_compute_threads(args.threads);
    model::train::keep_freed_memory();
    let options = train::Options {
        dataset: args.dataset.clone(),
        prepared: args.prepared.clone(),
        max_epochs: args.max_epochs,
        time_limit: args.time_limit,
    };
    let mut printer = Printer { bar: None };
    let progress = match run.train(&options, &mut printer, &|| {
        crate::interrupt::received().is_some()
    }) {
        Ok(progress) => progress,
        Err(train::Error::Stopped { epoch, kept }) => {
            eprintln!(
                "stopped during epoch {epoch}: {} keeps epoch {kept} (`--resume` continues from there)",
                run_dir.display()
            );
            // only a signal raises the stop flag, and it decides the exit code
            return Err(match crate::interrupt::received() {
                Some(signal) => signal.into(),
                None => train::Error::Stopped { epoch, kept }.into(),
            });
        }
        Err(e) => return Err(command_error(e)),
    };
    eprintln!(
        "{}: {} epochs, best epoch {} (val loss sum {:.4})",
        run_dir.display(),
        progress.epochs_done,
        progress
            .best_epoch
            .map_or("-".to_string(), |e| e.to_string()),
        progress.best_val_loss.unwrap_or(f64::NAN)
    );
    Ok(())
}

/// The run's usage errors exit with 2, the others with 1.
fn command_error(e: train::Error) -> anyhow::Error {
    match e {
        train::Error::Usage(message) => UsageError(message).into(),
        other => other.into(),
    }
}

/// Prints a run's progress to stderr: a progress bar for the batches on a terminal, otherwise a
/// line every 20 batches (logs, CI), and one line for each epoch and each stage.
struct Printer {
    bar: Option<indicatif::ProgressBar>,
}

impl train::Observer for Printer {
    fn event(&mut self, event: &Event<'_>) {
        match *event {
            Event::Warning(w) => eprintln!("warning: {}: {}", w.path.display(), w.message),
            Event::Prepared {
                recordings,
                frames,
                sample_rate,
                from_cache,
                folder,
                seconds,
            } => eprintln!(
                "{} {recordings} recordings ({:.1} min at 20 fps, {sample_rate} Hz) {}",
                if from_cache { "read" } else { "prepared" },
                frames as f64 / 20.0 / 60.0,
                if from_cache {
                    format!("from {}", folder.display())
                } else {
                    format!("in {seconds:.1} s into {}", folder.display())
                }
            ),
            Event::Resuming {
                run_dir,
                epochs_done,
                steps,
            } => eprintln!(
                "resuming {} after epoch {epochs_done} ({steps} steps)",
                run_dir.display()
            ),
            Event::Training {
                settings,
                train_windows,
                train_recordings,
                val_windows,
                val_names,
            } => eprintln!(
                "training {} on {train_windows} windows ({train_recordings} recordings), validating on {val_windows} windows ({}); batch {}, chunk {}, stride {}, prev-pose {}, cepstral normalisation {}",
                settings.model,
                val_names.join(", "),
                settings.batch_size,
                settings.chunk,
                settings.stride,
                settings.prev_pose_name(),
                settings.cepstral
            ),
            Event::MeanPoseLoss(loss) => eprintln!(
                "validation loss of the mean pose (an all-zero normalised prediction): {loss:.5}"
            ),
            Event::EpochStarted {
                epoch,
                max_epochs,
                batches,
            } => {
                self.bar = std::io::stderr().is_terminal().then(|| {
                    let bar = indicatif::ProgressBar::new(batches as u64);
                    bar.set_style(
                        indicatif::ProgressStyle::with_template(
                            "epoch {prefix} {bar:30} {pos}/{len} batches, loss {msg}, {per_sec} [{elapsed_precise}, ETA {eta}]",
                        )
                        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                    );
                    bar.set_prefix(format!("{epoch}/{max_epochs}"));
                    bar
                });
            }
            Event::Batch {
                epoch,
                done,
                batches,
                running_loss,
                steps_per_second,
            } => match &self.bar {
                Some(bar) => {
                    bar.inc(1);
                    bar.set_message(format!("{running_loss:.5}"));
                }
                None if done.is_multiple_of(20) => eprintln!(
                    "epoch {epoch}: {done}/{batches} batches, running loss {running_loss:.5}, {steps_per_second:.2} steps/s"
                ),
                None => {}
            },
            Event::Validating { .. } => {
                if let Some(bar) = self.bar.take() {
                    bar.finish_and_clear();
                }
            }
            Event::EpochFinished {
                epoch,
                losses,
                validation,
                seconds,
                best,
            } => eprintln!(
                "epoch {epoch}: train loss {:.5}{}, val loss {:.5} (sum {:.4}), val MAE {:.3}°, {seconds:.1} s{}",
                losses.loss,
                losses.adversarial.map_or(String::new(), |(g, d)| format!(
                    " (adversarial {g:.5}, discriminator {d:.5})"
                )),
                validation.loss_mean,
                validation.loss_sum,
                validation.mae_deg,
                if best { ", best" } else { "" }
            ),
            Event::TimeLimit { last_epoch, limit } => eprintln!(
                "stopping: another epoch ({:.0} s) would pass the time limit of {:.0} s",
                last_epoch.as_secs_f64(),
                limit.as_secs_f64()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_parse_with_units() {
        assert_eq!(parse_duration("90s").unwrap(), Duration::from_secs(90));
        assert_eq!(parse_duration("30m").unwrap(), Duration::from_secs(1800));
        assert_eq!(parse_duration("1h30m").unwrap(), Duration::from_secs(5400));
        assert_eq!(parse_duration("12").unwrap(), Duration::from_secs(12));
        assert!(
            parse_duration("10x")
                .unwrap_err()
                .contains("not a duration")
        );
        assert!(parse_duration("m").is_err());
    }
}
