//! Training of the audio-only generators (spec §7): PyTorch-style initialisation from a seed,
//! train-mode forward passes (BatchNorm on batch statistics with running-stat updates, active
//! Dropout), Adam exactly as `torch.optim.Adam`, and a [`Trainer`] whose whole state (weights,
//! BatchNorm running statistics, Adam moments, dropout RNG) can be saved and restored so that a
//! resumed run continues bit for bit.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Module, ModuleT, VarBuilder, VarMap};

use crate::context_encoder::{ContextEncoder, WORD_DIM};
use crate::context_seq2seq::{ContextSeq2Seq, context_seq2seq};
use crate::dataset::Batch;
use crate::encoder::Encoder;
use crate::error::{ModelError, Result};
use crate::generator::{Generator, Hparams, ModelKind};
use crate::loss::custom_loss;
use crate::seq2seq::{AudioEncoder, Seq2Seq, seq2seq};
use crate::weights::Weights;

/// Dropout probability of the encoders' Dropout(0.1) modules (spec §6.2, §6.4).
pub const ENCODER_DROPOUT: f32 = 0.1;

/// SplitMix64: small, fast, and its whole state is one `u64` (saved with a checkpoint).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainRng {
    /// The generator state.
    pub state: u64,
}

impl TrainRng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 24 bits.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            items.swap(i, j);
        }
    }
}

/// Inverted dropout as `torch.nn.Dropout` in train mode, with masks from a seeded generator
/// (candle's `ops::dropout` draws from an unseeded thread RNG, which would make runs irreproducible).
pub fn dropout(x: &Tensor, p: f32, rng: &mut TrainRng) -> candle_core::Result<Tensor> {
    let scale = 1.0 / (1.0 - p);
    let mask: Vec<f32> = (0..x.elem_count())
        .map(|_| if rng.next_f32() < p { 0.0 } else { scale })
        .collect();
    x * Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?
}

fn uniform(rng: &mut TrainRng, n: usize, bound: f64) -> Vec<f32> {
    (0..n)
        .map(|_| ((2.0 * f64::from(rng.next_f32()) - 1.0) * bound) as f32)
        .collect()
}

/// Initialise every variable as PyTorch does for the module it belongs to, from `rng` and in
/// name order: Linear/Conv1d weights and biases U(±1/√fan_in) (kaiming_uniform with a = √5),
/// GRU tensors U(±1/√H), BatchNorm weight 1, bias 0, running mean 0, running variance 1; an
/// embedding table (`*embedder.weight`) is set to `embedding` (spec §3.2: initialised from GloVe).
pub fn init_like_pytorch(
    varmap: &VarMap,
    rng: &mut TrainRng,
    embedding: Option<&[f32]>,
) -> Result<()> {
    let data = varmap.data().lock().unwrap_or_else(|e| e.into_inner());
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n = var.elem_count();
        let prefix = name.rsplit_once('.').map_or("", |(p, _)| p);
        let is_bn = data.contains_key(&format!("{prefix}.running_mean"));
        let values: Vec<f32> = if name.ends_with("embedder.weight") {
            match embedding {
                Some(table) if table.len() == n => table.to_vec(),
                _ => {
                    return Err(ModelError::Input(format!(
                        "`{name}` {dims:?} needs an initial embedding table of {n} values"
                    )));
                }
            }
        } else if name.ends_with("running_var") || (is_bn && name.ends_with(".weight")) {
            vec![1.0; n]
        } else if name.ends_with("running_mean") || (is_bn && name.ends_with(".bias")) {
            vec![0.0; n]
        } else if ["weight_ih", "weight_hh", "bias_ih", "bias_hh"]
            .iter()
            .any(|k| name.contains(k))
        {
            uniform(rng, n, 1.0 / ((dims[0] / 3) as f64).sqrt())
        } else if name.ends_with(".weight") && dims.len() >= 2 {
            let fan_in: usize = dims[1..].iter().product();
            uniform(rng, n, 1.0 / (fan_in as f64).sqrt())
        } else if name.ends_with(".bias") {
            let weight = data
                .get(&format!("{prefix}.weight"))
                .ok_or_else(|| ModelError::Input(format!("no weight next to the bias `{name}`")))?;
            let fan_in: usize = weight.dims()[1..].iter().product();
            uniform(rng, n, 1.0 / (fan_in as f64).sqrt())
        } else {
            return Err(ModelError::Input(format!(
                "no initialiser for the tensor `{name}` {dims:?}"
            )));
        };
        var.set(&Tensor::from_vec(values, dims, var.device())?)?;
    }
    Ok(())
}

