//! Errors of the model crate: every message names the file and the tensor or field concerned.

use std::path::PathBuf;

/// One way in which a set of weights does not fit the model it is loaded into.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TensorProblem {
    /// The model needs this tensor and the file does not have it.
    Missing { name: String, expected: Vec<usize> },
    /// The file has this tensor but the model does not use it.
    Unexpected { name: String, found: Vec<usize> },
    /// The tensor exists with another shape than the model needs.
    Shape {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
}

impl std::fmt::Display for TensorProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TensorProblem::Missing { name, expected } => {
                write!(f, "missing tensor `{name}` (expected shape {expected:?})")
            }
            TensorProblem::Unexpected { name, found } => {
                write!(f, "unexpected tensor `{name}` (found shape {found:?})")
            }
            TensorProblem::Shape {
                name,
                expected,
                found,
            } => {
                write!(
                    f,
                    "tensor `{name}` has shape {found:?}, expected {expected:?}"
                )
            }
        }
    }
}

/// Everything that can go wrong while loading, saving or running a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The weights do not match the model (all problems are listed).
    #[error("{}: weights do not fit a {kind} model: {}", path.display(), join(problems))]
    Weights {
        path: PathBuf,
        kind: String,
        problems: Vec<TensorProblem>,
    },
    /// A checkpoint in torch's pre-1.6 (non-zip) serialisation, which candle cannot read.
    #[error(
        "{}: this is a legacy (torch < 1.6, non-zip) checkpoint, which cannot be read; re-save it with torch >= 1.6: \
         python -c \"import torch; torch.save(torch.load('{0}', map_location='cpu', weights_only=False), '{0}.zip.ckpt')\" \
         and convert the .zip.ckpt file",
        path.display()
    )]
    LegacyCheckpoint { path: PathBuf },
    /// The file is not in a format this crate reads, or its content is malformed.
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// The model kind could not be determined or is not known.
    #[error("{0}")]
    Kind(String),
    /// The input given to inference has the wrong size or content.
    #[error("invalid model input: {0}")]
    Input(String),
    /// An error inside candle (a tensor operation failed).
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
}

fn join(problems: &[TensorProblem]) -> String {
    problems
        .iter()
        .map(|p| p.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Result type of the model crate.
pub type Result<T> = std::result::Result<T, ModelError>;
