//! Training of the FineMotion generators (spec §7): PyTorch-style initialisation from a seed,
//! train-mode forward passes (BatchNorm on batch statistics with running-stat updates, active
//! Dropout), Adam exactly as `torch.optim.Adam`, the optional adversarial training with the conv
//! discriminator (spec §7.3), and a [`Trainer`] whose whole state (weights, BatchNorm running
//! statistics, Adam moments, dropout RNG, the discriminator's too) can be saved and restored so
//! that a resumed run continues bit for bit.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Module, ModuleT, VarBuilder, VarMap};
use rayon::prelude::*;
use rng::SplitMix64;

use crate::context_encoder::{ContextEncoder, WORD_DIM};
use crate::context_seq2seq::{ContextSeq2Seq, context_seq2seq};
use crate::dataset::Batch;
use crate::decoder::Decoder;
use crate::discriminator::{Discriminator, discriminator};
use crate::encoder::Encoder;
use crate::error::{ModelError, Result};
use crate::generator::{Generator, Hparams, ModelKind};
use crate::linear_bn_train::DropoutMask;
use crate::loss::{bce_with_logits, custom_loss, velocity_match_loss};
use crate::seq2seq::{AudioEncoder, Seq2Seq, seq2seq};
use crate::weights::Weights;
use crate::words_seq2seq::{WordsSeq2Seq, words_seq2seq};

/// Dropout probability of the encoders' Dropout(0.1) modules (spec §6.2, §6.3, §6.4).
pub const ENCODER_DROPOUT: f32 = 0.1;
/// Dropout between the layers of WordsSeq2Seq's two-layer encoder GRU (`dropout=0.2`, spec §6.3).
pub const GRU_LAYER_DROPOUT: f32 = 0.2;
/// WordsSeq2Seq's decoder Dropout(0.5) on [h; c; c_words] before the output layer (spec §6.1).
pub const DECODER_DROPOUT: f32 = 0.5;
/// The dropout probabilities of a train-mode forward (zero in tests that compare with eval mode).
#[derive(Debug, Clone, Copy, PartialEq)]
struct DropoutRates {
    encoder: f32,
    gru_layer: f32,
    decoder: f32,
}

impl DropoutRates {
    /// The original's rates.
    const TRAIN: Self = Self {
        encoder: ENCODER_DROPOUT,
        gru_layer: GRU_LAYER_DROPOUT,
        decoder: DECODER_DROPOUT,
    };
}

/// Adam betas of both optimisers of the adversarial training (spec §7.3: `betas=(0.5, 0.9)`).
pub const GAN_BETAS: (f64, f64) = (0.5, 0.9);

/// Inverted dropout as `torch.nn.Dropout` in train mode, with masks from a seeded generator
/// (candle's `ops::dropout` draws from an unseeded thread RNG, which would make runs irreproducible).
pub fn dropout(x: &Tensor, p: f32, rng: &mut SplitMix64) -> candle_core::Result<Tensor> {
    let mask = dropout_mask(x.elem_count(), p, rng);
    let mask: Vec<f32> = (0..mask.keep.len()).map(|k| mask.factor(k)).collect();
    x * Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?
}

/// The mask [`dropout`] draws for `n` values: value k is kept where draw k of `rng` is ≥ p, and
/// `rng` ends n draws on. Drawn in pieces on the threads, each from its place in the sequence
/// ([`SplitMix64::ahead`]), which gives the same draws as drawing them in order.
pub fn dropout_mask(n: usize, p: f32, rng: &mut SplitMix64) -> DropoutMask {
    const PIECE: usize = 1 << 16;
    let start = *rng;
    let mut keep = vec![false; n];
    keep.par_chunks_mut(PIECE)
        .enumerate()
        .for_each(|(i, piece)| {
            let mut r = start.ahead((i * PIECE) as u64);
            for k in piece {
                *k = r.next_f32() >= p;
            }
        });
    *rng = start.ahead(n as u64);
    DropoutMask {
        scale: 1.0 / (1.0 - p),
        keep,
    }
}

fn uniform(rng: &mut SplitMix64, n: usize, bound: f64) -> Vec<f32> {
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
    rng: &mut SplitMix64,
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

    /// The same optimiser with other betas (the adversarial training's (0.5, 0.9), spec §7.3).
    pub fn with_betas(mut self, (beta1, beta2): (f64, f64)) -> Self {
        self.beta1 = beta1;
        self.beta2 = beta2;
        self
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update from the gradients (parameters without a gradient are left alone).
    ///
    /// One pass over each tensor's values instead of a dozen full-size tensor operations (the
    /// 40 M-value GloVe table of WordsSeq2Seq is updated densely every step, as by torch's Adam).
    /// The loop evaluates exactly what those candle operations evaluate on f32 — a scalar
    /// product `x * c` is candle's affine x·c + 0, a division `x / c` is x·(1/c) + 0, `x + c`
    /// is x·1 + c, with the constants rounded to f32 — so the results are the same bits.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let bias1 = 1.0 - self.beta1.powi(t);
        let bias2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
        let (beta1, one_minus_beta1) = (self.beta1 as f32, (1.0 - self.beta1) as f32);
        let (beta2, one_minus_beta2) = (self.beta2 as f32, (1.0 - self.beta2) as f32);
        let inv_bias2_sqrt = (1.0 / bias2_sqrt) as f32;
        let eps = self.eps as f32;
        let step_size = (self.lr / bias1) as f32;
        let values = |t: &Tensor| -> candle_core::Result<Vec<f32>> {
            t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()
        };
        for (i, (_, var)) in self.params.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = values(g)?;
            let mut m = values(&self.exp_avg[i])?;
            let mut v = values(&self.exp_avg_sq[i])?;
            let mut p = values(var.as_tensor())?;
            for (((p, m), v), &g) in p.iter_mut().zip(&mut m).zip(&mut v).zip(&g) {
                *m = (*m * beta1 + 0.0) + (g * one_minus_beta1 + 0.0);
                *v = (*v * beta2 + 0.0) + ((g * g) * one_minus_beta2 + 0.0);
                // torch: denom = sqrt(v)/sqrt(1 − β₂ᵗ) + eps; p −= lr/(1 − β₁ᵗ) · m/denom
                let denom = (v.sqrt() * inv_bias2_sqrt + 0.0) * 1.0 + eps;
                *p -= (*m / denom) * step_size + 0.0;
            }
            let (shape, device) = (var.shape().clone(), var.device().clone());
            var.set(&Tensor::from_vec(p, shape.clone(), &device)?)?;
            self.exp_avg[i] = Tensor::from_vec(m, shape.clone(), &device)?;
            self.exp_avg_sq[i] = Tensor::from_vec(v, shape, &device)?;
        }
        Ok(())
    }
}