/// `torch.optim.Adam` (betas 0.9/0.999, eps 1e-8, no weight decay; spec §7.4) with its moments
/// exposed for checkpoints.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Var)>,
    exp_avg: Vec<Tensor>,
    exp_avg_sq: Vec<Tensor>,
    step: u64,
    /// Learning rate.
    pub lr: f64,
    /// β₁.
    pub beta1: f64,
    /// β₂.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
}

impl Adam {
    /// Adam over the named variables with PyTorch's defaults and learning rate `lr`.
    pub fn new(params: Vec<(String, Var)>, lr: f64) -> Result<Self> {
        let zeros = |v: &Var| v.as_tensor().zeros_like();
        Ok(Self {
            exp_avg: params
                .iter()
                .map(|(_, v)| zeros(v))
                .collect::<candle_core::Result<_>>()?,
            exp_avg_sq: params
                .iter()
                .map(|(_, v)| zeros(v))
                .collect::<candle_core::Result<_>>()?,
            params,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update from the gradients (parameters without a gradient are left alone).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let bias1 = 1.0 - self.beta1.powi(t);
        let bias2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
        for (i, (_, var)) in self.params.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let m = ((&self.exp_avg[i] * self.beta1)? + (g * (1.0 - self.beta1))?)?;
            let v = ((&self.exp_avg_sq[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            // torch: denom = sqrt(v)/sqrt(1 − β₂ᵗ) + eps; p −= lr/(1 − β₁ᵗ) · m/denom
            let denom = ((v.sqrt()? / bias2_sqrt)? + self.eps)?;
            let update = ((&m / denom)? * (self.lr / bias1))?;
            var.set(&(var.as_tensor() - update)?)?;
            self.exp_avg[i] = m;
            self.exp_avg_sq[i] = v;
        }
        Ok(())
    }
}

impl Encoder {
    /// Train-mode forward of the audio-only encoder without context (spec §6.4): highway, bi-GRU,
    /// Dropout(0.1) on the output and on h_n.
    pub fn forward_train(
        &self,
        x: &Tensor,
        rng: &mut TrainRng,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        if self.context_gru.is_some() || self.rnn.num_layers() != 1 {
            candle_core::bail!("training supports the one-layer encoder without context GRU");
        }
        let hw = self
            .highway2
            .forward(&self.highway0.forward(x)?.relu()?)?
            .relu()?;
        let (out, hn) = self.rnn.forward(&hw)?;
        Ok((
            dropout(&out, ENCODER_DROPOUT, rng)?,
            dropout(&hn, ENCODER_DROPOUT, rng)?,
        ))
    }
}

/// Train-mode `BatchNorm1d(C)` of an (N, C, F) tensor given as its C channel slices (N, F):
/// batch statistics per channel over N·F values, running mean and unbiased running variance
/// updated with the layer's momentum, as PyTorch.
///
/// Working on slices keeps every position's path separate, so that backpropagation never narrows
/// a tracked (61, N, ·) tensor: candle's narrow backward pads to the full size, which costs
/// O(61²) full-size tensors per GRU over the context positions.
pub fn batch_norm_train_channels(
    bn: &crate::batch_norm::BatchNorm1d,
    channels: &[Tensor],
) -> candle_core::Result<Vec<Tensor>> {
    let inner = bn.inner();
    let Some((weight, bias)) = inner.weight_and_bias() else {
        candle_core::bail!("the BatchNorm layer has no affine parameters");
    };
    let mut out = Vec::with_capacity(channels.len());
    let (mut means, mut vars) = (Vec::new(), Vec::new());
    for (c, x) in channels.iter().enumerate() {
        let mean = x.mean_all()?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_all()?;
        let y = centred
            .broadcast_div(&(&var + inner.eps())?.sqrt()?)?
            .broadcast_mul(&weight.narrow(0, c, 1)?)?
            .broadcast_add(&bias.narrow(0, c, 1)?)?;
        out.push(y);
        means.push(mean.detach());
        vars.push(var.detach());
    }
    let n = channels.first().map_or(1, Tensor::elem_count) as f64;
    let m = inner.momentum();
    let mean = Tensor::stack(&means, 0)?;
    let var = Tensor::stack(&vars, 0)?;
    let running_mean = Var::from_tensor(inner.running_mean())?;
    let running_var = Var::from_tensor(inner.running_var())?;
    running_mean.set(&((running_mean.as_tensor().detach() * (1.0 - m))? + (mean * m)?)?)?;
    running_var
        .set(&((running_var.as_tensor().detach() * (1.0 - m))? + (var * (m * n / (n - 1.0)))?)?)?;
    Ok(out)
}

impl ContextEncoder {
    /// Train-mode forward of the audio-only context encoder (spec §6.2 without words): each highway
    /// layer is Linear, BatchNorm1d(61) on batch statistics, ReLU, Dropout(0.1); then the context
    /// GRU, BatchNorm1d(150), ReLU, the bi-GRU and Dropout(0.1) on its output and h_n.
    ///
    /// For ContextSeq2Seq, `words_last` (T·B, 200) from [`ContextEncoder::words_last_slot`] is
    /// ReLU'd, concatenated to the audio features and merged by `merge_layer`, as in eval mode.
    pub fn forward_train(
        &self,
        x: &Tensor,
        words_last: Option<&Tensor>,
        rng: &mut TrainRng,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let (t, b, c, f) = x.dims4()?;
        // split the (untracked) input into its 61 positions, (T·B, 26) each, rows t·B + b
        let x = x
            .reshape((t * b, c, f))?
            .transpose(0, 1)?
            .contiguous()?
            .detach();
        let mut cols = (0..c)
            .map(|i| x.get(i))
            .collect::<candle_core::Result<Vec<_>>>()?;
        for layer in &self.context_highway {
            let lin = cols
                .iter()
                .map(|col| layer.linear.forward(col))
                .collect::<candle_core::Result<Vec<_>>>()?;
            cols = batch_norm_train_channels(&layer.batch_norm, &lin)?
                .iter()
                .map(|y| dropout(&y.relu()?, ENCODER_DROPOUT, rng))
                .collect::<candle_core::Result<Vec<_>>>()?;
        }
        let cell = self
            .context_gru
            .cell(0, false)
            .ok_or_else(|| candle_core::Error::Msg("the context GRU has no layer".into()))?;
        let mut h = Tensor::zeros((t * b, cell.hidden()), x.dtype(), x.device())?;
        for col in &cols {
            h = cell.step(col, &h)?;
        }
        let audio = self.batch_norm.forward_t(&h, true)?.relu()?;
        let merged = match (&self.merge_layer, words_last) {
            (Some(merge), Some(wl)) => merge.forward(&Tensor::cat(&[&audio, &wl.relu()?], 1)?)?,
            (None, None) => audio,
            (Some(_), None) => candle_core::bail!("ContextSeq2Seq needs word ids"),
            (None, Some(_)) => candle_core::bail!("this encoder takes no words"),
        };
        let (out, hn) = self.rnn.forward(&merged.reshape((t, b, ()))?)?;
        Ok((
            dropout(&out, ENCODER_DROPOUT, rng)?,
            dropout(&hn, ENCODER_DROPOUT, rng)?,
        ))
    }
}

impl Seq2Seq {
    /// Train-mode forward: x, previous poses p (10, B, 45) → poses (20, B, 45). The decoder has no
    /// dropout or BatchNorm, so its eval forward is its train forward.
    pub fn forward_train(
        &self,
        x: &Tensor,
        p: &Tensor,
        rng: &mut TrainRng,
    ) -> candle_core::Result<Tensor> {
        let (out, hn) = match &self.encoder {
            AudioEncoder::Frames(e) => e.forward_train(x, rng)?,
            AudioEncoder::Context(e) => e.forward_train(x, None, rng)?,
        };
        self.decoder.forward(&out, &hn, p, None)
    }
}

impl ContextSeq2Seq {
    /// Train-mode forward: x (T, B, 61, 26), previous poses p, word ids w (T, B, W) → poses. The
    /// embedding and the words GRU are trained too (spec §3.2: the GloVe table is fine-tuned).
    pub fn forward_train(
        &self,
        x: &Tensor,
        p: &Tensor,
        w: &Tensor,
        rng: &mut TrainRng,
    ) -> candle_core::Result<Tensor> {
        let words = self.words_last_slot(w)?;
        let (out, hn) = self.encoder.forward_train(x, Some(&words), rng)?;
        self.decoder.forward(&out, &hn, p, None)
    }
}

/// The generator being trained.
enum TrainModel {
    Audio(Seq2Seq),
    Context(ContextSeq2Seq),
}

/// Loss weights and learning rate of a run (spec §7.2, §7.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// Weight of the velocity term (`--alpha`, 0.01).
    pub alpha: f64,
    /// Weight of the time-L2 reward (`--beta`, 1.0).
    pub beta: f64,
    /// Adam learning rate (1e-3).
    pub lr: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            alpha: crate::loss::DEFAULT_ALPHA,
            beta: crate::loss::DEFAULT_BETA,
            lr: 1e-3,
        }
    }
}

/// Eval-mode loss (spec §7.2, as the original's validation step) and prediction (T, B, 45).
pub fn evaluate(
    generator: &Generator,
    batch: &Batch,
    config: &TrainConfig,
) -> Result<(f32, Tensor)> {
    let o = generator.forward(&batch.x, &batch.p, batch.w.as_ref(), None)?;
    let loss = custom_loss(&o, &batch.y, config.alpha, config.beta)?;
    Ok((loss.to_scalar::<f32>()?, o))
}

/// Name prefixes of the optimiser moments in [`Trainer::state_tensors`].
const EXP_AVG: &str = "adam.exp_avg.";
const EXP_AVG_SQ: &str = "adam.exp_avg_sq.";
const PARAM: &str = "param.";

/// A generator being trained, with its optimiser and dropout RNG.
pub struct Trainer {
    varmap: VarMap,
    model: TrainModel,
    adam: Adam,
    rng: TrainRng,
    hparams: Hparams,
    config: TrainConfig,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("hparams", &self.hparams)
            .field("config", &self.config)
            .field("steps", &self.adam.step)
            .finish_non_exhaustive()
    }
}

