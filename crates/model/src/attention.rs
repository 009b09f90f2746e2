//! The Luong-style attention of FineMotion's decoder (spec §6.1): keys are the encoder states
//! projected by `enc_to_dec`, scores are dot products with the decoder hidden state, softmax over
//! time, and the context is the weighted sum of the *projected* states.

use candle_core::{Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};

/// `Attention(enc_dim, dec_dim)` with its single `enc_to_dec` Linear.
#[derive(Debug, Clone)]
pub struct Attention {
    /// Linear(enc_dim → dec_dim) projecting the encoder states to keys.
    pub enc_to_dec: Linear,
}

/// Build the attention reading `enc_to_dec.weight`, `enc_to_dec.bias`.
pub fn attention(enc_dim: usize, dec_dim: usize, vb: VarBuilder) -> Result<Attention> {
    Ok(Attention {
        enc_to_dec: linear(enc_dim, dec_dim, vb.pp("enc_to_dec"))?,
    })
}

impl Attention {
    /// Project time-major encoder states (T, B, E) to batch-first keys (B, T, dec_dim). The
    /// original projects again at every decoder step; the values are the same, so do it once.
    pub fn keys(&self, e_states: &Tensor) -> Result<Tensor> {
        self.enc_to_dec
            .forward(e_states)?
            .transpose(0, 1)?
            .contiguous()
    }

    /// Context for decoder hidden state `h` (B, dec_dim) over `keys` (B, T, dec_dim) → (B, dec_dim).
    pub fn context(&self, keys: &Tensor, h: &Tensor) -> Result<Tensor> {
        let scores = keys.matmul(&h.unsqueeze(2)?)?; // (B, T, 1)
        let weights = candle_nn::ops::softmax(&scores, 1)?;
        weights.transpose(1, 2)?.matmul(keys)?.squeeze(1)
    }
}