impl Encoder {
    /// Train-mode forward of the MFCC encoder (spec §6.3, §6.4): [the context GRU over each frame's
    /// 61 context frames], highway, bi-GRU with Dropout(0.2) between its layers (WordsSeq2Seq's
    /// two layers), Dropout(0.1) on the output and on h_n.
    pub fn forward_train(
        &self,
        x: &Tensor,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        self.forward_train_with(x, &DropoutRates::TRAIN, rng)
    }

    fn forward_train_with(
        &self,
        x: &Tensor,
        rates: &DropoutRates,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let frames = match &self.context_gru {
            Some(cg) => {
                let (t, b, c, f) = x.dims4()?;
                // one (T·B, 26) slice per context position of the untracked input, rows t·B + b
                let seq = x
                    .reshape((t * b, c, f))?
                    .transpose(0, 1)?
                    .contiguous()?
                    .detach();
                let cell = cg.cell(0, false).ok_or_else(|| {
                    candle_core::Error::Msg("the context GRU has no layer".into())
                })?;
                let cols = (0..c)
                    .map(|i| seq.get(i))
                    .collect::<candle_core::Result<Vec<_>>>()?;
                // the output at context step 60 is the final state
                context_gru_last(cell, &cols)?.reshape((t, b, f))?
            }
            None => x.clone(),
        };
        let hw = self
            .highway2
            .forward(&self.highway0.forward(&frames)?.relu()?)?
            .relu()?;
        let (out, hn) = if self.rnn.num_layers() == 1 {
            self.rnn.forward(&hw)?
        } else {
            gru_forward_train(&self.rnn, &hw, rates.gru_layer, rng)?
        };
        Ok((
            dropout(&out, rates.encoder, rng)?,
            dropout(&hn, rates.encoder, rng)?,
        ))
    }
}

/// The state of a GRU run from zero over the context positions, after the last: `cols` holds
/// each position's input (N, I), rows in the same order. On the CPU this is one fused recurrence
/// with its own backward ([`crate::gru_train`]); elsewhere candle's steps.
fn context_gru_last(cell: &crate::gru::GruCell, cols: &[Tensor]) -> candle_core::Result<Tensor> {
    let Some(first) = cols.first() else {
        candle_core::bail!("the context GRU needs at least one position");
    };
    if crate::cpu::fused_training(first) {
        return crate::gru_train::last_state_from_zero(cell, &Tensor::stack(cols, 0)?);
    }
    let mut h = Tensor::zeros(
        (first.dim(0)?, cell.hidden()),
        first.dtype(),
        first.device(),
    )?;
    for col in cols {
        h = cell.step(col, &h)?;
    }
    Ok(h)
}

/// A multi-layer bidirectional GRU in train mode: as `torch.nn.GRU(dropout=p)`, the output of
/// every layer but the last goes through Dropout(p) before it feeds the next layer; h_n is the
/// layers' final states, undropped, ordered [l0 fwd, l0 bwd, l1 fwd, …].
fn gru_forward_train(
    gru: &crate::gru::Gru,
    x: &Tensor,
    p: f32,
    rng: &mut SplitMix64,
) -> candle_core::Result<(Tensor, Tensor)> {
    let (t_len, b, _) = x.dims3()?;
    let h0 = Tensor::zeros((b, gru.hidden()), x.dtype(), x.device())?;
    let mut input = x.clone();
    let mut finals = Vec::new();
    for layer in 0..gru.num_layers() {
        if layer > 0 {
            input = dropout(&input, p, rng)?;
        }
        let mut outs = Vec::with_capacity(2);
        for reverse in [false, true] {
            let Some(cell) = gru.cell(layer, reverse) else {
                continue;
            };
            let states = cell.run(&input, &h0, reverse)?;
            finals.push(states.get(if reverse { 0 } else { t_len - 1 })?);
            outs.push(states);
        }
        input = Tensor::cat(&outs, 2)?;
    }
    Ok((input, Tensor::stack(&finals, 0)?))
}

impl Decoder {
    /// Train-mode forward of the decoder without word attention (spec §6.1; it has no dropout, so
    /// this is the eval forward): on the CPU one fused operation with its own backward
    /// ([`crate::decoder_train`]), elsewhere [`Decoder::forward`]'s candle steps.
    pub fn forward_train(
        &self,
        enc_out: &Tensor,
        enc_hidden: &Tensor,
        prev: &Tensor,
    ) -> candle_core::Result<Tensor> {
        if crate::cpu::fused_training(enc_out) && self.word_attention.is_none() && !prev.track_op()
        {
            return crate::decoder_train::decode(self, enc_out, enc_hidden, prev);
        }
        self.forward(enc_out, enc_hidden, prev, None)
    }

    /// Train-mode forward of WordsSeq2Seq's decoder (spec §6.1): the steps of the eval forward
    /// ([`Decoder::forward`], which is tuned for inference and has no dropout) with the
    /// Dropout(0.5) on [h; c; c_words] before the output layer. An empty word sequence gives a zero
    /// word context, as the eval forward (the original fails on it, spec §3.3).
    pub fn forward_train_with_words(
        &self,
        enc_out: &Tensor,
        enc_hidden: &Tensor,
        prev: &Tensor,
        words: Option<&Tensor>,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        self.forward_train_words_with(enc_out, enc_hidden, prev, words, DECODER_DROPOUT, rng)
    }

    fn forward_train_words_with(
        &self,
        enc_out: &Tensor,
        enc_hidden: &Tensor,
        prev: &Tensor,
        words: Option<&Tensor>,
        rate: f32,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        let Some(word_attention) = &self.word_attention else {
            candle_core::bail!("this decoder has no word attention");
        };
        let cell = self
            .rnn
            .cell(0, false)
            .ok_or_else(|| candle_core::Error::Msg("the decoder GRU has no layer".into()))?;
        let keys = self.attention.keys(enc_out)?;
        let word_keys = words.map(|w| word_attention.keys(w)).transpose()?;
        let mut h = self.initial_hidden(enc_hidden)?;
        let p_len = prev.dim(0)?;
        for k in 0..p_len {
            h = cell.step(&prev.get(k)?, &h)?;
        }
        // spec §6.1 step 3: the last previous pose is fed again as the first input
        let mut y = prev.get(p_len - 1)?;
        let mut ys = Vec::with_capacity(self.max_gen());
        for _ in 0..self.max_gen() {
            h = cell.step(&y, &h)?;
            let c = self.attention.context(&keys, &h)?;
            let cw = match &word_keys {
                Some(wk) => word_attention.context(wk, &h)?,
                None => h.zeros_like()?,
            };
            let features = dropout(&Tensor::cat(&[&h, &c, &cw], 1)?, rate, rng)?;
            y = self.linear.forward(&features)?;
            ys.push(y.clone());
        }
        Tensor::stack(&ys, 0)
    }
}

