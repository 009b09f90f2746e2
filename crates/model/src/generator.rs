//! The model kinds, their hyper-parameters, and one type over the three generators.

use std::fmt;
use std::str::FromStr;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::context_seq2seq::{ContextSeq2Seq, context_seq2seq};
use crate::error::{ModelError, Result};
use crate::seq2seq::{Seq2Seq, seq2seq};
use crate::trace::Trace;
use crate::weights::{Weights, build_checked};
use crate::words_seq2seq::{WordsSeq2Seq, words_seq2seq};

/// Which FineMotion system a set of weights belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ModelKind {
    /// ContextSeq2Seq (master, spec §6.2): audio context + per-frame words.
    #[serde(rename = "context")]
    Context,
    /// Audio-only Seq2Seq on centre frames (seq2seq branch, spec §6.4).
    #[serde(rename = "seq2seq")]
    Seq2Seq,
    /// Audio-only Seq2Seq with `--with_context` (ContextEncoder without words).
    #[serde(rename = "seq2seq-context")]
    Seq2SeqContext,
    /// WordsSeq2Seq on centre frames (`with_context` false, spec §6.3).
    #[serde(rename = "words")]
    Words,
    /// WordsSeq2Seq with the context GRU (`--with_context`, the README's recipe).
    #[serde(rename = "words-context")]
    WordsContext,
}

impl ModelKind {
    /// Every kind, in CLI order.
    pub const ALL: [ModelKind; 5] = [
        ModelKind::Context,
        ModelKind::Seq2Seq,
        ModelKind::Seq2SeqContext,
        ModelKind::Words,
        ModelKind::WordsContext,
    ];

    /// The CLI / metadata name (`context`, `seq2seq`, `seq2seq-context`, `words`, `words-context`).
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Context => "context",
            ModelKind::Seq2Seq => "seq2seq",
            ModelKind::Seq2SeqContext => "seq2seq-context",
            ModelKind::Words => "words",
            ModelKind::WordsContext => "words-context",
        }
    }

    /// Whether the model reads the 61-frame context windows (otherwise only their centre frame).
    pub fn uses_context_windows(self) -> bool {
        matches!(
            self,
            ModelKind::Context | ModelKind::Seq2SeqContext | ModelKind::WordsContext
        )
    }

    /// Whether the model takes word ids.
    pub fn uses_words(self) -> bool {
        matches!(
            self,
            ModelKind::Context | ModelKind::Words | ModelKind::WordsContext
        )
    }

    /// The state_dict name of the embedding table, for the text models.
    pub fn embedding_name(self) -> Option<&'static str> {
        match self {
            ModelKind::Context => Some("embedder.weight"),
            ModelKind::Words | ModelKind::WordsContext => Some("word_embedder.weight"),
            ModelKind::Seq2Seq | ModelKind::Seq2SeqContext => None,
        }
    }

    /// Tell the kind from the tensor names of a state dict.
    pub fn infer(weights: &Weights) -> Result<Self> {
        let has = |name: &str| weights.tensors.contains_key(name);
        let kind = if has("embedder.weight") || has("encoder.words_gru.weight_ih_l0") {
            ModelKind::Context
        } else if has("word_embedder.weight") || has("word_encoder.weight_ih_l0") {
            if has("encoder.context_gru.weight_ih_l0") {
                ModelKind::WordsContext
            } else {
                ModelKind::Words
            }
        } else if has("encoder.context_highway.0.linear.weight") {
            ModelKind::Seq2SeqContext
        } else if has("encoder.highway.0.weight") {
            ModelKind::Seq2Seq
        } else {
            return Err(ModelError::Kind(format!(
                "{}: cannot tell the model kind from the tensor names (no `embedder.weight`, `word_embedder.weight`, \
                 `encoder.context_highway.0.linear.weight` or `encoder.highway.0.weight`); pass --kind",
                weights.path.display()
            )));
        };
        Ok(kind)
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ModelKind {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self> {
        ModelKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = ModelKind::ALL.iter().map(|k| k.name()).collect();
                ModelError::Kind(format!(
                    "unknown model kind `{s}` (expected one of {})",
                    names.join(", ")
                ))
            })
    }
}

/// Poses the decoder generates per chunk unless a bundle says otherwise: the original's 20
/// (`--predicted-poses`, spec §6); `gesturegen train --chunk` changes it.
pub const DEFAULT_CHUNK: usize = 20;

/// Hyper-parameters that shape a model (the fixed sizes 26/61/150/300/45/100 are constants of the
/// original code, spec §6).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hparams {
    /// The system.
    pub kind: ModelKind,
    /// Rows of the embedding table (0 for the audio-only models).
    pub vocab_size: usize,
    /// Poses generated per chunk (`--predicted-poses`, 20).
    pub predicted_poses: usize,
    /// Previous poses fed to the decoder (`--previous-poses`, 10).
    pub previous_poses: usize,
}

impl Hparams {
    /// The original defaults for `kind`, with the vocabulary size read from the embedding table.
    pub fn from_weights(kind: ModelKind, weights: &Weights) -> Self {
        let vocab_size = kind
            .embedding_name()
            .and_then(|n| weights.tensors.get(n))
            .and_then(|t| t.dims().first().copied())
            .unwrap_or(0);
        Self {
            kind,
            vocab_size,
            predicted_poses: DEFAULT_CHUNK,
            previous_poses: 10,
        }
    }
}