impl Trainer {
    /// A fresh model of `kind` initialised from `seed`; ContextSeq2Seq also needs its initial
    /// embedding table (rows × 100, row-major: `<PAD>`, `<UNK>`, the GloVe vectors).
    pub fn new(
        kind: ModelKind,
        seed: u64,
        config: TrainConfig,
        embedding: Option<&[f32]>,
    ) -> Result<Self> {
        let vocab_size = match (kind, embedding) {
            (ModelKind::Seq2Seq | ModelKind::Seq2SeqContext, _) => 0,
            (ModelKind::Context, Some(table))
                if !table.is_empty() && table.len() % WORD_DIM == 0 =>
            {
                table.len() / WORD_DIM
            }
            (ModelKind::Context, _) => {
                return Err(ModelError::Input(format!(
                    "ContextSeq2Seq needs its initial embedding table (rows × {WORD_DIM} values)"
                )));
            }
            (other, _) => {
                return Err(ModelError::Kind(format!(
                    "training is implemented for context, seq2seq and seq2seq-context, not for {other}"
                )));
            }
        };
        let hparams = Hparams {
            kind,
            vocab_size,
            predicted_poses: 20,
            previous_poses: 10,
        };
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let p = hparams.predicted_poses;
        let model = match kind {
            ModelKind::Context => TrainModel::Context(context_seq2seq(vocab_size, p, vb)?),
            _ => TrainModel::Audio(seq2seq(kind == ModelKind::Seq2SeqContext, p, vb)?),
        };
        let mut rng = TrainRng::new(seed);
        init_like_pytorch(&varmap, &mut rng, embedding)?;
        let mut params: Vec<(String, Var)> = {
            let data = varmap.data().lock().unwrap_or_else(|e| e.into_inner());
            data.iter()
                .filter(|(k, _)| !k.ends_with("running_mean") && !k.ends_with("running_var"))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect()
        };
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let adam = Adam::new(params, config.lr)?;
        Ok(Self {
            varmap,
            model,
            adam,
            rng,
            hparams,
            config,
        })
    }

