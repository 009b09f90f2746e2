//! WordsSeq2Seq (spec §6.3): a 2-layer MFCC encoder, a bi-GRU word encoder over the chunk's words
//! and a decoder with a second attention over the words.

use candle_core::{Result, Tensor};
use candle_nn::{Embedding, Module, VarBuilder, embedding};

use crate::context_encoder::WORD_DIM;
use crate::decoder::{Decoder, decoder};
use crate::encoder::{Encoder, encoder};
use crate::gru::{Gru, gru};
use crate::trace::{Trace, record};

/// `Seq2SeqSystem` of FM: WordsSeq2Seq/system.py.
#[derive(Debug, Clone)]
pub struct WordsSeq2Seq {
    /// MFCC encoder, 2 layers, with or without the context GRU.
    pub encoder: Encoder,
    /// Decoder with word attention (3·150 head).
    pub decoder: Decoder,
    /// Embedding(V, 100), GloVe line i = id i (fine-tuned, read from the weights).
    pub word_embedder: Embedding,
    /// Bidirectional GRU(100 → 100), time-major.
    pub word_encoder: Gru,
}

/// Build WordsSeq2Seq.
pub fn words_seq2seq(
    vocab_size: usize,
    with_context: bool,
    predicted_poses: usize,
    vb: VarBuilder,
) -> Result<WordsSeq2Seq> {
    Ok(WordsSeq2Seq {
        encoder: encoder(2, with_context, vb.pp("encoder"))?,
        decoder: decoder(predicted_poses, true, vb.pp("decoder"))?,
        word_embedder: embedding(vocab_size, WORD_DIM, vb.pp("word_embedder"))?,
        word_encoder: gru(WORD_DIM, WORD_DIM, 1, true, vb.pp("word_encoder"))?,
    })
}

impl WordsSeq2Seq {
    /// Encoded words (L, B, 200) for ids w (L, B) (u32); `None` for an empty list.
    pub fn encode_words(
        &self,
        w: &Tensor,
        mut trace: Option<&mut Trace>,
    ) -> Result<Option<Tensor>> {
        if w.dim(0)? == 0 {
            return Ok(None);
        }
        let e = self.word_embedder.forward(w)?;
        record(&mut trace, "word_embedder_out", || Ok(e.clone()))?;
        let (out, _) = self.word_encoder.forward(&e)?;
        record(&mut trace, "word_encoder_out", || Ok(out.clone()))?;
        Ok(Some(out))
    }

    /// x (T, B, 61, 26) or (T, B, 26), previous poses p (10, B, 45), word ids w (L, B) → (20, B, 45).
    pub fn forward(
        &self,
        x: &Tensor,
        p: &Tensor,
        w: &Tensor,
        mut trace: Option<&mut Trace>,
    ) -> Result<Tensor> {
        let words = self.encode_words(w, trace.as_deref_mut())?;
        let (out, hn) = self.encoder.forward(x, trace.as_deref_mut())?;
        self.decoder
            .forward_traced(&out, &hn, p, words.as_ref(), trace)
    }
}
