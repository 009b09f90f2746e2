//! ContextSeq2Seq's `ContextEncoder` (spec §6.2): a BatchNorm'd highway over every position of each
//! frame's 61-frame context window, a GRU over those positions, an optional per-frame word GRU and
//! merge layer, then a bidirectional GRU over the frames. Also the audio-only Seq2Seq's
//! `--with_context` encoder (the same without the word parts, spec §6.4).

use candle_core::{Result, Tensor};
use candle_nn::{Linear, Module, ModuleT, VarBuilder, linear};

use crate::batch_norm::{BatchNorm1d, batch_norm1d};
use crate::encoder::{AUDIO_DIM, CONTEXT_LEN, ENC_HIDDEN};
use crate::gru::{Gru, gru};
use crate::trace::{Trace, record};

/// Word embedding size (GloVe 100-d).
pub const WORD_DIM: usize = 100;

/// `LinearWithBatchNorm`: Linear, then BatchNorm1d over the 61 context positions, ReLU
/// (Dropout(0.1) is the identity in eval mode).
#[derive(Debug, Clone)]
pub struct LinearWithBatchNorm {
    /// The Linear layer (`linear.*`).
    pub linear: Linear,
    /// BatchNorm1d(61) (`batch_norm.*`).
    pub batch_norm: BatchNorm1d,
}

fn linear_with_batch_norm(
    in_dim: usize,
    out_dim: usize,
    vb: VarBuilder,
) -> Result<LinearWithBatchNorm> {
    Ok(LinearWithBatchNorm {
        linear: linear(in_dim, out_dim, vb.pp("linear"))?,
        batch_norm: batch_norm1d(CONTEXT_LEN, vb.pp("batch_norm"))?,
    })
}

impl LinearWithBatchNorm {
    /// x (61, N, in) time-major over the context positions → (61, N, out); the BatchNorm channel is
    /// the position (dim 0 here, dim 1 of the original's (N, 61, ·) layout).
    fn forward_positions_first(&self, x: &Tensor) -> Result<Tensor> {
        let (p, n, i) = x.dims3()?;
        if !crate::cpu::fusable(x) || !crate::cpu::fusable(self.linear.weight()) {
            return self
                .batch_norm
                .forward_eval_along(&self.linear.forward(x)?, 0)?
                .relu();
        }
        // Inference: one matmul, then bias + BatchNorm + ReLU in one pass over the values.
        let out = self.linear.weight().dim(0)?;
        let y = x.reshape((p * n, i))?.matmul(&self.linear.weight().t()?)?;
        let bias: Vec<f32> = match self.linear.bias() {
            Some(b) => b.to_vec1()?,
            None => vec![0.0; out],
        };
        let (alpha, beta) = self.batch_norm.eval_affine()?;
        let (alpha, beta): (Vec<f32>, Vec<f32>) = (alpha.to_vec1()?, beta.to_vec1()?);
        let mut v: Vec<f32> = crate::cpu::f32_data(&y)?.to_vec();
        for (j, block) in v.chunks_exact_mut(n * out).enumerate() {
            let (a, c) = (alpha[j], beta[j]);
            for row in block.chunks_exact_mut(out) {
                for (e, b) in row.iter_mut().zip(&bias) {
                    *e = ((*e + b) * a + c).max(0.0);
                }
            }
        }
        Tensor::from_vec(v, (p, n, out), x.device())
    }
}

/// `ContextEncoder(26, 150)`; `words_gru`/`merge_layer` present for ContextSeq2Seq only.
#[derive(Debug, Clone)]
pub struct ContextEncoder {
    /// `context_highway.{0,1,2}`.
    pub context_highway: Vec<LinearWithBatchNorm>,
    /// GRU(150 → 150, batch_first) over the 61 positions.
    pub context_gru: Gru,
    /// BatchNorm1d(150) on the last context-GRU output.
    pub batch_norm: BatchNorm1d,
    /// Bidirectional GRU(100 → 100, batch_first) over each frame's word slots.
    pub words_gru: Option<Gru>,
    /// Linear(350 → 150) merging audio and words.
    pub merge_layer: Option<Linear>,
    /// Bidirectional GRU(150 → 150) over the frames.
    pub rnn: Gru,
}

