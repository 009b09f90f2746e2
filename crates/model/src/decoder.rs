//! The decoder shared by every FineMotion generator (spec §6.1): h0 from the encoder's last-layer
//! final states, warm-up over the previous poses, then `max_gen` autoregressive steps with attention
//! over the encoder outputs (and, for WordsSeq2Seq, over the encoded words).

use candle_core::{Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};

use crate::attention::{Attention, attention};
use crate::gru::{Gru, gru};
use crate::trace::{Trace, record};

/// Pose dimension (45 expmap features).
pub const POSE_DIM: usize = 45;
/// Decoder hidden size.
pub const DEC_HIDDEN: usize = 150;
/// Encoder output size (bidirectional 2 × 150).
pub const ENC_DIM: usize = 300;
/// Word-encoder output size of WordsSeq2Seq (bidirectional 2 × 100).
pub const WORD_ENC_DIM: usize = 200;

/// `Decoder(45, 150, 300, max_gen)`; with `word_attention` it is WordsSeq2Seq's variant whose
/// output layer reads [h; c; c_words] (3·150).
#[derive(Debug, Clone)]
pub struct Decoder {
    /// Linear(300 → 150): encoder final states → initial hidden state.
    pub enc_dec_linear: Linear,
    /// GRU(45 → 150), one layer.
    pub rnn: Gru,
    /// Linear(2·150 or 3·150 → 45).
    pub linear: Linear,
    /// Attention over the encoder outputs.
    pub attention: Attention,
    /// WordsSeq2Seq only: attention over the word encoder outputs.
    pub word_attention: Option<Attention>,
    max_gen: usize,
}

/// Build the decoder; `with_words` adds `word_attention` (Attention(200, 150)) and the 3·150 head.
pub fn decoder(max_gen: usize, with_words: bool, vb: VarBuilder) -> Result<Decoder> {
    let head_in = if with_words {
        3 * DEC_HIDDEN
    } else {
        2 * DEC_HIDDEN
    };
    Ok(Decoder {
        enc_dec_linear: linear(ENC_DIM, DEC_HIDDEN, vb.pp("enc_dec_linear"))?,
        rnn: gru(POSE_DIM, DEC_HIDDEN, 1, false, vb.pp("rnn"))?,
        linear: linear(head_in, POSE_DIM, vb.pp("linear"))?,
        attention: attention(ENC_DIM, DEC_HIDDEN, vb.pp("attention"))?,
        word_attention: if with_words {
            Some(attention(
                WORD_ENC_DIM,
                DEC_HIDDEN,
                vb.pp("word_attention"),
            )?)
        } else {
            None
        },
        max_gen,
    })
}

impl Decoder {
    /// Number of generated poses per call.
    pub fn max_gen(&self) -> usize {
        self.max_gen
    }

    /// Initial hidden state from the encoder's h_n (L·2, B, 150): enc_dec_linear([fwd; bwd] of the
    /// last layer) → (B, 150).
    pub fn initial_hidden(&self, enc_hidden: &Tensor) -> Result<Tensor> {
        let n = enc_hidden.dim(0)?;
        let last = Tensor::cat(&[enc_hidden.get(n - 2)?, enc_hidden.get(n - 1)?], 1)?;
        self.enc_dec_linear.forward(&last)
    }

    /// enc_out (T, B, 300), enc_hidden (L·2, B, 150), prev (P, B, 45), words (L_w, B, 200) for
    /// WordsSeq2Seq → (max_gen, B, 45).
    pub fn forward(
        &self,
        enc_out: &Tensor,
        enc_hidden: &Tensor,
        prev: &Tensor,
        words: Option<&Tensor>,
    ) -> Result<Tensor> {
        self.forward_traced(enc_out, enc_hidden, prev, words, None)
    }

    /// [`Decoder::forward`] that also records the intermediates into `trace` when given
    /// (`dec_h0`, `dec_warmup_hidden`, `dec_step_hidden`, `dec_attention`, `dec_word_attention`).
    pub fn forward_traced(
        &self,
        enc_out: &Tensor,
        enc_hidden: &Tensor,
        prev: &Tensor,
        words: Option<&Tensor>,
        mut trace: Option<&mut Trace>,
    ) -> Result<Tensor> {
        let cell = self.rnn.cell(0, false).expect("decoder GRU has one layer");
        let keys = self.attention.keys(enc_out)?;
        let word_keys = match (&self.word_attention, words) {
            (Some(att), Some(w)) if w.dim(0)? > 0 => Some((att, att.keys(w)?)),
            (Some(_), _) => None,
            (None, Some(_)) => candle_core::bail!("this decoder has no word attention"),
            (None, None) => None,
        };
        let mut h = self.initial_hidden(enc_hidden)?;
        record(&mut trace, "dec_h0", || Ok(h.clone()))?;
        let p_len = prev.dim(0)?;
        for k in 0..p_len {
            h = cell.step(&prev.get(k)?, &h)?;
        }
        record(&mut trace, "dec_warmup_hidden", || Ok(h.clone()))?;
        // spec §6.1 step 3: the last previous pose is fed again as the first input
        let mut y = prev.get(p_len - 1)?;
        let (mut hs, mut cs, mut cws, mut ys) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..self.max_gen {
            h = cell.step(&y, &h)?;
            let c = self.attention.context(&keys, &h)?;
            let features = match &self.word_attention {
                Some(_) => {
                    // An empty word list gives a zero context (the original fails on it, spec §3.3).
                    let cw = match &word_keys {
                        Some((att, wk)) => att.context(wk, &h)?,
                        None => h.zeros_like()?,
                    };
                    let f = Tensor::cat(&[&h, &c, &cw], 1)?;
                    cws.push(cw);
                    f
                }
                None => Tensor::cat(&[&h, &c], 1)?,
            };
            y = self.linear.forward(&features)?;
            hs.push(h.clone());
            cs.push(c);
            ys.push(y.clone());
        }
        record(&mut trace, "dec_step_hidden", || Tensor::stack(&hs, 0))?;
        record(&mut trace, "dec_attention", || Tensor::stack(&cs, 0))?;
        if !cws.is_empty() {
            record(&mut trace, "dec_word_attention", || Tensor::stack(&cws, 0))?;
        }
        Tensor::stack(&ys, 0)
    }
}
