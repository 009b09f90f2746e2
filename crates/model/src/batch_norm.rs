//! `torch.nn.BatchNorm1d(C)` (eps 1e-5, momentum 0.1, affine) with PyTorch names `weight`, `bias`,
//! `running_mean`, `running_var`; `num_batches_tracked` is accepted in files and ignored.

use candle_core::{Result, Tensor};
use candle_nn::{BatchNormConfig, ModuleT, VarBuilder};

/// Batch normalisation over channel dimension 1 of an (N, C) or (N, C, L) tensor.
#[derive(Debug, Clone)]
pub struct BatchNorm1d {
    inner: candle_nn::BatchNorm,
}

/// `BatchNorm1d(num_features)` with PyTorch's defaults.
pub fn batch_norm1d(num_features: usize, vb: VarBuilder) -> Result<BatchNorm1d> {
    Ok(BatchNorm1d {
        inner: candle_nn::batch_norm(num_features, BatchNormConfig::default(), vb)?,
    })
}

impl BatchNorm1d {
    /// The candle layer holding the parameters and running statistics (for training code).
    pub fn inner(&self) -> &candle_nn::BatchNorm {
        &self.inner
    }

    /// Eval-mode affine form `(alpha, beta)` per channel: y = x·alpha + beta with
    /// alpha = weight / sqrt(running_var + eps), beta = bias − running_mean·alpha, the way
    /// PyTorch's CPU kernel evaluates it.
    pub fn eval_affine(&self) -> Result<(Tensor, Tensor)> {
        let inv_std = (self.inner.running_var().detach() + self.inner.eps())?
            .sqrt()?
            .recip()?;
        let (alpha, beta) = match self.inner.weight_and_bias() {
            Some((w, b)) => {
                let alpha = (w * &inv_std)?;
                let beta = (b - (self.inner.running_mean().detach() * &alpha)?)?;
                (alpha, beta)
            }
            None => {
                let beta = (self.inner.running_mean().detach() * &inv_std)?.neg()?;
                (inv_std, beta)
            }
        };
        Ok((alpha, beta))
    }

    /// Eval-mode normalisation with the channel along `channel_dim` of `x` (any rank), so that a
    /// time-major layout can be normalised without transposing it first.
    pub fn forward_eval_along(&self, x: &Tensor, channel_dim: usize) -> Result<Tensor> {
        let (alpha, beta) = self.eval_affine()?;
        let mut shape = vec![1usize; x.rank()];
        shape[channel_dim] = alpha.dim(0)?;
        x.broadcast_mul(&alpha.reshape(shape.as_slice())?)?
            .broadcast_add(&beta.reshape(shape.as_slice())?)
    }
}

impl ModuleT for BatchNorm1d {
    /// Train mode uses (and updates) batch statistics; eval mode the running statistics.
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        if train {
            self.inner.forward_t(x, true)
        } else {
            self.forward_eval_along(x, 1)
        }
    }
}