    /// The model's hyper-parameters.
    pub fn hparams(&self) -> &Hparams {
        &self.hparams
    }

    /// Whether the model reads context windows.
    pub fn uses_context_windows(&self) -> bool {
        self.hparams.kind.uses_context_windows()
    }

    /// Optimiser steps taken.
    pub fn steps(&self) -> u64 {
        self.adam.steps()
    }

    /// One training step (train mode, loss, backward, Adam); returns the batch loss.
    pub fn train_step(&mut self, batch: &Batch) -> Result<f32> {
        let o = match &self.model {
            TrainModel::Audio(m) => m.forward_train(&batch.x, &batch.p, &mut self.rng)?,
            TrainModel::Context(m) => {
                let w = batch.w.as_ref().ok_or_else(|| {
                    ModelError::Input("a ContextSeq2Seq batch needs word ids".into())
                })?;
                m.forward_train(&batch.x, &batch.p, w, &mut self.rng)?
            }
        };
        let loss = custom_loss(&o, &batch.y, self.config.alpha, self.config.beta)?;
        let grads = loss.backward()?;
        self.adam.step(&grads)?;
        Ok(loss.to_scalar::<f32>()?)
    }

    /// The current weights as an eval-mode generator (copies, so it takes the fast inference
    /// paths and is unaffected by later steps).
    pub fn eval_generator(&self) -> Result<Generator> {
        Generator::from_weights(&self.hparams, &self.weights()?, &Device::Cpu)
    }

