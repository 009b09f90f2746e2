//! Linear → train-mode BatchNorm1d over the context positions → ReLU (one block of the context
//! encoder's highway, spec §6.2) as one candle operation with a hand-written backward, for
//! training on the CPU.
//!
//! The block sees the (T·B, 61, ·) tensor of a batch as 61 channels (positions) of N = T·B rows:
//! A_c = X_c Wᵀ + b, then per channel the batch statistics over all N × O values of A_c,
//! Â_c = (A_c − μ_c) / √(σ²_c + ε), Z_c = γ_c Â_c + β_c, Y_c = max(Z_c, 0). Done with candle's
//! operations that is a dozen tensor operations per channel forward and more backward, 61 times
//! per layer; here it is one packed matrix product over all 61·N rows, one pass for the
//! statistics and one for the output, and the same backward: dZ = dY ⊙ 1(Z > 0),
//! dγ_c = Σ dZ Â, dβ_c = Σ dZ, dA = γ_c / (M σ̂_c) · (M dZ − Σ dZ − Â Σ dZ Â) with M = N·O,
//! dX = dA W, dW = Σ dAᵀ X, db = Σ dA.
//!
//! The batch statistics (μ_c, biased σ²_c) are handed back for the running averages, which the
//! caller updates as PyTorch does. The dropout that follows each block in training can be given
//! as its mask ([`DropoutMask`]): the output is then Y ⊙ mask and the backward takes dY ⊙ mask, the
//! same f32 products as candle's multiply and its backward, without the two extra passes.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::cpu::{f32_data, storage_f32};
use crate::gru_train::{WeightGradient, split_augmented};
use crate::kernels::{Epilogue, PackedLinear};
use crate::scratch;

/// The batch mean and biased variance of each channel of one forward.
pub type BatchStats = Arc<Mutex<Option<(Vec<f32>, Vec<f32>)>>>;

/// The keep mask of inverted dropout (`torch.nn.Dropout` in train mode) over some tensor's values
/// in row-major order: value k is multiplied by `scale` = 1 / (1 − p) where `keep[k]`, by 0
/// elsewhere.
pub struct DropoutMask {
    pub scale: f32,
    pub keep: Vec<bool>,
}

impl DropoutMask {
    /// The multiplier of value k.
    #[inline(always)]
    pub fn factor(&self, k: usize) -> f32 {
        if self.keep[k] { self.scale } else { 0.0 }
    }

    /// Multiply `values` by the multipliers of values `start..start + values.len()`.
    pub fn apply(&self, start: usize, values: &mut [f32]) {
        let keep = &self.keep[start..start + values.len()];
        for (v, &k) in values.iter_mut().zip(keep) {
            *v *= if k { self.scale } else { 0.0 };
        }
    }
}

/// Y = ReLU(BatchNorm_channels(X Wᵀ + b)) for x (C, N, I), weight (O, I), bias (O), BatchNorm
/// weight and bias (C) with `eps`, times the dropout mask (C·N·O values) where one is given;
/// returns Y (C, N, O) and the batch statistics.
pub fn linear_bn_relu(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    bn_weight: &Tensor,
    bn_bias: &Tensor,
    eps: f64,
    dropout: Option<DropoutMask>,
) -> Result<(Tensor, BatchStats)> {
    let (c, _, i) = x.dims3()?;
    let (o, wi) = weight.dims2()?;
    if wi != i || bias.dims() != [o] || bn_weight.dims() != [c] || bn_bias.dims() != [c] {
        candle_core::bail!(
            "linear_bn_relu: x {:?}, weight {:?}, bias {:?}, BatchNorm {:?} do not fit",
            x.dims(),
            weight.dims(),
            bias.dims(),
            bn_weight.dims()
        );
    }
    if let Some(mask) = &dropout
        && mask.keep.len() != x.dim(1)? * c * o
    {
        candle_core::bail!("linear_bn_relu: the dropout mask does not fit the output");
    }
    let w_aug = Tensor::cat(&[weight, &bias.unsqueeze(1)?], 1)?.contiguous()?;
    let bn = Tensor::stack(&[bn_weight, bn_bias], 0)?.contiguous()?;
    let stats: BatchStats = Arc::new(Mutex::new(None));
    let y = x.contiguous()?.apply_op3(
        &w_aug,
        &bn,
        LinearBnRelu {
            eps: eps as f32,
            input_grad: x.track_op(),
            stats: stats.clone(),
            saved: Mutex::new(None),
            dropout,
        },
    )?;
    Ok((y, stats))
}

