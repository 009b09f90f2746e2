//! ContextSeq2Seq (spec §6.2), the system FineMotion's README runs for the test set.

use candle_core::{Result, Tensor};
use candle_nn::{Embedding, Module, VarBuilder, embedding};

use crate::context_encoder::{ContextEncoder, WORD_DIM, context_encoder};
use crate::decoder::{Decoder, decoder};
use crate::trace::Trace;

/// `Seq2SeqSystem` of FM: ContextSeq2Seq/system.py: `encoder`, `decoder`, `embedder`.
#[derive(Debug, Clone)]
pub struct ContextSeq2Seq {
    /// Audio-context + per-frame words encoder.
    pub encoder: ContextEncoder,
    /// Shared decoder (2·150 head).
    pub decoder: Decoder,
    /// Embedding(V, 100): 0 = PAD, 1 = UNK, GloVe tokens from 2 (fine-tuned, read from the weights).
    pub embedder: Embedding,
}

/// Build ContextSeq2Seq with a vocabulary of `vocab_size` rows generating `predicted_poses` poses.
pub fn context_seq2seq(
    vocab_size: usize,
    predicted_poses: usize,
    vb: VarBuilder,
) -> Result<ContextSeq2Seq> {
    Ok(ContextSeq2Seq {
        encoder: context_encoder(true, vb.pp("encoder"))?,
        decoder: decoder(predicted_poses, false, vb.pp("decoder"))?,
        embedder: embedding(vocab_size, WORD_DIM, vb.pp("embedder"))?,
    })
}

impl ContextSeq2Seq {
    /// The words-GRU features (T·B, 200) for word ids `w` (T, B, W) (u32), rows t·B + b.
    pub fn words_last_slot(&self, w: &Tensor) -> Result<Tensor> {
        let (t, b, slots) = w.dims3()?;
        let e = self.embedder.forward(w)?; // (T, B, W, 100)
        let e = e
            .reshape((t * b, slots, WORD_DIM))?
            .transpose(0, 1)?
            .contiguous()?;
        self.encoder.words_last_slot(&e)
    }

    /// x (T, B, 61, 26), previous poses p (10, B, 45), word ids w (T, B, W) → poses (20, B, 45).
    pub fn forward(
        &self,
        x: &Tensor,
        p: &Tensor,
        w: &Tensor,
        mut trace: Option<&mut Trace>,
    ) -> Result<Tensor> {
        let words = self.words_last_slot(w)?;
        let (out, hn) = self
            .encoder
            .forward(x, Some(&words), trace.as_deref_mut())?;
        self.decoder.forward_traced(&out, &hn, p, None, trace)
    }
}