    /// Copies of the current weights (incl. BatchNorm running statistics) by state_dict name.
    pub fn weights(&self) -> Result<Weights> {
        let data = self.varmap.data().lock().unwrap_or_else(|e| e.into_inner());
        let tensors = data
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
            .collect::<candle_core::Result<HashMap<_, _>>>()?;
        Ok(Weights {
            path: "<training>".into(),
            tensors,
        })
    }

    /// Everything a resumed run needs besides the step count and RNG state: the weights under
    /// `param.`, Adam's moments under `adam.exp_avg.` and `adam.exp_avg_sq.`.
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>> {
        let mut out: HashMap<String, Tensor> = self
            .weights()?
            .tensors
            .into_iter()
            .map(|(k, v)| (format!("{PARAM}{k}"), v))
            .collect();
        for (i, (name, _)) in self.adam.params.iter().enumerate() {
            out.insert(format!("{EXP_AVG}{name}"), self.adam.exp_avg[i].copy()?);
            out.insert(
                format!("{EXP_AVG_SQ}{name}"),
                self.adam.exp_avg_sq[i].copy()?,
            );
        }
        Ok(out)
    }

    /// The dropout RNG state and Adam's step count, saved next to [`Trainer::state_tensors`].
    pub fn counters(&self) -> (u64, u64) {
        (self.rng.state, self.adam.step)
    }

