//! The training run of `gesturegen train`: a FineMotion generator trained on a GENEA-layout
//! dataset as the original does (spec §7) — windows of 20 frames with 10 previous poses, shuffled
//! batches, `custom_loss`, Adam, optionally against the conv discriminator (spec §7.3) — with,
//! after every epoch, the validation loss and joint-angle error, `last` and `best` model bundles,
//! a row of `log.csv` and a training state from which [`Run::resume`] continues bit for bit.
//!
//! [`data`] prepares the recordings (MFCCs and motion features, cached in a prepared-data
//! folder); [`Run`] holds the epoch loop and reports its progress as [`Event`]s to an
//! [`Observer`]; the caller decides what to print and when to stop.
//!
//! Two process-wide settings are the caller's, as they are `gesturegen train`'s: the compute
//! threads (`RAYON_NUM_THREADS`, read by rayon and candle when they first start), and
//! [`model::train::keep_freed_memory`], called before any other thread starts, without which every
//! step page-faults its large buffers in afresh (docs/training.md#speed).
//!
//! ```no_run
//! use train::{Event, Options, Run, RunSettings};
//! # fn main() -> train::Result<()> {
//! let settings = RunSettings {
//!     model: model::ModelKind::Seq2Seq,
//!     embedding: None,
//!     val: vec![],
//!     chunk: 20,
//!     stride: 20,
//!     batch_size: 50,
//!     config: model::train::TrainConfig::default(),
//!     seed: 0,
//!     prev_pose: model::dataset::PrevPose::Average,
//!     cepstral: audio::CepstralNormalisation::PerRecording,
//!     init: None,
//! };
//! let options = Options {
//!     dataset: "GENEA/train".into(),
//!     prepared: None,
//!     max_epochs: 10,
//!     time_limit: None,
//! };
//! let mut print = |event: &Event<'_>| {
//!     if let Event::EpochFinished { epoch, validation, .. } = event {
//!         println!("epoch {epoch}: val loss {:.5}", validation.loss_mean);
//!     }
//! };
//! let progress = Run::new("runs/s2s", settings)?.train(&options, &mut print, &|| false)?;
//! println!("best epoch {:?}", progress.best_epoch);
//! # Ok(())
//! # }
//! ```

mod bundle;
pub mod data;
mod epoch;
mod error;
mod log;
mod run;
mod settings;
mod state;

pub use epoch::{EpochLosses, Validation};
pub use error::{Error, Result};
pub use log::LOG_CSV;
pub use run::{BEST, Event, LAST, Observer, Options, Run};
pub use settings::RunSettings;
pub use state::{Progress, RunState, STATE_JSON, state_tensors_name};