impl WordsSeq2Seq {
    /// Train-mode forward: x (T, B, 26) or (T, B, 61, 26), previous poses p, word ids w (L, B) →
    /// poses. The GloVe-initialised embedding and the word encoder are trained too (spec §3.2,
    /// §6.3); the word encoder has no dropout.
    pub fn forward_train(
        &self,
        x: &Tensor,
        p: &Tensor,
        w: &Tensor,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        self.forward_train_with(x, p, w, &DropoutRates::TRAIN, rng)
    }

    fn forward_train_with(
        &self,
        x: &Tensor,
        p: &Tensor,
        w: &Tensor,
        rates: &DropoutRates,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        let words = if w.dim(0)? == 0 {
            None
        } else {
            let (out, _) = self.word_encoder.forward(&self.word_embedder.forward(w)?)?;
            Some(out)
        };
        let (out, hn) = self.encoder.forward_train_with(x, rates, rng)?;
        self.decoder
            .forward_train_words_with(&out, &hn, p, words.as_ref(), rates.decoder, rng)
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
    let n = channels.first().map_or(1, Tensor::elem_count);
    update_running_stats(bn, &Tensor::stack(&means, 0)?, &Tensor::stack(&vars, 0)?, n)?;
    Ok(out)
}

/// PyTorch's update of a BatchNorm's running statistics from one batch: the batch mean and biased
/// variance per channel over `n` values each; the running variance takes the unbiased one.
fn update_running_stats(
    bn: &crate::batch_norm::BatchNorm1d,
    mean: &Tensor,
    var: &Tensor,
    n: usize,
) -> candle_core::Result<()> {
    let inner = bn.inner();
    let (n, m) = (n as f64, inner.momentum());
    let running_mean = Var::from_tensor(inner.running_mean())?;
    let running_var = Var::from_tensor(inner.running_var())?;
    running_mean.set(&((running_mean.as_tensor().detach() * (1.0 - m))? + (mean * m)?)?)?;
    running_var
        .set(&((running_var.as_tensor().detach() * (1.0 - m))? + (var * (m * n / (n - 1.0)))?)?)?;
    Ok(())
}

/// The context encoder's highway and context GRU with the fused training operations: x (C, N,
/// 26) positions-major → the GRU's state after the last position (N, H).
fn context_branch_fused(
    encoder: &ContextEncoder,
    x: &Tensor,
    rng: &mut SplitMix64,
) -> candle_core::Result<Tensor> {
    let n = x.dim(1)?;
    let mut h = x.clone();
    for layer in &encoder.context_highway {
        let inner = layer.batch_norm.inner();
        let Some((gamma, beta)) = inner.weight_and_bias() else {
            candle_core::bail!("the BatchNorm layer has no affine parameters");
        };
        let Some(bias) = layer.linear.bias() else {
            candle_core::bail!("the highway Linear layer has no bias");
        };
        // the dropout after the block, drawn as `dropout` would draw it, applied inside
        let (c, rows, _) = h.dims3()?;
        let mask = dropout_mask(
            c * rows * layer.linear.weight().dim(0)?,
            ENCODER_DROPOUT,
            rng,
        );
        let (y, stats) = crate::linear_bn_train::linear_bn_relu(
            &h,
            layer.linear.weight(),
            bias,
            gamma,
            beta,
            inner.eps(),
            Some(mask),
        )?;
        let Some((means, vars)) = stats.lock().unwrap_or_else(|e| e.into_inner()).take() else {
            candle_core::bail!("the fused highway returned no batch statistics");
        };
        let o = y.dim(2)?;
        update_running_stats(
            &layer.batch_norm,
            &Tensor::new(means, x.device())?,
            &Tensor::new(vars, x.device())?,
            n * o,
        )?;
        h = y;
    }
    let cell = encoder
        .context_gru
        .cell(0, false)
        .ok_or_else(|| candle_core::Error::Msg("the context GRU has no layer".into()))?;
    crate::gru_train::last_state_from_zero(cell, &h)
}

impl ContextEncoder {
    /// [`ContextEncoder::forward_train`]'s highway and context GRU from candle's operations, one
    /// context position at a time: x (C, N, 26) → the GRU's state after the last position.
    fn context_branch_candle(
        &self,
        x: &Tensor,
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        let c = x.dim(0)?;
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
        context_gru_last(cell, &cols)
    }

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
        rng: &mut SplitMix64,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let (t, b, c, f) = x.dims4()?;
        // split the (untracked) input into its 61 positions, (T·B, 26) each, rows t·B + b
        let x = x
            .reshape((t * b, c, f))?
            .transpose(0, 1)?
            .contiguous()?
            .detach();
        let h = if crate::cpu::fused_training(&x) {
            context_branch_fused(self, &x, rng)?
        } else {
            self.context_branch_candle(&x, rng)?
        };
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
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        let (out, hn) = match &self.encoder {
            AudioEncoder::Frames(e) => e.forward_train(x, rng)?,
            AudioEncoder::Context(e) => e.forward_train(x, None, rng)?,
        };
        self.decoder.forward_train(&out, &hn, p)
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
        rng: &mut SplitMix64,
    ) -> candle_core::Result<Tensor> {
        let words = self.words_last_slot(w)?;
        let (out, hn) = self.encoder.forward_train(x, Some(&words), rng)?;
        self.decoder.forward_train(&out, &hn, p)
    }
}

/// The generator being trained.
enum TrainModel {
    Audio(Seq2Seq),
    Context(ContextSeq2Seq),
    Words(WordsSeq2Seq),
}

impl TrainModel {
    /// Train-mode forward of a batch → poses (T, B, 45).
    fn forward_train(&self, batch: &Batch, rng: &mut SplitMix64) -> Result<Tensor> {
        let words = || {
            batch
                .w
                .as_ref()
                .ok_or_else(|| ModelError::Input("a text model's batch needs word ids".into()))
        };
        Ok(match self {
            TrainModel::Audio(m) => m.forward_train(&batch.x, &batch.p, rng)?,
            TrainModel::Context(m) => m.forward_train(&batch.x, &batch.p, words()?, rng)?,
            TrainModel::Words(m) => m.forward_train(&batch.x, &batch.p, words()?, rng)?,
        })
    }
}

/// Keep freed memory in the process instead of returning it to the system at once. A training step
/// allocates and frees the same large buffers (gates, states, gradients: 10–40 MB each) every time;
/// glibc hands blocks above its mmap threshold (at most 32 MiB) back to the kernel when they are
/// freed, so each step page-faults them in again (docs/training.md#speed has what that cost).
/// This serves every block from the heap (no mmap) and keeps up to 1 GiB of
/// freed memory for reuse. `gesturegen features` and `generate` use it too, for their blocks of
/// samples and features.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; call it before other threads allocate.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

pub use crate::generator::DEFAULT_CHUNK;

