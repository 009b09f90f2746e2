//! The MFCC encoder of the audio-only Seq2Seq (spec §6.4) and of WordsSeq2Seq (spec §6.3):
//! optional per-frame GRU over the 61-frame context, a two-layer ReLU highway, a bidirectional GRU.

use candle_core::{Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};

use crate::gru::{Gru, gru};
use crate::trace::{Trace, record};

/// MFCC dimension of one frame.
pub const AUDIO_DIM: usize = 26;
/// Frames in one context window (±30 around the centre frame).
pub const CONTEXT_LEN: usize = 61;
/// Hidden size of the highway and the encoder GRU.
pub const ENC_HIDDEN: usize = 150;

/// `Encoder(26, 150, num_layers, with_context)`.
#[derive(Debug, Clone)]
pub struct Encoder {
    /// GRU(26 → 26, batch_first) over each frame's context window (with_context only).
    pub context_gru: Option<Gru>,
    /// `highway.0` Linear(26 → 150), followed by ReLU.
    pub highway0: Linear,
    /// `highway.2` Linear(150 → 150), followed by ReLU.
    pub highway2: Linear,
    /// Bidirectional GRU(150 → 150, num_layers).
    pub rnn: Gru,
}

/// Build the encoder; keys `context_gru.*` (with_context), `highway.{0,2}.*`, `rnn.*`.
pub fn encoder(num_layers: usize, with_context: bool, vb: VarBuilder) -> Result<Encoder> {
    Ok(Encoder {
        context_gru: if with_context {
            Some(gru(AUDIO_DIM, AUDIO_DIM, 1, false, vb.pp("context_gru"))?)
        } else {
            None
        },
        highway0: linear(AUDIO_DIM, ENC_HIDDEN, vb.pp("highway").pp("0"))?,
        highway2: linear(ENC_HIDDEN, ENC_HIDDEN, vb.pp("highway").pp("2"))?,
        rnn: gru(ENC_HIDDEN, ENC_HIDDEN, num_layers, true, vb.pp("rnn"))?,
    })
}

impl Encoder {
    /// x (T, B, 61, 26) with context or (T, B, 26) without → (output (T, B, 300), h_n (L·2, B, 150)).
    /// Dropout(0.1) on both is the identity in eval mode.
    pub fn forward(&self, x: &Tensor, mut trace: Option<&mut Trace>) -> Result<(Tensor, Tensor)> {
        let frames = match &self.context_gru {
            Some(cg) => {
                let (t, b, c, f) = x.dims4()?;
                // time-major over the context steps: (61, T·B, 26); row index t·B + b as the original
                let seq = x.reshape((t * b, c, f))?.transpose(0, 1)?.contiguous()?;
                let (_, hn) = cg.forward(&seq)?;
                let last = hn.get(0)?; // output at context step 60 = final state
                record(&mut trace, "enc_context_gru_last", || Ok(last.clone()))?;
                last.reshape((t, b, f))?
            }
            None => x.clone(),
        };
        let hw = self
            .highway2
            .forward(&self.highway0.forward(&frames)?.relu()?)?
            .relu()?;
        record(&mut trace, "enc_highway_out", || Ok(hw.clone()))?;
        let (out, hn) = self.rnn.forward(&hw)?;
        record(&mut trace, "enc_rnn_out", || Ok(out.clone()))?;
        record(&mut trace, "enc_rnn_hn", || Ok(hn.clone()))?;
        Ok((out, hn))
    }
}
