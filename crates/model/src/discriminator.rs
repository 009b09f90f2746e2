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
    let strided = Conv1dConfig {
        stride: 2,
        ..Default::default()
    };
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
    /// Poses (20, B, 45) time-major → logits (B, 1). `train` selects train mode: BatchNorm on the
    /// statistics of this batch over batch and time, updating the running mean and unbiased
    /// running variance (momentum 0.1) as PyTorch; eval mode uses the running statistics.
    pub fn forward_t(&self, poses: &Tensor, train: bool) -> Result<Tensor> {
        let x = poses.permute((1, 2, 0))?.contiguous()?; // (B, 45, 20): channels = features
        let x = candle_nn::ops::leaky_relu(
            &self.bn1.forward_t(&self.conv0.forward(&x)?, train)?,
            NEGATIVE_SLOPE,
        )?;
        let x = candle_nn::ops::leaky_relu(
            &self.bn4.forward_t(&self.conv3.forward(&x)?, train)?,
            NEGATIVE_SLOPE,
        )?;
        let x = x.flatten_from(1)?; // channel-major: index c·4 + t
        let x = candle_nn::ops::leaky_relu(&self.flat0.forward(&x)?, NEGATIVE_SLOPE)?;
        self.flat2.forward(&x)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use candle_core::{DType, Device, Tensor};
    use candle_nn::{Module, VarBuilder};

    use super::discriminator;

    #[test]
    fn the_discriminator_reads_its_pytorch_names_and_scores_each_sequence() {
        let dev = Device::Cpu;
        let shapes: [(&str, &[usize]); 14] = [
            ("net.0.weight", &[100, 45, 4]),
            ("net.0.bias", &[100]),
            ("net.1.weight", &[100]),
            ("net.1.bias", &[100]),
            ("net.1.running_mean", &[100]),
            ("net.1.running_var", &[100]),
            ("net.3.weight", &[200, 100, 3]),
            ("net.3.bias", &[200]),
            ("net.4.weight", &[200]),
            ("net.4.bias", &[200]),
            ("net.4.running_mean", &[200]),
            ("net.4.running_var", &[200]),
            ("flat.0.weight", &[100, 800]),
            ("flat.2.weight", &[1, 100]),
        ];
        let mut ts: HashMap<String, Tensor> = shapes
            .iter()
            .map(|(n, s)| {
                let t = Tensor::randn(0f32, 0.1, *s, &dev).unwrap();
                let t = if n.ends_with("running_var") {
                    (t.abs().unwrap() + 1.0).unwrap()
                } else {
                    t
                };
                (n.to_string(), t)
            })
            .collect();
        ts.insert(
            "flat.0.bias".into(),
            Tensor::zeros(100, DType::F32, &dev).unwrap(),
        );
        ts.insert("flat.2.bias".into(), Tensor::new(&[0.25f32], &dev).unwrap());
        let d = discriminator(VarBuilder::from_tensors(ts, DType::F32, &dev)).unwrap();
        let poses = Tensor::randn(0f32, 1.0, (20, 3, 45), &dev).unwrap();
        let logits = d.forward_t(&poses, false).unwrap();
        assert_eq!(logits.dims(), [3, 1]);
        // each batch item is scored on its own in eval mode
        let single = d.forward_t(&poses.narrow(1, 1, 1).unwrap(), false).unwrap();
        let diff = (logits.get(1).unwrap() - single.get(0).unwrap())
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap();
        assert!(diff.to_scalar::<f32>().unwrap() < 1e-5);
        // train mode normalises with the batch statistics instead of the running ones
        let train = d.forward_t(&poses, true).unwrap();
        let diff = (train - &logits)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff > 1e-4, "train and eval BatchNorm gave the same logits");
    }

    #[test]
    fn a_train_mode_forward_updates_the_batch_norm_statistics_over_batch_and_time() {
        // spec §6.5: BatchNorm1d(100) after the first conv sees (B, 100, 9); PyTorch's running
        // statistics use the mean and the unbiased variance over the B·9 values of each channel
        let dev = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let d = discriminator(VarBuilder::from_varmap(&varmap, DType::F32, &dev)).unwrap();
        let poses = Tensor::randn(0f32, 1.0, (20, 3, 45), &dev).unwrap();
        let conv = d
            .conv0
            .forward(&poses.permute((1, 2, 0)).unwrap().contiguous().unwrap())
            .unwrap();
        assert_eq!(conv.dims(), [3, 100, 9]);
        let channel: Vec<f64> = conv
            .narrow(1, 7, 1)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect();
        let n = channel.len() as f64;
        let mean = channel.iter().sum::<f64>() / n;
        let unbiased = channel.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        d.forward_t(&poses, true).unwrap();
        let data = varmap.data().lock().unwrap();
        let stat = |k: &str| f64::from(data[k].as_tensor().to_vec1::<f32>().unwrap()[7]);
        assert!((stat("net.1.running_mean") - 0.1 * mean).abs() < 1e-5);
        assert!((stat("net.1.running_var") - (0.9 + 0.1 * unbiased)).abs() < 1e-5);
    }
}
