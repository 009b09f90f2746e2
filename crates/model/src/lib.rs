//! candle models in PyTorch layout (FineMotion seq2seq family), weights I/O, chunked inference,
//! training and losses.
//!
//! What "candle-based" means here: candle holds the weights (in the original state_dict layout),
//! trains them (autograd, Adam), and is the reference implementation of every forward pass. CPU
//! inference runs on this crate's own packed kernels ([`kernels`], [`fast_encoder`],
//! [`decoder_kernel`]), which are tested against the candle forwards; on another device (a
//! `cuda` build) the candle forwards run, with their inputs on the weights' device. The `cuda`
//! feature is neither built nor tested by CI (it needs the CUDA toolkit); the candle path it would
//! take is tested on the CPU device (`inference::tests`). Training on the CPU is candle's autograd
//! too, except the GRUs, the context highway and the decoder, which are fused operations with
//! hand-written backwards ([`gru_train`], [`linear_bn_train`], [`decoder_train`]) tested against
//! candle's gradients;
//! [`cpu::with_candle_autograd`] runs training on candle's operations alone.
//!
//! The building blocks ([`gru::Gru`], [`batch_norm::BatchNorm1d`], [`attention::Attention`],
//! [`decoder::Decoder`]) and the generators ([`context_seq2seq::ContextSeq2Seq`],
//! [`seq2seq::Seq2Seq`], [`words_seq2seq::WordsSeq2Seq`], [`discriminator::Discriminator`]) are
//! built from a `VarBuilder` whose names are the original state_dict names, so a checkpoint of the
//! original loads as it is:
//!
//! ```no_run
//! use model::{Generator, Hparams, ModelKind, Weights};
//! let weights = Weights::load("checkpoint.ckpt".as_ref())?;
//! let kind = ModelKind::infer(&weights)?;
//! let generator = Generator::from_weights(&Hparams::from_weights(kind, &weights), &weights, &candle_core::Device::Cpu)?;
//! # Ok::<(), model::ModelError>(())
//! ```
//!
//! Inference goes through a [`ModelBundle`] (see `gesturegen convert`) and
//! [`Generator::predict`], which chunks exactly as the original `predict.py` (spec §8):
//!
//! ```no_run
//! use model::{ChunkWords, ModelBundle, Tail};
//! let bundle = ModelBundle::load("bundle.safetensors".as_ref())?;
//! let generator = bundle.generator(&candle_core::Device::Cpu)?;
//! let windows: Vec<f32> = vec![0.0; 100 * 61 * 26]; // (N, 61, 26) context windows
//! let prediction = generator.predict(&windows, None, Tail::Predict)?; // (N, 45), normalised
//! let mut expmap: Vec<f64> = prediction.poses.iter().map(|&v| f64::from(v)).collect();
//! bundle.normalisation.denormalise(&mut expmap)?; // after smoothing, spec §9
//! # let _ = (expmap, ChunkWords::PerChunk(vec![]));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod attention;
pub mod batch_norm;
pub mod bundle;
pub mod context_encoder;
pub mod context_seq2seq;
pub mod cpu;
pub mod dataset;
pub mod decoder;
pub mod decoder_kernel;
pub mod decoder_train;
pub mod discriminator;
pub mod encoder;
pub mod error;
pub mod fast_encoder;
pub mod generator;
pub mod gru;
pub mod gru_train;
pub mod inference;
pub mod kernels;
pub mod linear_bn_train;
pub mod loss;
mod scratch;
pub mod seq2seq;
pub mod torch_zip;
pub mod trace;
pub mod train;
pub mod weights;
pub mod words_seq2seq;

#[cfg(test)]
mod test_support;

pub use bundle::read_mean_pose;
pub use bundle::{
    BundleInfo, ConvertOptions, FeatureRecipe, ModelBundle, PauseHoldRecipe, Provenance,
};
/// The motion normalisation of a bundle (spec §5): the one type of the `bvh` crate.
pub use bvh::Normalisation;
pub use error::{ModelError, Result, TensorProblem};
pub use generator::{Generator, Hparams, ModelKind};
pub use inference::{AVERAGE_POSE, ChunkWords, FrameInput, Prediction, StreamingPredictor, Tail};
pub use weights::Weights;
