//! The error type of a training run: every message names the file, the folder or the setting
//! concerned and what is wrong with it.

/// Anything that stops a training run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Settings that do not go together (a text model without a GloVe file, `--adversarial` on a
    /// text model, an `--init` bundle of another model…) or a run folder that already holds a run:
    /// the command line's usage errors. Settings are named by the `train` command's flags.
    #[error("{0}")]
    Usage(String),
    /// The stop flag was raised during epoch `epoch`; the run folder keeps epoch `kept`.
    #[error("stopped during epoch {epoch}; the run keeps epoch {kept}")]
    Stopped {
        /// The epoch that was dropped unfinished.
        epoch: u64,
        /// The last epoch whose bundles and state are saved.
        kept: u64,
    },
    /// The dataset or the run folder does not make a training run: its layout, sample rates,
    /// recordings too short for a window, a validation choice, an incomplete training state.
    #[error("{0}")]
    Data(String),
    /// Reading, writing or decoding a file failed: `what` names the file and the operation.
    #[error("{what}")]
    File {
        /// The file and what was done with it (`run/state.json: not valid JSON`).
        what: String,
        /// Why it failed.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The training loss became NaN or infinite.
    #[error("epoch {epoch}: the training loss became {loss}")]
    Diverged {
        /// The epoch of the step.
        epoch: u64,
        /// The step's loss.
        loss: f32,
    },
    /// A model, weights or bundle error (it names the file or tensor).
    #[error(transparent)]
    Model(#[from] model::ModelError),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A BVH file or the motion features.
    #[error(transparent)]
    Bvh(#[from] bvh::Error),
    /// A WAV file or the audio features.
    #[error(transparent)]
    Audio(#[from] audio::AudioError),
    /// A transcript or the GloVe file.
    #[error(transparent)]
    Text(#[from] text::TextError),
    /// The joint-angle error of the validation.
    #[error(transparent)]
    Eval(#[from] eval::Error),
    /// A prepared `.npy` array.
    #[error(transparent)]
    Npy(#[from] npy::ReadError),
    /// Writing a file of the run folder or the prepared data (it names the file).
    #[error(transparent)]
    Output(#[from] output::Error),
}

impl Error {
    /// A [`Error::File`] error: `what` (naming the file) failed because of `source`.
    pub(crate) fn file(
        what: impl Into<String>,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        Error::File {
            what: what.into(),
            source: source.into(),
        }
    }
}

/// Result type of the training run.
pub type Result<T, E = Error> = std::result::Result<T, E>;