/// Loss weights, learning rate and adversarial weight of a run (spec §7.2, §7.3, §7.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// Weight of the velocity term (`--alpha`, 0.01).
    pub alpha: f64,
    /// Weight of the time-L2 reward (`--beta`, 1.0).
    pub beta: f64,
    /// Weight of the velocity-match term ([`velocity_match_loss`], `--velocity-match`; not in the
    /// original, 0 leaves it out so the loss is the original's).
    pub velocity_match: f64,
    /// Adam learning rate (1e-3).
    pub lr: f64,
    /// `--adversarial WEIGHT`: train against the conv discriminator with this weight on the
    /// generator's adversarial loss (the original's `adv=0.01`); `None` for plain training.
    pub adversarial: Option<f64>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            alpha: crate::loss::DEFAULT_ALPHA,
            beta: crate::loss::DEFAULT_BETA,
            velocity_match: 0.0,
            lr: 1e-3,
            adversarial: None,
        }
    }
}

impl TrainConfig {
    /// The generator's loss of a prediction: `custom_loss` (spec §7.2), plus the velocity-match
    /// term when its weight is not 0.
    pub fn loss(&self, output: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
        let loss = custom_loss(output, target, self.alpha, self.beta)?;
        if self.velocity_match == 0.0 {
            return Ok(loss);
        }
        loss + (velocity_match_loss(output, target)? * self.velocity_match)?
    }
}

/// The losses of one training step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLosses {
    /// The generator's `custom_loss` (spec §7.2), comparable with the validation loss.
    pub loss: f32,
    /// Adversarial training only: the generator's BCEWithLogits(D(pred), 1) and the
    /// discriminator's [BCE(D(real), 1) + BCE(D(pred), 0)] / 2 (spec §7.3).
    pub adversarial: Option<(f32, f32)>,
}

/// The discriminator of an adversarial run with its own optimiser (spec §6.5, §7.3).
struct Adversary {
    varmap: VarMap,
    model: Discriminator,
    adam: Adam,
    weight: f64,
}

/// Eval-mode loss (spec §7.2, as the original's validation step) and prediction (T, B, 45).
pub fn evaluate(
    generator: &Generator,
    batch: &Batch,
    config: &TrainConfig,
) -> Result<(f32, Tensor)> {
    let o = generator.forward(&batch.x, &batch.p, batch.w.as_ref(), None)?;
    let loss = config.loss(&o, &batch.y)?;
    Ok((loss.to_scalar::<f32>()?, o))
}

/// Name prefixes of the optimiser moments in [`Trainer::state_tensors`].
const EXP_AVG: &str = "adam.exp_avg.";
const EXP_AVG_SQ: &str = "adam.exp_avg_sq.";
const PARAM: &str = "param.";
/// Prefix of the discriminator's part of the training state (before the three above).
const DISC: &str = "discriminator.";

/// The model kinds `--adversarial` trains: the audio-only generators (the original's
/// `seq2seq_gan` branch used the centre-frame one).
pub const ADVERSARIAL_KINDS: [ModelKind; 2] = [ModelKind::Seq2Seq, ModelKind::Seq2SeqContext];

/// The trainable variables of `varmap` (not the BatchNorm running statistics), in name order.
fn trainable(varmap: &VarMap) -> Vec<(String, Var)> {
    let data = varmap.data().lock().unwrap_or_else(|e| e.into_inner());
    let mut params: Vec<(String, Var)> = data
        .iter()
        .filter(|(k, _)| !k.ends_with("running_mean") && !k.ends_with("running_var"))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    params.sort_by(|a, b| a.0.cmp(&b.0));
    params
}

/// Copies of every variable of `varmap` by name.
fn copies(varmap: &VarMap) -> candle_core::Result<HashMap<String, Tensor>> {
    let data = varmap.data().lock().unwrap_or_else(|e| e.into_inner());
    data.iter()
        .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
        .collect()
}

/// Add `varmap`'s weights and `adam`'s moments to a training state under `prefix`.
fn save_part(
    out: &mut HashMap<String, Tensor>,
    prefix: &str,
    varmap: &VarMap,
    adam: &Adam,
) -> Result<()> {
    for (k, v) in copies(varmap)? {
        out.insert(format!("{prefix}{PARAM}{k}"), v);
    }
    for (i, (name, _)) in adam.params.iter().enumerate() {
        out.insert(format!("{prefix}{EXP_AVG}{name}"), adam.exp_avg[i].copy()?);
        out.insert(
            format!("{prefix}{EXP_AVG_SQ}{name}"),
            adam.exp_avg_sq[i].copy()?,
        );
    }
    Ok(())
}

/// Set `varmap`'s weights and `adam`'s moments from a training state saved by [`save_part`].
fn restore_part(
    tensors: &HashMap<String, Tensor>,
    prefix: &str,
    varmap: &VarMap,
    adam: &mut Adam,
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
        let data = varmap.data().lock().unwrap_or_else(|e| e.into_inner());
        for (name, var) in data.iter() {
            var.set(&take(format!("{prefix}{PARAM}{name}"), var.as_tensor())?)?;
        }
    }
    for i in 0..adam.params.len() {
        let name = adam.params[i].0.clone();
        adam.exp_avg[i] = take(format!("{prefix}{EXP_AVG}{name}"), &adam.exp_avg[i])?;
        adam.exp_avg_sq[i] = take(format!("{prefix}{EXP_AVG_SQ}{name}"), &adam.exp_avg_sq[i])?;
    }
    Ok(())
}

/// A generator being trained, with its optimiser and dropout RNG.
pub struct Trainer {
    varmap: VarMap,
    model: TrainModel,
    adam: Adam,
    rng: SplitMix64,
    hparams: Hparams,
    config: TrainConfig,
    adversary: Option<Adversary>,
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
    /// A fresh model of `kind` initialised from `seed`; the text models also need their initial
    /// embedding table (rows × 100, row-major): ContextSeq2Seq `<PAD>`, `<UNK>`, the GloVe
    /// vectors; WordsSeq2Seq the GloVe vectors alone (spec §3.2). With `config.adversarial` the
    /// discriminator is initialised after the generator from the same generator of random numbers.
    pub fn new(
        kind: ModelKind,
        seed: u64,
        config: TrainConfig,
        embedding: Option<&[f32]>,
    ) -> Result<Self> {
        Self::with_chunk(kind, seed, config, embedding, DEFAULT_CHUNK)
    }

