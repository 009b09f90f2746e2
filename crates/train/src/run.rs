//! A training run in its run folder: a new one or one resumed from its state, trained epoch by
//! epoch, with every step of it reported to an [`Observer`].

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use model::dataset::{BatchShape, Recording, Window, windows};
use model::train::{ADVERSARIAL_KINDS, Trainer};
use model::{ModelBundle, ModelKind};

use crate::bundle::{BundleSource, initial_bundle, make_bundle};
use crate::data::{self, FileWarning, PreparedSet};
use crate::epoch::{EpochContext, EpochLosses, Validation};
use crate::log::{LogRow, RunLog};
use crate::settings::RunSettings;
use crate::state::{self, Progress, RunState, STATE_JSON};
use crate::{Error, Result};
use output::{Overwrite, write_bytes_atomic};

/// The bundle of the newest epoch.
pub const LAST: &str = "last.safetensors";
/// The bundle of the epoch with the lowest validation loss.
pub const BEST: &str = "best.safetensors";

/// Where [`Run::train`] reads its data and when it stops.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// The dataset folder in the GENEA layout (`Audio/*.wav`, `Motion/*.bvh`).
    pub dataset: PathBuf,
    /// The prepared-data folder (`None`: `RUN_DIR/prepared`).
    pub prepared: Option<PathBuf>,
    /// Stop after this many epochs in total.
    pub max_epochs: u64,
    /// Do not start an epoch that would end after this much time from the start of the call.
    pub time_limit: Option<Duration>,
}

/// What a run reports while it works, in this order.
#[derive(Debug)]
pub enum Event<'a> {
    /// A BVH reader accepted something anyway (extra motion lines…).
    Warning(&'a FileWarning),
    /// The recordings were prepared (or read back from the prepared folder).
    Prepared {
        /// Recordings in the dataset.
        recordings: usize,
        /// Their frames at 20 fps.
        frames: usize,
        /// Their common sample rate.
        sample_rate: u32,
        /// Whether they were read back from `folder` rather than computed.
        from_cache: bool,
        /// The prepared-data folder.
        folder: &'a Path,
        /// Seconds the preparation took.
        seconds: f64,
    },
    /// A saved run continues after `epochs_done` epochs and `steps` optimiser steps.
    Resuming {
        /// The run folder.
        run_dir: &'a Path,
        /// Epochs it had done.
        epochs_done: u64,
        /// Steps it had taken.
        steps: u64,
    },
    /// Training starts.
    Training {
        /// The run's settings.
        settings: &'a RunSettings,
        /// Training windows (one epoch's samples).
        train_windows: usize,
        /// Training recordings.
        train_recordings: usize,
        /// Validation windows.
        val_windows: usize,
        /// The validation recordings' names.
        val_names: &'a [String],
    },
    /// The validation loss of always predicting the mean pose: the baseline to beat.
    MeanPoseLoss(f64),
    /// An epoch's pass over the training windows starts.
    EpochStarted {
        /// The epoch (from 1).
        epoch: u64,
        /// The epoch the run stops after.
        max_epochs: u64,
        /// Batches in the epoch.
        batches: usize,
    },
    /// A training step is done.
    Batch {
        /// The epoch.
        epoch: u64,
        /// Batches done in this epoch.
        done: usize,
        /// Batches in the epoch.
        batches: usize,
        /// Mean loss of the epoch's batches so far.
        running_loss: f64,
        /// Steps per second since the epoch started.
        steps_per_second: f64,
    },
    /// The epoch's training pass is over; the validation runs.
    Validating {
        /// The epoch.
        epoch: u64,
    },
    /// The epoch is done and saved: the bundles, the log row and the training state.
    EpochFinished {
        /// The epoch.
        epoch: u64,
        /// Its mean training losses.
        losses: EpochLosses,
        /// Its validation.
        validation: Validation,
        /// Seconds it took (training and validation).
        seconds: f64,
        /// Whether its validation loss is the best so far (then `best.safetensors` is this epoch).
        best: bool,
    },
    /// The run stops early: another epoch as long as the last would pass the time limit.
    TimeLimit {
        /// The last epoch's time.
        last_epoch: Duration,
        /// The limit.
        limit: Duration,
    },
}