/// Σ f(v) over `values`, each term in f64, in eight interleaved partial sums: eight independent
/// chains of additions (one chain waits out each addition's latency), added pairwise at the end.
#[inline(always)]
fn sum_f64(values: &[f32], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = values.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().map(|&v| f(f64::from(v))).sum();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(f64::from(v));
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// Σ a_k b_k in f64, summed as [`sum_f64`].
#[inline(always)]
fn sum_products_f64(a: &[f32], b: &[f32]) -> f64 {
    let mut acc = [0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(&x, &y)| f64::from(x) * f64::from(y))
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += f64::from(x[l]) * f64::from(y[l]);
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// The operation; `saved` keeps Â (C, N, O) and 1/σ̂ per channel for the backward.
struct LinearBnRelu {
    eps: f32,
    /// Whether x needs its gradient (not the first layer's untracked input).
    input_grad: bool,
    stats: BatchStats,
    saved: Mutex<Option<(Vec<f32>, Vec<f32>)>>,
    dropout: Option<DropoutMask>,
}

impl CustomOp3 for LinearBnRelu {
    fn name(&self) -> &'static str {
        "linear-batchnorm-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, w_aug, bn) = (
            storage_f32(s1, l1)?,
            storage_f32(s2, l2)?,
            storage_f32(s3, l3)?,
        );
        let (c, n, i) = l1.shape().dims3()?;
        let o = w_aug.len() / (i + 1);
        let (w, b) = split_augmented(w_aug, i);
        let packed = PackedLinear::new(&w, o, i, Some(&b));
        let (gamma, beta) = bn.split_at(c);
        let m = n * o;
        let mut a_hat = scratch::take(c * m);
        let mut y = scratch::take(c * m);
        // per channel: the product, its statistics (in f64), Â and Y
        let per_channel: Vec<(f32, f32, f32)> = a_hat
            .par_chunks_mut(m)
            .zip(y.par_chunks_mut(m))
            .enumerate()
            .map(|(ch, (a, y))| {
                packed.gemm(&x[ch * n * i..(ch + 1) * n * i], n, i, a, o, Epilogue::Bias);
                let mean = sum_f64(a, |v| v) / m as f64;
                let var = sum_f64(a, |v| (v - mean) * (v - mean)) / m as f64;
                let inv_std = 1.0 / (var as f32 + self.eps).sqrt();
                let (mean32, g, bt) = (mean as f32, gamma[ch], beta[ch]);
                for (av, yv) in a.iter_mut().zip(y.iter_mut()) {
                    *av = (*av - mean32) * inv_std;
                    *yv = (g * *av + bt).max(0.0);
                }
                if let Some(mask) = &self.dropout {
                    mask.apply(ch * m, y);
                }
                (mean32, var as f32, inv_std)
            })
            .collect();
        let means = per_channel.iter().map(|s| s.0).collect();
        let vars = per_channel.iter().map(|s| s.1).collect();
        let inv_std = per_channel.iter().map(|s| s.2).collect();
        *self.stats.lock().unwrap_or_else(|e| e.into_inner()) = Some((means, vars));
        *self.saved.lock().unwrap_or_else(|e| e.into_inner()) = Some((a_hat, inv_std));
        Ok((CpuStorage::F32(y), Shape::from((c, n, o))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w_aug: &Tensor,
        bn: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (c, n, i) = x.dims3()?;
        let o = w_aug.dim(0)?;
        let m = n * o;
        let Some((a_hat, inv_std)) = self.saved.lock().unwrap_or_else(|e| e.into_inner()).take()
        else {
            candle_core::bail!("linear_bn_relu: backward without a forward")
        };
        let w_aug_v: Vec<f32> = w_aug.detach().flatten_all()?.to_vec1()?;
        let (w, _) = split_augmented(&w_aug_v, i);
        // dX = dA W: a "linear layer" with weight Wᵀ (I × O)
        let packed_t = PackedLinear::from_transposed(&w, i, o);
        let x_data = f32_data(x)?;
        let x_v = &*x_data;
        let input_grad = self.input_grad;
        let bn_v: Vec<f32> = bn.detach().flatten_all()?.to_vec1()?;
        let (gamma, beta) = bn_v.split_at(c);
        let dy_data = f32_data(grad_res)?;
        let dy = &*dy_data;
        let mut dx = scratch::take(if input_grad { c * n * i } else { 0 });
        let mut dx_chunks: Vec<&mut [f32]> = if input_grad {
            dx.chunks_mut(n * i).collect()
        } else {
            (0..c).map(|_| &mut [][..]).collect()
        };
        /// Σ dZ·Â, Σ dZ, and the channel's dW (O × I) and db (O)
        type Channel = (f32, f32, WeightGradient);
        let per_channel: Vec<Channel> = dx_chunks
            .par_iter_mut()
            .enumerate()
            .map(|(ch, dx)| {
                let ah = &a_hat[ch * m..(ch + 1) * m];
                let (g, bt) = (gamma[ch], beta[ch]);
                // dZ (into da), Σ dZ and Σ dZ·Â
                let mut da = scratch::take(m);
                da.copy_from_slice(&dy[ch * m..(ch + 1) * m]);
                if let Some(mask) = &self.dropout {
                    mask.apply(ch * m, &mut da);
                }
                for (d, &a) in da.iter_mut().zip(ah) {
                    *d = if g * a + bt > 0.0 { *d } else { 0.0 };
                }
                let sum_dz = sum_f64(&da, |v| v);
                let sum_dz_ah = sum_products_f64(&da, ah);
                let scale = g * inv_std[ch];
                let (mean_dz, mean_dz_ah) =
                    ((sum_dz / m as f64) as f32, (sum_dz_ah / m as f64) as f32);
                for (d, &a) in da.iter_mut().zip(ah) {
                    *d = scale * (*d - mean_dz - a * mean_dz_ah);
                }
                if input_grad {
                    packed_t.gemm(&da, n, o, dx, i, Epilogue::Bias);
                }
                let mut dw = WeightGradient::new(o, i);
                dw.add(&da, &x_v[ch * n * i..(ch + 1) * n * i], n);
                scratch::give(da);
                (sum_dz_ah as f32, sum_dz as f32, dw)
            })
            .collect();
        scratch::give(a_hat);
        let device = x.device();
        // the channels' weight gradients summed in channel order (the same for any thread count)
        let mut d_w = WeightGradient::new(o, i);
        for (_, _, dw) in &per_channel {
            d_w.merge(dw);
        }
        let d_w_aug = d_w.to_augmented(device)?;
        let d_gamma: Vec<f32> = per_channel.iter().map(|s| s.0).collect();
        let d_beta: Vec<f32> = per_channel.iter().map(|s| s.1).collect();
        let d_bn = Tensor::from_vec([d_gamma, d_beta].concat(), (2, c), device)?;
        let dx = if input_grad {
            Some(Tensor::from_vec(dx, (c, n, i), device)?)
        } else {
            None
        };
        Ok((dx, Some(d_w_aug), Some(d_bn)))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor, Var};

    use super::{DropoutMask, linear_bn_relu};
    use crate::test_support::{max_rel, random};

    #[test]
    fn forward_statistics_and_gradients_equal_candle_autograd() {
        let eps = 1e-5;
        // the last: the shape of a seq2seq-context batch of 6 windows
        for (c, n, i, o) in [(5, 23, 7, 19), (3, 40, 26, 33), (61, 120, 150, 150)] {
            let x32 = random(&[c, n, i], 1, 2.0, 0.3);
            let w32 = random(&[o, i], 2, 0.5, 0.0);
            let b32 = random(&[o], 3, 0.5, 0.0);
            let gamma32 = random(&[c], 4, 0.5, 1.0);
            let beta32 = random(&[c], 5, 0.5, 0.0);
            let weights = random(&[c, n, o], 6, 1.0, 0.0);
            let fused_vars: Vec<Var> = [&x32, &w32, &b32, &gamma32, &beta32]
                .iter()
                .map(|t| Var::from_tensor(t).unwrap())
                .collect();
            let [fx, fw, fb, fg, fbt] = &fused_vars[..] else {
                unreachable!()
            };
            let (fused, stats) = linear_bn_relu(fx, fw, fb, fg, fbt, eps, None).unwrap();
            // the reference: candle's operations in f64
            let vars: Vec<Var> = [&x32, &w32, &b32, &gamma32, &beta32]
                .iter()
                .map(|t| Var::from_tensor(&t.to_dtype(DType::F64).unwrap()).unwrap())
                .collect();
            let [x, w, b, gamma, beta] = &vars[..] else {
                unreachable!()
            };
            let weights64 = weights.to_dtype(DType::F64).unwrap();
            // candle: one channel at a time
            let mut outs = Vec::new();
            let mut means = Vec::new();
            let mut vars_ = Vec::new();
            for ch in 0..c {
                let a = x
                    .get(ch)
                    .unwrap()
                    .matmul(&w.t().unwrap())
                    .unwrap()
                    .broadcast_add(b)
                    .unwrap();
                let mean = a.mean_all().unwrap();
                let centred = a.broadcast_sub(&mean).unwrap();
                let var = centred.sqr().unwrap().mean_all().unwrap();
                let z = centred
                    .broadcast_div(&(&var + eps).unwrap().sqrt().unwrap())
                    .unwrap()
                    .broadcast_mul(&gamma.narrow(0, ch, 1).unwrap())
                    .unwrap()
                    .broadcast_add(&beta.narrow(0, ch, 1).unwrap())
                    .unwrap();
                outs.push(z.relu().unwrap());
                means.push(mean.to_scalar::<f64>().unwrap() as f32);
                vars_.push(var.to_scalar::<f64>().unwrap() as f32);
            }
            let slow = Tensor::stack(&outs, 0).unwrap();
            assert!(max_rel(&fused, &slow) < 1e-5, "forward");
            let (m, v) = stats.lock().unwrap().clone().unwrap();
            for ch in 0..c {
                assert!((m[ch] - means[ch]).abs() < 1e-5 * means[ch].abs().max(1.0));
                assert!((v[ch] - vars_[ch]).abs() < 1e-5 * vars_[ch].abs().max(1.0));
            }
            let g_fused = (&fused * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g_slow = (&slow * &weights64)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for (k, name) in ["x", "W", "b", "γ", "β"].iter().enumerate() {
                let err = max_rel(
                    g_fused.get(fused_vars[k].as_tensor()).unwrap(),
                    g_slow.get(vars[k].as_tensor()).unwrap(),
                );
                assert!(err < 1e-5, "d{name} ({c}, {n}, {i}, {o}): {err}");
            }
        }
    }

    /// The dropout given as a mask gives the same values and gradients, bit for bit, as the block
    /// without it followed by candle's multiply by the mask.
    #[test]
    fn a_dropout_mask_inside_equals_multiplying_after() {
        let (c, n, i, o) = (7, 30, 11, 13);
        let mut r = rng::SplitMix64::new(9);
        let keep: Vec<bool> = (0..c * n * o).map(|_| r.next_f32() >= 0.3).collect();
        let scale = 1.0 / 0.7f32;
        let mask = Tensor::from_vec(
            keep.iter()
                .map(|&k| if k { scale } else { 0.0 })
                .collect::<Vec<f32>>(),
            (c, n, o),
            &Device::Cpu,
        )
        .unwrap();
        let weights = random(&[c, n, o], 6, 1.0, 0.0);
        let mut results = Vec::new();
        for inside in [true, false] {
            let vars: Vec<Var> = [
                random(&[c, n, i], 1, 2.0, 0.3),
                random(&[o, i], 2, 0.5, 0.0),
                random(&[o], 3, 0.5, 0.0),
                random(&[c], 4, 0.5, 1.0),
                random(&[c], 5, 0.5, 0.0),
            ]
            .iter()
            .map(|t| Var::from_tensor(t).unwrap())
            .collect();
            let [x, w, b, g, bt] = &vars[..] else {
                unreachable!()
            };
            let dropout = inside.then(|| DropoutMask {
                scale,
                keep: keep.clone(),
            });
            let (y, _) = linear_bn_relu(x, w, b, g, bt, 1e-5, dropout).unwrap();
            let y = if inside { y } else { (&y * &mask).unwrap() };
            let grads = (&y * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let mut values = vec![y.flatten_all().unwrap().to_vec1::<f32>().unwrap()];
            for v in &vars {
                let g = grads.get(v.as_tensor()).unwrap();
                values.push(g.flatten_all().unwrap().to_vec1::<f32>().unwrap());
            }
            results.push(values);
        }
        assert_eq!(results[0], results[1]);
    }
}