/// Build the encoder; `with_words` selects the ContextSeq2Seq variant.
pub fn context_encoder(with_words: bool, vb: VarBuilder) -> Result<ContextEncoder> {
    let hw = vb.pp("context_highway");
    Ok(ContextEncoder {
        context_highway: vec![
            linear_with_batch_norm(AUDIO_DIM, ENC_HIDDEN, hw.pp("0"))?,
            linear_with_batch_norm(ENC_HIDDEN, ENC_HIDDEN, hw.pp("1"))?,
            linear_with_batch_norm(ENC_HIDDEN, ENC_HIDDEN, hw.pp("2"))?,
        ],
        context_gru: gru(ENC_HIDDEN, ENC_HIDDEN, 1, false, vb.pp("context_gru"))?,
        batch_norm: batch_norm1d(ENC_HIDDEN, vb.pp("batch_norm"))?,
        words_gru: if with_words {
            Some(gru(WORD_DIM, WORD_DIM, 1, true, vb.pp("words_gru"))?)
        } else {
            None
        },
        merge_layer: if with_words {
            Some(linear(
                2 * WORD_DIM + ENC_HIDDEN,
                ENC_HIDDEN,
                vb.pp("merge_layer"),
            )?)
        } else {
            None
        },
        rnn: gru(ENC_HIDDEN, ENC_HIDDEN, 1, true, vb.pp("rnn"))?,
    })
}

impl ContextEncoder {
    /// The words GRU output at the last slot (before ReLU) for embedded word slots (W, N, 100),
    /// time-major: [forward state after all W slots; backward state after only slot W−1] → (N, 200).
    /// spec §6.2: the last *padded* slot is read, so W must be the padded length the original used.
    pub fn words_last_slot(&self, embedded: &Tensor) -> Result<Tensor> {
        let Some(wg) = &self.words_gru else {
            candle_core::bail!("this encoder has no words GRU")
        };
        let (w, n, _) = embedded.dims3()?;
        if w == 0 {
            candle_core::bail!(
                "a frame's word list is empty (the original pads it to one PAD slot)"
            );
        }
        let h0 = Tensor::zeros((n, WORD_DIM), embedded.dtype(), embedded.device())?;
        let fwd = wg
            .cell(0, false)
            .expect("bidirectional")
            .run(embedded, &h0, false)?;
        let bwd = wg
            .cell(0, true)
            .expect("bidirectional")
            .step(&embedded.get(w - 1)?, &h0)?;
        Tensor::cat(&[&fwd.get(w - 1)?, &bwd], 1)
    }

    /// x (T, B, 61, 26) and, for ContextSeq2Seq, `words_last` (T·B, 200) from
    /// [`ContextEncoder::words_last_slot`] with row index t·B + b → (output (T, B, 300), h_n (2, B, 150)).
    pub fn forward(
        &self,
        x: &Tensor,
        words_last: Option<&Tensor>,
        mut trace: Option<&mut Trace>,
    ) -> Result<(Tensor, Tensor)> {
        let (t, b, c, f) = x.dims4()?;
        let mut h = x.reshape((t * b, c, f))?.transpose(0, 1)?.contiguous()?; // (61, T·B, 26)
        for (i, layer) in self.context_highway.iter().enumerate() {
            h = layer.forward_positions_first(&h)?;
            if i == 0 {
                record(&mut trace, "enc_highway0_frame0", || {
                    h.narrow(1, 0, 1)?.squeeze(1)
                })?;
            }
        }
        let (_, hn) = self.context_gru.forward(&h)?;
        let last = hn.get(0)?; // output at context step 60
        record(&mut trace, "enc_context_gru_last", || Ok(last.clone()))?;
        let bn = self.batch_norm.forward_t(&last, false)?;
        record(&mut trace, "enc_batch_norm_out", || Ok(bn.clone()))?;
        let audio = bn.relu()?;
        let merged = match (&self.merge_layer, words_last) {
            (Some(merge), Some(wl)) => {
                record(&mut trace, "enc_words_gru_last", || Ok(wl.clone()))?;
                let cat = Tensor::cat(&[&audio, &wl.relu()?], 1)?.reshape((
                    t,
                    b,
                    2 * WORD_DIM + ENC_HIDDEN,
                ))?;
                let m = merge.forward(&cat)?;
                record(&mut trace, "enc_merge_out", || Ok(m.clone()))?;
                m
            }
            (None, None) => audio.reshape((t, b, ENC_HIDDEN))?,
            (Some(_), None) => candle_core::bail!("ContextSeq2Seq needs word ids"),
            (None, Some(_)) => candle_core::bail!("this encoder takes no words"),
        };
        let (out, hn) = self.rnn.forward(&merged)?;
        record(&mut trace, "enc_rnn_out", || Ok(out.clone()))?;
        record(&mut trace, "enc_rnn_hn", || Ok(hn.clone()))?;
        Ok((out, hn))
    }
}