/// One of the three FineMotion generators, in eval mode.
#[derive(Debug, Clone)]
pub enum Generator {
    /// ContextSeq2Seq.
    Context(ContextSeq2Seq),
    /// Audio-only Seq2Seq (with or without context).
    Seq2Seq(Seq2Seq),
    /// WordsSeq2Seq (with or without context).
    Words(WordsSeq2Seq),
}

impl Generator {
    /// Build the generator described by `hp` from `weights`, checking the full tensor set.
    pub fn from_weights(hp: &Hparams, weights: &Weights, device: &Device) -> Result<Self> {
        let p = hp.predicted_poses;
        let v = hp.vocab_size;
        let name = hp.kind.name();
        if let Some(table) = hp.kind.embedding_name().filter(|_| hp.vocab_size == 0) {
            return Err(ModelError::Format {
                path: weights.path.clone(),
                message: format!(
                    "missing tensor `{table}` (the [vocabulary size, 100] embedding table of a {name} model)"
                ),
            });
        }
        Ok(match hp.kind {
            ModelKind::Context => Generator::Context(build_checked(weights, name, device, |vb| {
                context_seq2seq(v, p, vb)
            })?),
            ModelKind::Seq2Seq => Generator::Seq2Seq(build_checked(weights, name, device, |vb| {
                seq2seq(false, p, vb)
            })?),
            ModelKind::Seq2SeqContext => {
                Generator::Seq2Seq(build_checked(weights, name, device, |vb| {
                    seq2seq(true, p, vb)
                })?)
            }
            ModelKind::Words => Generator::Words(build_checked(weights, name, device, |vb| {
                words_seq2seq(v, false, p, vb)
            })?),
            ModelKind::WordsContext => {
                Generator::Words(build_checked(weights, name, device, |vb| {
                    words_seq2seq(v, true, p, vb)
                })?)
            }
        })
    }

    /// One batched forward exactly as the original system's `forward`: x (20, B, 61, 26) or
    /// (20, B, 26), previous poses p (10, B, 45), word ids w (20, B, W) for ContextSeq2Seq or
    /// (L, B) for WordsSeq2Seq (u32) → (20, B, 45).
    pub fn forward(
        &self,
        x: &Tensor,
        p: &Tensor,
        w: Option<&Tensor>,
        trace: Option<&mut Trace>,
    ) -> Result<Tensor> {
        let missing = || ModelError::Input("this model needs word ids".to_string());
        Ok(match self {
            Generator::Context(m) => m.forward(x, p, w.ok_or_else(missing)?, trace)?,
            Generator::Seq2Seq(m) => m.forward(x, p, trace)?,
            Generator::Words(m) => m.forward(x, p, w.ok_or_else(missing)?, trace)?,
        })
    }
}

impl Generator {
    /// The tensor names and shapes a model of `hp` reads, in state_dict naming.
    pub fn expected_shapes(hp: &Hparams) -> Result<Vec<(String, Vec<usize>)>> {
        let vm = candle_nn::VarMap::new();
        let vb = candle_nn::VarBuilder::from_varmap(&vm, candle_core::DType::F32, &Device::Cpu);
        let (p, v) = (hp.predicted_poses, hp.vocab_size);
        match hp.kind {
            ModelKind::Context => context_seq2seq(v, p, vb).map(drop),
            ModelKind::Seq2Seq => seq2seq(false, p, vb).map(drop),
            ModelKind::Seq2SeqContext => seq2seq(true, p, vb).map(drop),
            ModelKind::Words => words_seq2seq(v, false, p, vb).map(drop),
            ModelKind::WordsContext => words_seq2seq(v, true, p, vb).map(drop),
        }?;
        let data = vm.data().lock().unwrap_or_else(|e| e.into_inner());
        let mut shapes: Vec<(String, Vec<usize>)> = data
            .iter()
            .map(|(k, var)| (k.clone(), var.dims().to_vec()))
            .collect();
        shapes.sort();
        Ok(shapes)
    }

    /// Deterministic pseudo-random weights for `hp` (uniform ±0.1; BatchNorm running variances in
    /// [0.5, 1.5)), for benchmarks and tests of kinds without trained weights.
    pub fn random_weights(hp: &Hparams, seed: u64) -> Result<Weights> {
        let mut r = rng::SplitMix64::new(seed);
        let mut next = move || r.next_f32();
        let mut tensors = std::collections::HashMap::new();
        for (name, shape) in Self::expected_shapes(hp)? {
            let n: usize = shape.iter().product();
            let values: Vec<f32> = if name.ends_with("running_var") {
                (0..n).map(|_| 0.5 + next()).collect()
            } else {
                (0..n).map(|_| (next() - 0.5) * 0.2).collect()
            };
            tensors.insert(name, Tensor::from_vec(values, shape, &Device::Cpu)?);
        }
        Ok(Weights {
            path: format!("<random {} weights>", hp.kind).into(),
            tensors,
        })
    }
}