/// Receives a run's [`Event`]s (any `FnMut(&Event)` is one).
pub trait Observer {
    /// Called for each event as it happens.
    fn event(&mut self, event: &Event<'_>);
}

impl<F: FnMut(&Event<'_>)> Observer for F {
    fn event(&mut self, event: &Event<'_>) {
        self(event)
    }
}

/// A training run in a run folder.
#[derive(Debug, Clone)]
pub struct Run {
    dir: PathBuf,
    settings: RunSettings,
    /// The saved state of a resumed run.
    resumed: Option<RunState>,
}

impl Run {
    /// A new run in `dir` (created when training starts), refused if `dir` already holds one.
    pub fn new(dir: impl Into<PathBuf>, settings: RunSettings) -> Result<Self> {
        let dir = dir.into();
        if dir.join(STATE_JSON).exists() {
            return Err(Error::Usage(format!(
                "{}: already holds a training run; pass --resume to continue it or choose another RUN_DIR",
                dir.display()
            )));
        }
        Ok(Self {
            dir,
            settings,
            resumed: None,
        })
    }

    /// The run saved in `dir`, to continue with its saved settings (reads only `state.json`).
    pub fn resume(dir: impl Into<PathBuf>) -> Result<Self> {
        let dir = dir.into();
        let state = RunState::read(&dir)?;
        Ok(Self {
            dir,
            settings: state.settings.clone(),
            resumed: Some(state),
        })
    }

    /// The run's settings (a resumed run's saved ones).
    pub fn settings(&self) -> &RunSettings {
        &self.settings
    }

