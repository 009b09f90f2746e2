//! The audio-only Seq2Seq of the `seq2seq` branch (spec §6.4), with or without `--with_context`.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use crate::context_encoder::{ContextEncoder, context_encoder};
use crate::decoder::{Decoder, decoder};
use crate::encoder::{Encoder, encoder};
use crate::trace::Trace;

/// Which encoder the audio-only model has.
#[derive(Debug, Clone)]
pub enum AudioEncoder {
    /// Default: highway + bi-GRU over the centre-frame MFCCs (T, B, 26).
    Frames(Encoder),
    /// `--with_context`: ContextSeq2Seq's encoder without the word parts, input (T, B, 61, 26).
    Context(ContextEncoder),
}

/// `Seq2SeqSystem` of FM/s2s: Seq2Seq/system.py.
#[derive(Debug, Clone)]
pub struct Seq2Seq {
    /// The audio encoder.
    pub encoder: AudioEncoder,
    /// Shared decoder (2·150 head).
    pub decoder: Decoder,
}

/// Build the audio-only Seq2Seq.
pub fn seq2seq(with_context: bool, predicted_poses: usize, vb: VarBuilder) -> Result<Seq2Seq> {
    let encoder = if with_context {
        AudioEncoder::Context(context_encoder(false, vb.pp("encoder"))?)
    } else {
        AudioEncoder::Frames(encoder(1, false, vb.pp("encoder"))?)
    };
    Ok(Seq2Seq {
        encoder,
        decoder: decoder(predicted_poses, false, vb.pp("decoder"))?,
    })
}

impl Seq2Seq {
    /// Encoder outputs (T, B, 300) and h_n (2, B, 150) for x (T, B, 26) or, with context, (T, B, 61, 26).
    pub fn encode(&self, x: &Tensor, trace: Option<&mut Trace>) -> Result<(Tensor, Tensor)> {
        match &self.encoder {
            AudioEncoder::Frames(e) => e.forward(x, trace),
            AudioEncoder::Context(e) => e.forward(x, None, trace),
        }
    }

    /// x and previous poses p (10, B, 45) → poses (20, B, 45).
    pub fn forward(&self, x: &Tensor, p: &Tensor, mut trace: Option<&mut Trace>) -> Result<Tensor> {
        let (out, hn) = self.encode(x, trace.as_deref_mut())?;
        self.decoder.forward_traced(&out, &hn, p, None, trace)
    }
}