    /// [`Trainer::new`] for a decoder that generates `predicted_poses` poses per chunk (the
    /// original's 20, [`DEFAULT_CHUNK`]; fewer for a lower live latency), from the 10 previous
    /// ones. At least 2: the loss's velocity terms need two frames.
    pub fn with_chunk(
        kind: ModelKind,
        seed: u64,
        config: TrainConfig,
        embedding: Option<&[f32]>,
        predicted_poses: usize,
    ) -> Result<Self> {
        if predicted_poses < 2 {
            return Err(ModelError::Input(format!(
                "a chunk of {predicted_poses} poses: the decoder must generate at least 2 poses per chunk"
            )));
        }
        if config.adversarial.is_some() && !ADVERSARIAL_KINDS.contains(&kind) {
            return Err(ModelError::Kind(format!(
                "adversarial training is implemented for the audio-only generators (seq2seq, seq2seq-context), as the original's seq2seq_gan branch; not for {kind}"
            )));
        }
        let vocab_size = match (kind.uses_words(), embedding) {
            (false, _) => 0,
            (true, Some(table)) if !table.is_empty() && table.len() % WORD_DIM == 0 => {
                table.len() / WORD_DIM
            }
            (true, _) => {
                return Err(ModelError::Input(format!(
                    "the {kind} model needs its initial embedding table (rows × {WORD_DIM} values)"
                )));
            }
        };
        let hparams = Hparams {
            kind,
            vocab_size,
            predicted_poses,
            previous_poses: 10,
        };
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let p = hparams.predicted_poses;
        let model = match kind {
            ModelKind::Context => TrainModel::Context(context_seq2seq(vocab_size, p, vb)?),
            ModelKind::Seq2Seq | ModelKind::Seq2SeqContext => {
                TrainModel::Audio(seq2seq(kind == ModelKind::Seq2SeqContext, p, vb)?)
            }
            ModelKind::Words | ModelKind::WordsContext => TrainModel::Words(words_seq2seq(
                vocab_size,
                kind == ModelKind::WordsContext,
                p,
                vb,
            )?),
        };
        let mut rng = SplitMix64::new(seed);
        init_like_pytorch(&varmap, &mut rng, embedding)?;
        let mut adam = Adam::new(trainable(&varmap), config.lr)?;
        let adversary = match config.adversarial {
            Some(weight) => {
                adam = adam.with_betas(GAN_BETAS);
                let varmap = VarMap::new();
                let model =
                    discriminator(VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu))?;
                init_like_pytorch(&varmap, &mut rng, None)?;
                let adam = Adam::new(trainable(&varmap), config.lr)?.with_betas(GAN_BETAS);
                Some(Adversary {
                    varmap,
                    model,
                    adam,
                    weight,
                })
            }
            None => None,
        };
        Ok(Self {
            varmap,
            model,
            adam,
            rng,
            hparams,
            config,
            adversary,
        })
    }

    /// Start from trained generator weights (a bundle's, by state_dict name) instead of the
    /// random initialisation: every variable of the model must be there with its shape; the
    /// optimiser's moments stay at zero. Tensors the model does not have are refused (another
    /// model), except BatchNorm's `num_batches_tracked` counters, which training does not keep.
    pub fn start_from(&mut self, weights: &Weights) -> Result<()> {
        let data = self.varmap.data().lock().unwrap_or_else(|e| e.into_inner());
        let what = weights.path.display();
        for (name, var) in data.iter() {
            let t = weights.tensors.get(name).ok_or_else(|| {
                ModelError::Input(format!(
                    "{what}: no tensor `{name}`, which the {} model has",
                    self.hparams.kind
                ))
            })?;
            if t.dims() != var.as_tensor().dims() {
                return Err(ModelError::Input(format!(
                    "{what}: `{name}` has shape {:?}, the {} model's has {:?}",
                    t.dims(),
                    self.hparams.kind,
                    var.as_tensor().dims()
                )));
            }
            var.set(&t.to_dtype(DType::F32)?.to_device(&Device::Cpu)?)?;
        }
        let mut extra: Vec<&String> = weights
            .tensors
            .keys()
            .filter(|k| !data.contains_key(*k) && !k.ends_with("num_batches_tracked"))
            .collect();
        if !extra.is_empty() {
            extra.sort();
            return Err(ModelError::Input(format!(
                "{what}: holds tensors the {} model does not have ({}): weights of another model",
                self.hparams.kind,
                extra
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        Ok(())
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

    /// One training step (train mode, loss, backward, Adam); returns the batch losses.
    ///
    /// Adversarial runs do what PyTorch Lightning 0.8.5 does with two optimisers (spec §7.3): a
    /// generator step on custom_loss + w·BCEWithLogits(D(pred), 1), then a discriminator step on
    /// [BCE(D(real), 1) + BCE(D(pred'), 0)] / 2, where pred' comes from a second train-mode
    /// generator forward with the updated weights (Lightning calls `training_step` once per
    /// optimiser). The discriminator is in train mode in both (BatchNorm on the statistics of
    /// each call's batch).
    pub fn train_step(&mut self, batch: &Batch) -> Result<StepLosses> {
        let o = self.model.forward_train(batch, &mut self.rng)?;
        let loss = self.config.loss(&o, &batch.y)?;
        let Some(adv) = &mut self.adversary else {
            let grads = loss.backward()?;
            self.adam.step(&grads)?;
            return Ok(StepLosses {
                loss: loss.to_scalar::<f32>()?,
                adversarial: None,
            });
        };
        let g_adv = bce_with_logits(&adv.model.forward_t(&o, true)?, 1.0)?;
        let g_total = (&loss + (&g_adv * adv.weight)?)?;
        // the discriminator's gradients from this backward are never applied (Lightning turns
        // requires_grad off for the other optimiser's parameters)
        self.adam.step(&g_total.backward()?)?;
        let fake = self.model.forward_train(batch, &mut self.rng)?.detach();
        let real_loss = bce_with_logits(&adv.model.forward_t(&batch.y, true)?, 1.0)?;
        let fake_loss = bce_with_logits(&adv.model.forward_t(&fake, true)?, 0.0)?;
        let d_loss = ((real_loss + fake_loss)? * 0.5)?;
        adv.adam.step(&d_loss.backward()?)?;
        Ok(StepLosses {
            loss: loss.to_scalar::<f32>()?,
            adversarial: Some((g_adv.to_scalar::<f32>()?, d_loss.to_scalar::<f32>()?)),
        })
    }

    /// The loss of a batch and the gradient of every trainable generator weight by name, without
    /// an optimiser step (the dropout masks are drawn from the trainer's RNG, as in a step).
    pub fn gradients(&mut self, batch: &Batch) -> Result<(f32, Vec<(String, Tensor)>)> {
        let o = self.model.forward_train(batch, &mut self.rng)?;
        let loss = self.config.loss(&o, &batch.y)?;
        let grads = loss.backward()?;
        let named = trainable(&self.varmap)
            .into_iter()
            .filter_map(|(name, var)| grads.get(var.as_tensor()).map(|g| (name, g.clone())))
            .collect();
        Ok((loss.to_scalar::<f32>()?, named))
    }

    /// The current weights as an eval-mode generator (copies, so it takes the fast inference
    /// paths and is unaffected by later steps).
    pub fn eval_generator(&self) -> Result<Generator> {
        Generator::from_weights(&self.hparams, &self.weights()?, &Device::Cpu)
    }

    /// Copies of the current generator weights (incl. BatchNorm running statistics) by
    /// state_dict name; the discriminator is not part of them (inference does not need it).
    pub fn weights(&self) -> Result<Weights> {
        Ok(Weights {
            path: "<training>".into(),
            tensors: copies(&self.varmap)?,
        })
    }

    /// Copies of the discriminator's weights by its state_dict names (`net.0.weight`, …), for
    /// adversarial runs.
    pub fn discriminator_weights(&self) -> Result<Option<HashMap<String, Tensor>>> {
        self.adversary
            .as_ref()
            .map(|a| Ok(copies(&a.varmap)?))
            .transpose()
    }

    /// Everything a resumed run needs besides the step count and RNG state: the weights under
    /// `param.`, Adam's moments under `adam.exp_avg.` and `adam.exp_avg_sq.`, and for adversarial
    /// runs the same three for the discriminator under `discriminator.`.
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        save_part(&mut out, "", &self.varmap, &self.adam)?;
        if let Some(adv) = &self.adversary {
            save_part(&mut out, DISC, &adv.varmap, &adv.adam)?;
        }
        Ok(out)
    }

    /// The dropout RNG state and Adam's step count, saved next to [`Trainer::state_tensors`]
    /// (the discriminator steps once per generator step, so the count is the same).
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
        restore_part(tensors, "", &self.varmap, &mut self.adam)?;
        if let Some(adv) = &mut self.adversary {
            restore_part(tensors, DISC, &adv.varmap, &mut adv.adam)?;
            adv.adam.step = steps;
        }
        self.rng = SplitMix64::new(rng_state);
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
        let mut rng = SplitMix64::new(3);
        let y = dropout(&x, 0.1, &mut rng)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let zeros = y.iter().filter(|&&v| v == 0.0).count();
        assert!((800..1200).contains(&zeros), "{zeros}");
        assert!(y.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-6));
        let again = dropout(&x, 0.1, &mut SplitMix64::new(3))
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(y, again);
    }

    #[test]
    fn the_mask_drawn_in_pieces_equals_drawing_in_order() {
        let n = 200_003;
        let mut rng = SplitMix64::new(11);
        let mut serial = rng;
        let mask = dropout_mask(n, 0.2, &mut rng);
        let want: Vec<bool> = (0..n).map(|_| serial.next_f32() >= 0.2).collect();
        assert_eq!(mask.keep, want);
        assert_eq!(rng, serial);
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
    fn the_fused_adam_step_gives_the_same_bits_as_candle_tensor_operations() {
        // the reference: the update written as candle tensor operations, as before the fusion
        fn reference(
            p: &Tensor,
            g: &Tensor,
            m: &Tensor,
            v: &Tensor,
            t: i32,
            (lr, b1, b2, eps): (f64, f64, f64, f64),
        ) -> (Tensor, Tensor, Tensor) {
            let bias1 = 1.0 - b1.powi(t);
            let bias2_sqrt = (1.0 - b2.powi(t)).sqrt();
            let m = ((m * b1).unwrap() + (g * (1.0 - b1)).unwrap()).unwrap();
            let v = ((v * b2).unwrap() + (g.sqr().unwrap() * (1.0 - b2)).unwrap()).unwrap();
            let denom = ((v.sqrt().unwrap() / bias2_sqrt).unwrap() + eps).unwrap();
            let update = ((&m / denom).unwrap() * (lr / bias1)).unwrap();
            ((p - update).unwrap(), m, v)
        }
        let bits = |t: &Tensor| -> Vec<u32> {
            t.flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
                .iter()
                .map(|v| v.to_bits())
                .collect()
        };
        let mut rng = SplitMix64::new(5);
        let mut values = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|i| match i % 7 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => (rng.next_f32() - 0.5) * 10f32.powi((i % 5) as i32 - 3),
                })
                .collect()
        };
        for betas in [(0.9, 0.999), GAN_BETAS] {
            let init = values(300);
            let var = Var::from_vec(init.clone(), (20, 15), &Device::Cpu).unwrap();
            let mut adam = Adam::new(vec![("w".into(), var.clone())], 3e-3)
                .unwrap()
                .with_betas(betas);
            let mut p = Tensor::from_vec(init, (20, 15), &Device::Cpu).unwrap();
            let mut m = p.zeros_like().unwrap();
            let mut v = p.zeros_like().unwrap();
            for t in 1..=6 {
                let g = Tensor::from_vec(values(300), (20, 15), &Device::Cpu).unwrap();
                // grads of sum(w ⊙ g) are g
                let grads = (var.as_tensor() * &g)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                adam.step(&grads).unwrap();
                (p, m, v) = reference(&p, &g, &m, &v, t, (3e-3, betas.0, betas.1, 1e-8));
                assert_eq!(bits(var.as_tensor()), bits(&p), "step {t}, betas {betas:?}");
                assert_eq!(bits(&adam.exp_avg[0]), bits(&m));
                assert_eq!(bits(&adam.exp_avg_sq[0]), bits(&v));
            }
        }
    }

    /// A small batch for `kind` from `seed`: B = 20 windows, 5 word slots for ContextSeq2Seq.
    fn small_batch(kind: ModelKind, seed: u64) -> Batch {
        let mut r = SplitMix64::new(seed);
        let mut draw = |n: usize, scale: f32| -> Vec<f32> {
            (0..n).map(|_| (r.next_f32() * 2.0 - 1.0) * scale).collect()
        };
        let dev = Device::Cpu;
        let b = 20;
        let x = if kind.uses_context_windows() {
            Tensor::from_vec(draw(20 * b * 61 * 26, 3.0), (20, b, 61, 26), &dev)
        } else {
            Tensor::from_vec(draw(20 * b * 26, 3.0), (20, b, 26), &dev)
        }
        .unwrap();
        let p = Tensor::from_vec(draw(10 * b * 45, 0.5), (10, b, 45), &dev).unwrap();
        let y = Tensor::from_vec(draw(20 * b * 45, 0.5), (20, b, 45), &dev).unwrap();
        let w = (kind == ModelKind::Context).then(|| {
            let ids: Vec<u32> = (0..20 * b * 5).map(|i| (i * 7 % 30) as u32).collect();
            Tensor::from_vec(ids, (20, b, 5), &dev).unwrap()
        });
        Batch { w, x, p, y }
    }

    #[test]
    fn the_fused_training_operations_give_candles_loss_and_gradients() {
        for kind in [
            ModelKind::Seq2Seq,
            ModelKind::Seq2SeqContext,
            ModelKind::Context,
        ] {
            let table: Option<Vec<f32>> = (kind == ModelKind::Context).then(|| {
                let mut r = SplitMix64::new(9);
                (0..30 * 100).map(|_| r.next_f32() - 0.5).collect()
            });
            let make = || Trainer::new(kind, 3, TrainConfig::default(), table.as_deref()).unwrap();
            let batch = small_batch(kind, 4);
            let (mut fused, mut candle) = (make(), make());
            let (loss_f, grads_f) = fused.gradients(&batch).unwrap();
            let (loss_c, grads_c) =
                crate::cpu::with_candle_autograd(|| candle.gradients(&batch)).unwrap();
            assert!(
                (loss_f - loss_c).abs() <= 1e-5 * loss_c.abs().max(1e-3),
                "{kind}: loss {loss_f} vs {loss_c}"
            );
            assert_eq!(grads_f.len(), grads_c.len(), "{kind}");
            for ((name, gf), (name_c, gc)) in grads_f.iter().zip(&grads_c) {
                assert_eq!(name, name_c);
                let a: Vec<f32> = gf.flatten_all().unwrap().to_vec1().unwrap();
                let e: Vec<f32> = gc.flatten_all().unwrap().to_vec1().unwrap();
                // ‖fused − candle‖ / ‖candle‖ (the usual measure of a gradient check) and the
                // largest element's difference against the tensor's largest gradient. Each fused
                // operation on its own, at the shapes of this batch, equals candle to 2e-6 (the
                // GRU, against candle's f32) and 7e-7 (Linear + BatchNorm + ReLU, against f64);
                // through the whole model the two f32 computations differ
                // by up to 7e-6, except the highway BatchNorm weights (up to 6e-5 here, 1.2e-4 for
                // the largest element): their gradient sums dZ·Â over the elements that pass the
                // ReLU, and elements whose Z = γÂ + β lies within rounding of 0 pass on one side
                // and not on the other
                let norm = |v: &[f32]| v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
                let diff: Vec<f32> = a.iter().zip(&e).map(|(x, y)| x - y).collect();
                let rel = norm(&diff) / norm(&e).max(1e-30);
                let scale = e.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-12);
                let worst = diff.iter().fold(0f32, |m, d| m.max(d.abs())) / scale;
                let (rel_bound, worst_bound) =
                    if name.contains("context_highway") && name.ends_with("batch_norm.weight") {
                        (1e-4, 2e-4)
                    } else {
                        (1e-5, 3e-5)
                    };
                assert!(
                    rel <= rel_bound && worst <= worst_bound,
                    "{kind} {name}: relative error {rel:e} (largest element {worst:e})"
                );
            }
            // and a whole step (loss, gradients, Adam) leaves the same weights
            let (mut fused, mut candle) = (make(), make());
            fused.train_step(&batch).unwrap();
            crate::cpu::with_candle_autograd(|| candle.train_step(&batch)).unwrap();
            let (wf, wc) = (fused.weights().unwrap(), candle.weights().unwrap());
            for (name, t) in &wf.tensors {
                let a: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
                let e: Vec<f32> = wc.tensors[name].flatten_all().unwrap().to_vec1().unwrap();
                let err = a
                    .iter()
                    .zip(&e)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0f32, f32::max);
                // Adam's first step moves each weight by about lr = 1e-3 whatever the gradient's
                // size: a gradient within 1e-5 relative may still turn a near-zero one's sign
                assert!(
                    err <= 2e-3,
                    "{kind} {name}: weights differ by {err:e} after a step"
                );
            }
        }
    }

    #[test]
    fn a_trainer_starts_from_given_weights_and_refuses_another_models() {
        let source = Trainer::new(ModelKind::Seq2Seq, 7, TrainConfig::default(), None).unwrap();
        let mut t = Trainer::new(ModelKind::Seq2Seq, 8, TrainConfig::default(), None).unwrap();
        let want = source.weights().unwrap();
        t.start_from(&want).unwrap();
        let got = t.weights().unwrap();
        assert_eq!(got.tensors.len(), want.tensors.len());
        for (k, w) in &want.tensors {
            let x = w.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let y = got.tensors[k]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert_eq!(x, y, "{k}");
        }
        // another model's weights: the context encoder's tensors are missing
        let mut ctx =
            Trainer::new(ModelKind::Seq2SeqContext, 1, TrainConfig::default(), None).unwrap();
        let e = ctx.start_from(&want).unwrap_err().to_string();
        assert!(
            e.contains("no tensor") && e.contains("seq2seq-context"),
            "{e}"
        );
        // a tensor the model does not have
        let mut extra = want.clone();
        extra.tensors.insert(
            "discriminator.net.0.weight".into(),
            Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap(),
        );
        let e = t.start_from(&extra).unwrap_err().to_string();
        assert!(e.contains("discriminator.net.0.weight"), "{e}");
        // a tensor of the wrong shape
        let mut bad = want.clone();
        bad.tensors.insert(
            "decoder.linear.bias".into(),
            Tensor::zeros(44, DType::F32, &Device::Cpu).unwrap(),
        );
        let e = t.start_from(&bad).unwrap_err().to_string();
        assert!(
            e.contains("decoder.linear.bias") && e.contains("[44]"),
            "{e}"
        );
    }

    #[test]
    fn the_velocity_match_weight_adds_its_term_and_zero_keeps_the_original_loss() {
        let o = Tensor::new(&[[[1f32, -2.]], [[3., 0.]], [[0., 2.]]], &Device::Cpu).unwrap();
        let t = Tensor::new(&[[[0f32, 0.]], [[1., 1.]], [[1., -1.]]], &Device::Cpu).unwrap();
        let original = TrainConfig::default();
        let plain = original.loss(&o, &t).unwrap().to_scalar::<f32>().unwrap();
        let expected = custom_loss(&o, &t, original.alpha, original.beta)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(plain.to_bits(), expected.to_bits());
        let with = TrainConfig {
            velocity_match: 2.0,
            ..original
        };
        let got = with.loss(&o, &t).unwrap().to_scalar::<f32>().unwrap();
        // the velocity-match term of this example is 9/6 (loss.rs)
        assert!(
            (f64::from(got - plain) - 2.0 * 9.0 / 6.0).abs() < 1e-5,
            "{got} {plain}"
        );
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

    /// A deterministic batch of `b` windows: centre frames or context windows, previous poses,
    /// targets that depend on the audio, and WordsSeq2Seq word ids (L = 3) from a 5-word table.
    fn toy_batch(b: usize, context: bool) -> Batch {
        let mut rng = SplitMix64::new(11);
        let mut values = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.next_f32() - 0.5).collect() };
        let dev = Device::Cpu;
        let x = if context {
            Tensor::from_vec(values(20 * b * 61 * 26), (20, b, 61, 26), &dev).unwrap()
        } else {
            Tensor::from_vec(values(20 * b * 26), (20, b, 26), &dev).unwrap()
        };
        let p = Tensor::from_vec(values(10 * b * 45), (10, b, 45), &dev).unwrap();
        let y = Tensor::from_vec(values(20 * b * 45), (20, b, 45), &dev).unwrap();
        let ids: Vec<u32> = (0..3 * b).map(|i| (i * 7 % 5) as u32).collect();
        Batch {
            w: Some(Tensor::from_vec(ids, (3, b), &dev).unwrap()),
            x,
            p,
            y,
        }
    }

    fn toy_table() -> Vec<f32> {
        (0..5 * WORD_DIM)
            .map(|i| ((i * 37) % 11) as f32 / 11.0 - 0.5)
            .collect()
    }

    fn losses(trainer: &mut Trainer, batch: &Batch, steps: usize) -> Vec<StepLosses> {
        (0..steps)
            .map(|_| trainer.train_step(batch).unwrap())
            .collect()
    }

    #[test]
    fn words_seq2seq_trains_its_embedding_and_is_deterministic_under_a_seed() {
        let batch = toy_batch(3, false);
        let table = toy_table();
        let config = TrainConfig {
            lr: 3e-3,
            ..TrainConfig::default()
        };
        let mut a = Trainer::new(ModelKind::Words, 4, config, Some(&table)).unwrap();
        assert_eq!(a.hparams().vocab_size, 5);
        let la = losses(&mut a, &batch, 6);
        assert!(la[5].loss < la[0].loss, "{la:?}");
        let mut b = Trainer::new(ModelKind::Words, 4, config, Some(&table)).unwrap();
        assert_eq!(losses(&mut b, &batch, 6), la);
        let wa = a.weights().unwrap();
        // the GloVe table is fine-tuned; every generator tensor is in the bundle weights
        let trained = wa.tensors["word_embedder.weight"]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(trained.iter().zip(&table).any(|(u, v)| u != v));
        let expected = Generator::expected_shapes(a.hparams()).unwrap();
        assert_eq!(wa.tensors.len(), expected.len());
        // and they make an eval-mode generator of the same kind
        let g = a.eval_generator().unwrap();
        let (loss, pred) = evaluate(&g, &batch, &config).unwrap();
        assert!(loss.is_finite());
        assert_eq!(pred.dims(), [20, 3, 45]);

        // --with_context: the context GRU is trained along
        let mut c = Trainer::new(ModelKind::WordsContext, 4, config, Some(&table)).unwrap();
        let key = "encoder.context_gru.weight_hh_l0";
        let before = c.weights().unwrap().tensors[key]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(c.train_step(&toy_batch(2, true)).unwrap().loss.is_finite());
        let after = c.weights().unwrap().tensors[key]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_ne!(before, after);
    }

    #[test]
    fn the_words_train_forward_without_dropout_equals_the_eval_forward() {
        let table = toy_table();
        let zero = DropoutRates {
            encoder: 0.0,
            gru_layer: 0.0,
            decoder: 0.0,
        };
        for kind in [ModelKind::Words, ModelKind::WordsContext] {
            let t = Trainer::new(kind, 2, TrainConfig::default(), Some(&table)).unwrap();
            let TrainModel::Words(m) = &t.model else {
                panic!("{kind} is not trained as WordsSeq2Seq")
            };
            let batch = toy_batch(2, kind == ModelKind::WordsContext);
            let w = batch.w.as_ref().unwrap();
            let eval = m.forward(&batch.x, &batch.p, w, None).unwrap();
            let mut rng = SplitMix64::new(0);
            let train = m
                .forward_train_with(&batch.x, &batch.p, w, &zero, &mut rng)
                .unwrap();
            let diff = (train - &eval)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(diff < 1e-5, "{kind}: {diff}");
            // with the original's rates the masks change the output
            let dropped = m.forward_train(&batch.x, &batch.p, w, &mut rng).unwrap();
            let diff = (dropped - &eval)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(diff > 1e-4, "{kind}: dropout changed nothing");
        }
    }

    #[test]
    fn adversarial_steps_are_deterministic_and_resume_identically() {
        let batch = toy_batch(4, false);
        let config = TrainConfig {
            adversarial: Some(0.01),
            ..TrainConfig::default()
        };
        let mut a = Trainer::new(ModelKind::Seq2Seq, 9, config, None).unwrap();
        assert_eq!((a.adam.beta1, a.adam.beta2), GAN_BETAS);
        let la = losses(&mut a, &batch, 4);
        assert!(la.iter().all(|l| l.adversarial.is_some()), "{la:?}");
        // the discriminator learns to tell the targets from the predictions
        let d = |l: &StepLosses| l.adversarial.unwrap().1;
        assert!(d(&la[3]) < d(&la[0]), "{la:?}");
        let mut b = Trainer::new(ModelKind::Seq2Seq, 9, config, None).unwrap();
        let first = losses(&mut b, &batch, 2);
        assert_eq!(first, la[..2]);
        // save after two steps, restore into a fresh trainer, continue: the same as four at once
        let state = b.state_tensors().unwrap();
        assert!(state.contains_key("discriminator.param.net.0.weight"));
        assert!(state.contains_key("discriminator.adam.exp_avg_sq.flat.2.bias"));
        assert!(state.contains_key("discriminator.param.net.4.running_var"));
        let (rng, steps) = b.counters();
        let mut c = Trainer::new(ModelKind::Seq2Seq, 1, config, None).unwrap();
        c.restore(&state, rng, steps).unwrap();
        assert_eq!(losses(&mut c, &batch, 2), la[2..]);
        let (wa, wc) = (a.weights().unwrap(), c.weights().unwrap());
        for (k, t) in &wa.tensors {
            let u = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let v = wc.tensors[k]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert_eq!(u, v, "{k}");
        }
        let (da, dc) = (
            a.discriminator_weights().unwrap().unwrap(),
            c.discriminator_weights().unwrap().unwrap(),
        );
        for (k, t) in &da {
            let u = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let v = dc[k].flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(u, v, "{k}");
        }
        // the generator bundle holds no discriminator tensor
        assert!(wa.tensors.keys().all(|k| !k.contains("net.")));
        // a state without the discriminator part is refused by name
        let plain: HashMap<String, Tensor> = state
            .into_iter()
            .filter(|(k, _)| !k.starts_with(DISC))
            .collect();
        let err = c.restore(&plain, rng, steps).unwrap_err().to_string();
        assert!(err.contains("no tensor `discriminator.param."), "{err}");
    }

    #[test]
    fn adversarial_training_refuses_the_text_models() {
        let config = TrainConfig {
            adversarial: Some(0.01),
            ..TrainConfig::default()
        };
        let table = toy_table();
        for kind in [
            ModelKind::Context,
            ModelKind::Words,
            ModelKind::WordsContext,
        ] {
            let err = Trainer::new(kind, 0, config, Some(&table))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("audio-only generators (seq2seq, seq2seq-context)")
                    && err.contains(&format!("not for {kind}")),
                "{err}"
            );
        }
        assert!(Trainer::new(ModelKind::Seq2SeqContext, 0, config, None).is_ok());
    }
}
