//! The GAN discriminator of the `seq2seq_gan` branch (spec §6.5): two strided Conv1d + BatchNorm +
//! LeakyReLU(0.2) over time, then a two-layer MLP to one logit.

use candle_core::{Result, Tensor};
use candle_nn::{Conv1d, Conv1dConfig, Linear, Module, ModuleT, VarBuilder, conv1d, linear};

use crate::batch_norm::{BatchNorm1d, batch_norm1d};
use crate::decoder::POSE_DIM;

const NEGATIVE_SLOPE: f64 = 0.2;

/// `Discriminator(ch_in=45, ch_hid=100)`: keys `net.{0,1,3,4}.*`, `flat.{0,2}.*`.
#[derive(Debug, Clone)]
pub struct Discriminator {
    conv0: Conv1d,
    bn1: BatchNorm1d,
    conv3: Conv1d,
    bn4: BatchNorm1d,
    flat0: Linear,
    flat2: Linear,
}

/// Build the discriminator (for 20-frame inputs: lengths 20 → 9 → 4, flattened 200·4 = 800).
pub fn discriminator(vb: VarBuilder) -> Result<Discriminator> {
    let strided = Conv1dConfig { stride: 2, ..Default::default() };
    let net = vb.pp("net");
    let flat = vb.pp("flat");
    Ok(Discriminator {
        conv0: conv1d(POSE_DIM, 100, 4, strided, net.pp("0"))?,
        bn1: batch_norm1d(100, net.pp("1"))?,
        conv3: conv1d(100, 200, 3, strided, net.pp("3"))?,
        bn4: batch_norm1d(200, net.pp("4"))?,
        flat0: linear(800, 100, flat.pp("0"))?,
        flat2: linear(100, 1, flat.pp("2"))?,
    })
}

impl Discriminator {
    /// Poses (20, B, 45) time-major → logits (B, 1); `train` selects BatchNorm batch statistics.
    pub fn forward_t(&self, poses: &Tensor, train: bool) -> Result<Tensor> {
        let x = poses.permute((1, 2, 0))?.contiguous()?; // (B, 45, 20): channels = features
        let x = candle_nn::ops::leaky_relu(&self.bn1.forward_t(&self.conv0.forward(&x)?, train)?, NEGATIVE_SLOPE)?;
        let x = candle_nn::ops::leaky_relu(&self.bn4.forward_t(&self.conv3.forward(&x)?, train)?, NEGATIVE_SLOPE)?;
        let x = x.flatten_from(1)?; // channel-major: index c·4 + t
        let x = candle_nn::ops::leaky_relu(&self.flat0.forward(&x)?, NEGATIVE_SLOPE)?;
        self.flat2.forward(&x)
    }
}