    /// Restore a state saved with [`Trainer::state_tensors`] and [`Trainer::counters`].
    pub fn restore(
        &mut self,
        tensors: &HashMap<String, Tensor>,
        rng_state: u64,
        steps: u64,
    ) -> Result<()> {
        let take = |key: String, like: &Tensor| -> Result<Tensor> {
            let t = tensors.get(&key).ok_or_else(|| {
                ModelError::Input(format!("the training state has no tensor `{key}`"))
            })?;
            if t.dims() != like.dims() {
                return Err(ModelError::Input(format!(
                    "the training state's `{key}` has shape {:?}, expected {:?}",
                    t.dims(),
                    like.dims()
                )));
            }
            Ok(t.to_dtype(DType::F32)?)
        };
        {
            let data = self.varmap.data().lock().unwrap_or_else(|e| e.into_inner());
            for (name, var) in data.iter() {
                var.set(&take(format!("{PARAM}{name}"), var.as_tensor())?)?;
            }
        }
        for i in 0..self.adam.params.len() {
            let name = self.adam.params[i].0.clone();
            self.adam.exp_avg[i] = take(format!("{EXP_AVG}{name}"), &self.adam.exp_avg[i])?;
            self.adam.exp_avg_sq[i] =
                take(format!("{EXP_AVG_SQ}{name}"), &self.adam.exp_avg_sq[i])?;
        }
        self.rng = TrainRng::new(rng_state);
        self.adam.step = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor};
    use candle_nn::ModuleT;

    use super::*;

    #[test]
    fn train_mode_batch_norm_updates_running_stats_like_pytorch() {
        // x (N=4, C=1): mean 2.5, biased var 1.25, unbiased var 5/3
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let bn = crate::batch_norm::batch_norm1d(1, vb).unwrap();
        let x = Tensor::new(&[[1f32], [2.], [3.], [4.]], &Device::Cpu).unwrap();
        let y = bn.forward_t(&x, true).unwrap().to_vec2::<f32>().unwrap();
        let expect0 = (1.0 - 2.5) / (1.25f64 + 1e-5).sqrt();
        assert!((f64::from(y[0][0]) - expect0).abs() < 1e-5);
        let data = varmap.data().lock().unwrap();
        let rm = data["running_mean"].as_tensor().to_vec1::<f32>().unwrap()[0];
        let rv = data["running_var"].as_tensor().to_vec1::<f32>().unwrap()[0];
        assert!((rm - 0.25).abs() < 1e-6, "{rm}");
        assert!(
            (f64::from(rv) - (0.9 + 0.1 * 5.0 / 3.0)).abs() < 1e-6,
            "{rv}"
        );
    }