    /// Train epoch after epoch until `options.max_epochs` or the time limit; after each epoch
    /// the run folder holds `last.safetensors`, `best.safetensors`, a row of `log.csv` and the
    /// training state. `stop` is polled between training steps: once it returns true the
    /// unfinished epoch is dropped and [`Error::Stopped`] returned. Returns where the run stands.
    pub fn train(
        self,
        options: &Options,
        observer: &mut dyn Observer,
        stop: &dyn Fn() -> bool,
    ) -> Result<Progress> {
        let Run {
            dir: run_dir,
            settings,
            resumed,
        } = self;
        let run_dir = run_dir.as_path();
        check_adversarial(&settings)?;
        let glove = read_glove(&settings)?;
        std::fs::create_dir_all(run_dir).map_err(|e| {
            Error::file(
                format!("{}: cannot create the run folder", run_dir.display()),
                e,
            )
        })?;
        let data = TrainingData::load(&settings, options, run_dir, glove.as_ref(), observer)?;

        let table = glove
            .as_ref()
            .and_then(|g| g.embedding_init(vocab_kind(settings.model)));
        let mut trainer = Trainer::with_chunk(
            settings.model,
            settings.seed,
            settings.config,
            table.as_deref(),
            settings.chunk,
        )?;
        drop(table);
        let (mut progress, log) = match &resumed {
            Some(state) => {
                let tensors = state.read_tensors(run_dir)?;
                let path = run_dir.join(&state.tensors);
                trainer
                    .restore(&tensors, state.rng_state, state.steps)
                    .map_err(|e| Error::file(path.display().to_string(), e))?;
                let log = RunLog::resume(run_dir, state.progress.epochs_done)?;
                observer.event(&Event::Resuming {
                    run_dir,
                    epochs_done: state.progress.epochs_done,
                    steps: state.steps,
                });
                (state.progress.clone(), log)
            }
            None => {
                if let Some(bundle) = &data.init {
                    trainer.start_from(&bundle.weights)?;
                }
                let log = RunLog::create(run_dir, settings.config.adversarial.is_some())?;
                (Progress::default(), log)
            }
        };
        observer.event(&Event::Training {
            settings: &settings,
            train_windows: data.train_windows.len(),
            train_recordings: data.train_recs.len(),
            val_windows: data.val_windows.len(),
            val_names: &names(&data.val_recs),
        });

        let context = EpochContext {
            settings: &settings,
            shape: data.shape,
            train_recs: &data.train_recs,
            train_windows: &data.train_windows,
            val_recs: &data.val_recs,
            val_windows: &data.val_windows,
            norm: &data.norm,
            template: &data.set.template,
        };
        observer.event(&Event::MeanPoseLoss(context.mean_pose_loss()?));
        let bundle_source = BundleSource {
            dataset: &options.dataset,
            set: &data.set,
            train_idx: &data.train_idx,
            val_idx: &data.val_idx,
            norm: &data.norm,
            vocabulary: glove.as_ref().map(|g| g.tokens.as_slice()),
        };
        let started = Instant::now();
        let mut last_epoch: Option<Duration> = None;
        while progress.epochs_done < options.max_epochs {
            if let (Some(limit), Some(last)) = (options.time_limit, last_epoch)
                && started.elapsed() + last > limit
            {
                observer.event(&Event::TimeLimit {
                    last_epoch: last,
                    limit,
                });
                break;
            }
            let epoch = progress.epochs_done + 1;
            let t = Instant::now();
            let losses =
                context.train_epoch(&mut trainer, epoch, options.max_epochs, observer, stop)?;
            observer.event(&Event::Validating { epoch });
            let validation = context.validate(&trainer)?;
            let seconds = t.elapsed().as_secs_f64();
            last_epoch = Some(t.elapsed());
            progress.epochs_done = epoch;
            progress.train_seconds += seconds;
            let best = progress
                .best_val_loss
                .is_none_or(|b| validation.loss_sum < b);
            if best {
                progress.best_val_loss = Some(validation.loss_sum);
                progress.best_epoch = Some(epoch);
            }
            let bytes = make_bundle(&trainer, &settings, &progress, &bundle_source)?.to_bytes()?;
            write_bytes_atomic(&run_dir.join(LAST), Overwrite::Allow, &bytes)?;
            if best {
                write_bytes_atomic(&run_dir.join(BEST), Overwrite::Allow, &bytes)?;
            }
            // The log row first, then the state: a run killed between the two resumes from the
            // previous epoch, and the resume drops the row of the epoch it repeats.
            log.append(&LogRow {
                epoch,
                train_loss: losses.loss,
                val_loss: validation.loss_mean,
                val_loss_sum: validation.loss_sum,
                val_mae_deg: validation.mae_deg,
                epoch_seconds: seconds,
                steps: trainer.steps(),
                adversarial: losses.adversarial,
            })?;
            state::save(run_dir, &trainer, &settings, &progress)?;
            observer.event(&Event::EpochFinished {
                epoch,
                losses,
                validation,
                seconds,
                best,
            });
        }
        Ok(progress)
    }
}

/// What a run trains and validates on, prepared from the dataset.
struct TrainingData {
    set: PreparedSet,
    train_idx: Vec<usize>,
    val_idx: Vec<usize>,
    /// The `--init` bundle.
    init: Option<ModelBundle>,
    norm: bvh::Normalisation,
    train_recs: Vec<Recording>,
    val_recs: Vec<Recording>,
    shape: BatchShape,
    train_windows: Vec<Window>,
    val_windows: Vec<Window>,
}

impl TrainingData {
    /// Prepare the dataset (or read it back from the prepared folder), split it, fit the
    /// normalisation (or take the `--init` bundle's) and cut the windows.
    fn load(
        settings: &RunSettings,
        options: &Options,
        run_dir: &Path,
        glove: Option<&text::Glove>,
        observer: &mut dyn Observer,
    ) -> Result<Self> {
        let dataset = options.dataset.as_path();
        let sources = data::find_sources(dataset)?;
        let prepared_dir = options
            .prepared
            .clone()
            .unwrap_or_else(|| run_dir.join("prepared"));
        let t = Instant::now();
        let set = data::prepare(&sources, &prepared_dir)?;
        for warning in &set.warnings {
            observer.event(&Event::Warning(warning));
        }
        observer.event(&Event::Prepared {
            recordings: set.recordings.len(),
            frames: set.recordings.iter().map(|r| r.frames).sum(),
            sample_rate: set.sample_rate,
            from_cache: set.from_cache,
            folder: &prepared_dir,
            seconds: t.elapsed().as_secs_f64(),
        });
        let (train_idx, val_idx) = data::split(&set, &settings.val)?;
        let init = settings
            .init
            .as_deref()
            .map(|path| initial_bundle(path, settings))
            .transpose()?;
        let norm = match &init {
            Some(bundle) => bundle.normalisation.clone(),
            None => data::fit_normalisation(&set, &train_idx)?,
        };
        let vocab =
            glove.map(|g| text::Vocab::from_words(vocab_kind(settings.model), g.tokens.clone()));
        let to_recs = |idx: &[usize]| -> Result<Vec<Recording>> {
            idx.iter()
                .map(|&i| {
                    let p = &set.recordings[i];
                    let rec = data::to_recording(p, &norm, settings.cepstral)?;
                    Ok(match &vocab {
                        Some(v) if v.kind() == text::VocabKind::Context => rec.with_words(
                            data::context_frame_words(dataset, &p.stem, v, p.frames)?,
                        )?,
                        Some(v) => rec.with_chunk_words(data::words_chunk_words(
                            dataset,
                            &p.stem,
                            settings.model.name(),
                            v,
                            p.frames,
                            settings.chunk,
                        )?)?,
                        None => rec,
                    })
                })
                .collect()
        };
        let train_recs = to_recs(&train_idx)?;
        let val_recs = to_recs(&val_idx)?;
        let shape = BatchShape {
            predicted_poses: settings.chunk,
            previous_poses: 10,
            context: settings.model.uses_context_windows(),
            prev_pose: settings.prev_pose,
            words: settings.model.uses_words(),
        };
        let train_windows = windows(&train_recs, shape.predicted_poses, settings.stride);
        let val_windows = windows(&val_recs, shape.predicted_poses, shape.predicted_poses);
        if train_windows.is_empty() {
            return Err(Error::Data(format!(
                "no training window: every training recording ({}) is shorter than {} frames (the chunk)",
                names(&train_recs).join(", "),
                settings.chunk
            )));
        }
        if val_windows.is_empty() {
            return Err(Error::Data(format!(
                "no validation window: the validation recording(s) ({}) are shorter than {} frames (the chunk)",
                names(&val_recs).join(", "),
                settings.chunk
            )));
        }
        Ok(Self {
            set,
            train_idx,
            val_idx,
            init,
            norm,
            train_recs,
            val_recs,
            shape,
            train_windows,
            val_windows,
        })
    }
}

/// The recordings' names.
fn names(recs: &[Recording]) -> Vec<String> {
    recs.iter().map(|r| r.name.clone()).collect()
}

/// The vocabulary a text model reads its words in.
fn vocab_kind(model: ModelKind) -> text::VocabKind {
    match model {
        ModelKind::Context => text::VocabKind::Context,
        _ => text::VocabKind::Words,
    }
}

/// The GloVe file of a text model (its vocabulary and initial embedding table); none for the
/// audio-only models, which take no `--embedding`.
fn read_glove(settings: &RunSettings) -> Result<Option<text::Glove>> {
    match (settings.model.uses_words(), &settings.embedding) {
        (true, Some(path)) => Ok(Some(text::read_glove(path, true)?)),
        (true, None) => Err(Error::Usage(format!(
            "--model {} reads the words: pass the GloVe file with --embedding glove.txt",
            settings.model
        ))),
        (false, Some(_)) => Err(Error::Usage(format!(
            "--model {} is audio-only and takes no --embedding",
            settings.model
        ))),
        (false, None) => Ok(None),
    }
}

/// `--adversarial` trains the audio-only generators, with a finite weight ≥ 0.
fn check_adversarial(settings: &RunSettings) -> Result<()> {
    let Some(weight) = settings.config.adversarial else {
        return Ok(());
    };
    if !ADVERSARIAL_KINDS.contains(&settings.model) {
        return Err(Error::Usage(format!(
            "--adversarial trains the audio-only generators (--model seq2seq or seq2seq-context), as the original's seq2seq_gan branch; --model {} is not supported",
            settings.model
        )));
    }
    if !(weight.is_finite() && weight >= 0.0) {
        return Err(Error::Usage(format!(
            "--adversarial {weight}: the weight must be a finite number ≥ 0 (the original used 0.01)"
        )));
    }
    Ok(())
}