    #[test]
    fn per_channel_batch_norm_equals_batch_norm_over_dim_one() {
        let x = Tensor::rand(-1f32, 2f32, (6, 3, 4), &Device::Cpu).unwrap();
        let run = |per_channel: bool| {
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
            let bn = crate::batch_norm::batch_norm1d(3, vb).unwrap();
            {
                let data = varmap.data().lock().unwrap();
                data["weight"]
                    .set(&Tensor::new(&[0.5f32, 2.0, -1.0], &Device::Cpu).unwrap())
                    .unwrap();
                data["bias"]
                    .set(&Tensor::new(&[0.1f32, 0.0, 0.3], &Device::Cpu).unwrap())
                    .unwrap();
            }
            let y = if per_channel {
                let cols: Vec<Tensor> = (0..3)
                    .map(|c| x.narrow(1, c, 1).unwrap().squeeze(1).unwrap())
                    .collect();
                let ys = batch_norm_train_channels(&bn, &cols).unwrap();
                Tensor::stack(&ys, 1).unwrap()
            } else {
                bn.forward_t(&x, true).unwrap()
            };
            let data = varmap.data().lock().unwrap();
            let stats = |k: &str| data[k].as_tensor().to_vec1::<f32>().unwrap();
            (
                y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                stats("running_mean"),
                stats("running_var"),
            )
        };
        let (a, b) = (run(true), run(false));
        for (u, v) in
            a.0.iter()
                .zip(&b.0)
                .chain(a.1.iter().zip(&b.1))
                .chain(a.2.iter().zip(&b.2))
        {
            assert!((u - v).abs() < 1e-5, "{u} vs {v}");
        }
    }

    #[test]
    fn dropout_zeroes_about_p_and_scales_the_rest() {
        let x = Tensor::ones(10_000, DType::F32, &Device::Cpu).unwrap();
        let mut rng = TrainRng::new(3);
        let y = dropout(&x, 0.1, &mut rng)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let zeros = y.iter().filter(|&&v| v == 0.0).count();
        assert!((800..1200).contains(&zeros), "{zeros}");
        assert!(y.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-6));
        let again = dropout(&x, 0.1, &mut TrainRng::new(3))
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(y, again);
    }

    #[test]
    fn adam_matches_the_pytorch_update_on_a_quadratic() {
        // minimise (w − 3)² from w = 0 with lr 0.1: reference values from torch.optim.Adam's
        // formulas evaluated by hand in f64 below.
        let var = Var::new(&[0f32], &Device::Cpu).unwrap();
        let mut adam = Adam::new(vec![("w".into(), var.clone())], 0.1).unwrap();
        let (mut w, mut m, mut v) = (0f64, 0f64, 0f64);
        for t in 1..=5 {
            let loss = (var.as_tensor() - 3.0)
                .unwrap()
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap();
            adam.step(&loss.backward().unwrap()).unwrap();
            let g = 2.0 * (w - 3.0);
            m = 0.9 * m + 0.1 * g;
            v = 0.999 * v + 0.001 * g * g;
            let denom = v.sqrt() / (1.0 - 0.999f64.powi(t)).sqrt() + 1e-8;
            w -= 0.1 / (1.0 - 0.9f64.powi(t)) * m / denom;
        }
        let got = var.as_tensor().to_vec1::<f32>().unwrap()[0];
        assert!((f64::from(got) - w).abs() < 1e-5, "{got} vs {w}");
    }

    #[test]
    fn initialisation_is_seeded_and_follows_pytorch_bounds() {
        let a = Trainer::new(ModelKind::Seq2Seq, 7, TrainConfig::default(), None).unwrap();
        let b = Trainer::new(ModelKind::Seq2Seq, 7, TrainConfig::default(), None).unwrap();
        let wa = a.weights().unwrap();
        let wb = b.weights().unwrap();
        for (k, t) in &wa.tensors {
            let x = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let y = wb.tensors[k]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert_eq!(x, y, "{k}");
        }
        let w = wa.tensors["encoder.highway.0.weight"]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let bound = 1.0 / 26f32.sqrt();
        assert!(w.iter().all(|v| v.abs() <= bound));
        assert!(w.iter().any(|v| v.abs() > 0.9 * bound));
        let g = wa.tensors["decoder.rnn.weight_hh_l0"]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(g.iter().all(|v| v.abs() <= 1.0 / 150f32.sqrt()));
        assert!(Trainer::new(ModelKind::Context, 1, TrainConfig::default(), None).is_err());
        assert!(Trainer::new(ModelKind::Words, 1, TrainConfig::default(), None).is_err());
    }
}
