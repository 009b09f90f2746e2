//! The decoder of spec §6.1 (the 2·150 head, without word attention) over a whole batch as one
//! candle operation with a hand-written backward, for training on the CPU.
//!
//! Candle's autograd over [`Decoder::forward`] records a few dozen small operations per step —
//! the GRU cell, the attention's products and softmax, the concatenation and the output layer —
//! for 30 steps (10 warm-up, 20 generated), each one a pass over a (B, ·) tensor forward and one or
//! more backward. Here each step is a few packed products ([`crate::kernels`]) and vectorised
//! loops over buffers allocated once: the GRU gates of [`crate::kernels::gru_train_update`], the
//! attention of [`crate::kernels::attention_train_forward`]. The forward keeps the gates, states,
//! attention weights and the output layer's inputs; the backward runs the steps in reverse
//! (backpropagation through time, the generated pose of each step feeding the next step's input)
//! and forms the three weight gradients as products over all the steps at once at the end.
//!
//! The rows (independent sequences) are cut into the blocks of [`crate::gru_train::row_blocks`],
//! which the rayon threads share; results do not depend on the number of threads.
//!
//! Inputs: the projected keys (B, T, H) of [`crate::attention::Attention::keys`], the initial state
//! h0 (B, H) of [`Decoder::initial_hidden`] and the decoder's weights as one flat tensor
//! [W_ih | b_ih], [W_hh | b_hh], [W_out | b_out] (each row-major, a bias column appended). The
//! previous poses (P, B, 45) are data, a constant of the operation. Output: the generated poses
//! (max_gen, B, 45), as [`Decoder::forward`].

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::cpu::{f32_data, storage_f32};
use crate::decoder::Decoder;
use crate::gru_train::{WeightGradient, row_blocks, split_augmented};
use crate::kernels::{
    Epilogue, PackedLinear, attention_train_backward, attention_train_forward, gru_train_backward,
    gru_train_update,
};

/// The train-mode decoder: `enc_out` (T, B, 300), `enc_hidden` (L·2, B, 150), the previous poses
/// `prev` (P, B, 45), which get no gradient → (max_gen, B, 45).
pub fn decode(
    decoder: &Decoder,
    enc_out: &Tensor,
    enc_hidden: &Tensor,
    prev: &Tensor,
) -> Result<Tensor> {
    if decoder.word_attention.is_some() {
        candle_core::bail!("the fused decoder has no word attention");
    }
    let Some(cell) = decoder.rnn.cell(0, false) else {
        candle_core::bail!("the decoder GRU has no layer");
    };
    let Some(out_bias) = decoder.linear.bias() else {
        candle_core::bail!("the decoder's output layer has no bias");
    };
    let keys = decoder.attention.keys(enc_out)?;
    let h0 = decoder.initial_hidden(enc_hidden)?.contiguous()?;
    let (p_len, b, pose) = prev.dims3()?;
    let hidden = cell.hidden();
    let (kb, _, kh) = keys.dims3()?;
    if p_len == 0
        || kb != b
        || kh != hidden
        || h0.dims() != [b, hidden]
        || cell.weight_ih.dims() != [3 * hidden, pose]
        || decoder.linear.weight().dims() != [pose, 2 * hidden]
    {
        candle_core::bail!(
            "fused decoder: keys {:?}, h0 {:?}, previous poses {:?}, W_ih {:?} and the output layer {:?} do not fit",
            keys.dims(),
            h0.dims(),
            prev.dims(),
            cell.weight_ih.dims(),
            decoder.linear.weight().dims()
        );
    }
    let augmented = |w: &Tensor, b: &Tensor| -> Result<Tensor> {
        Tensor::cat(&[w, &b.unsqueeze(1)?], 1)?.flatten_all()
    };
    let weights = Tensor::cat(
        &[
            augmented(&cell.weight_ih, &cell.bias_ih)?,
            augmented(&cell.weight_hh, &cell.bias_hh)?,
            augmented(decoder.linear.weight(), out_bias)?,
        ],
        0,
    )?;
    keys.apply_op3(
        &h0,
        &weights,
        DecoderSequence {
            prev: prev.detach().flatten_all()?.to_vec1()?,
            p_len,
            pose,
            hidden,
            max_gen: decoder.max_gen(),
            saved: Mutex::new(None),
        },
    )
}

/// The operation; `saved` keeps each row block's forward values for the backward.
struct DecoderSequence {
    /// The previous poses (P, B, pose), time-major.
    prev: Vec<f32>,
    p_len: usize,
    pose: usize,
    hidden: usize,
    max_gen: usize,
    saved: Mutex<Option<Vec<BlockSaved>>>,
}

/// What the forward of the rows [start, end) keeps; S = P + max_gen GRU steps, G = max_gen.
struct BlockSaved {
    start: usize,
    end: usize,
    /// Each step's GRU input (S, rows, pose): the previous poses, then the last of them again,
    /// then the generated poses but the last.
    inputs: Vec<f32>,
    /// [r, z, n, W_hn h + b_hn] of each step (S, rows, 4H).
    gates: Vec<f32>,
    /// The state after each step (S, rows, H).
    states: Vec<f32>,
    /// The attention weights of each generated step (G, rows, T).
    attention: Vec<f32>,
    /// The output layer's inputs [h; c] of each generated step (G, rows, 2H).
    features: Vec<f32>,
}

/// The three weights of the flat weight tensor, unpacked.
struct Unpacked {
    w_ih: Vec<f32>,
    b_ih: Vec<f32>,
    w_hh: Vec<f32>,
    b_hh: Vec<f32>,
    w_out: Vec<f32>,
    b_out: Vec<f32>,
}

impl DecoderSequence {
    /// Sizes of the three augmented weights in the flat tensor.
    fn weight_sizes(&self) -> [usize; 3] {
        let (h, p) = (self.hidden, self.pose);
        [3 * h * (p + 1), 3 * h * (h + 1), p * (2 * h + 1)]
    }

    fn unpack(&self, flat: &[f32]) -> Result<Unpacked> {
        let [n_ih, n_hh, n_out] = self.weight_sizes();
        if flat.len() != n_ih + n_hh + n_out {
            candle_core::bail!(
                "fused decoder: {} weights, expected {}",
                flat.len(),
                n_ih + n_hh + n_out
            );
        }
        let (ih, rest) = flat.split_at(n_ih);
        let (hh, out) = rest.split_at(n_hh);
        let (w_ih, b_ih) = split_augmented(ih, self.pose);
        let (w_hh, b_hh) = split_augmented(hh, self.hidden);
        let (w_out, b_out) = split_augmented(out, 2 * self.hidden);
        Ok(Unpacked {
            w_ih,
            b_ih,
            w_hh,
            b_hh,
            w_out,
            b_out,
        })
    }
}

impl CustomOp3 for DecoderSequence {
    fn name(&self) -> &'static str {
        "decoder-sequence"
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
        let (keys, h0, flat) = (
            storage_f32(s1, l1)?,
            storage_f32(s2, l2)?,
            storage_f32(s3, l3)?,
        );
        let (b, t_len, hd) = l1.shape().dims3()?;
        let (p_len, pose, g) = (self.p_len, self.pose, self.max_gen);
        let steps = p_len + g;
        let w = self.unpack(flat)?;
        let input = PackedLinear::new(&w.w_ih, 3 * hd, pose, Some(&w.b_ih));
        let recurrent = PackedLinear::new(&w.w_hh, 3 * hd, hd, Some(&w.b_hh));
        let head = PackedLinear::new(&w.w_out, pose, 2 * hd, Some(&w.b_out));
        let prev = &self.prev;
        let blocks: Vec<(Vec<f32>, BlockSaved)> = row_blocks(b)
            .into_par_iter()
            .map(|(r0, r1)| {
                let nb = r1 - r0;
                let block_keys = &keys[r0 * t_len * hd..r1 * t_len * hd];
                let mut inputs = vec![0f32; steps * nb * pose];
                for k in 0..p_len {
                    inputs[k * nb * pose..(k + 1) * nb * pose]
                        .copy_from_slice(&prev[(k * b + r0) * pose..(k * b + r1) * pose]);
                }
                // spec §6.1 step 3: the last previous pose is the first generated step's input
                inputs.copy_within(
                    (p_len - 1) * nb * pose..p_len * nb * pose,
                    p_len * nb * pose,
                );
                let mut gi = vec![0f32; p_len * nb * 3 * hd];
                // the warm-up steps' input projections at once
                input.gemm(&inputs, p_len * nb, pose, &mut gi, 3 * hd, Epilogue::Bias);
                let mut h = h0[r0 * hd..r1 * hd].to_vec();
                let mut gh = vec![0f32; nb * 3 * hd];
                let mut gates = vec![0f32; steps * nb * 4 * hd];
                let mut states = vec![0f32; steps * nb * hd];
                let mut attention = vec![0f32; g * nb * t_len];
                let mut features = vec![0f32; g * nb * 2 * hd];
                let mut out = vec![0f32; g * nb * pose];
                for j in 0..steps {
                    if j >= p_len {
                        // a generated step's input is known only now
                        let x = &inputs[j * nb * pose..(j + 1) * nb * pose];
                        input.gemm(x, nb, pose, &mut gi[..nb * 3 * hd], 3 * hd, Epilogue::Bias);
                    }
                    let gi_j = if j < p_len {
                        &gi[j * nb * 3 * hd..(j + 1) * nb * 3 * hd]
                    } else {
                        &gi[..nb * 3 * hd]
                    };
                    recurrent.gemm(&h, nb, hd, &mut gh, 3 * hd, Epilogue::Bias);
                    gru_train_update(
                        gi_j,
                        &gh,
                        &mut h,
                        &mut gates[j * nb * 4 * hd..(j + 1) * nb * 4 * hd],
                        hd,
                    );
                    states[j * nb * hd..(j + 1) * nb * hd].copy_from_slice(&h);
                    if j < p_len {
                        continue;
                    }
                    let s = j - p_len;
                    let feat = &mut features[s * nb * 2 * hd..(s + 1) * nb * 2 * hd];
                    for (f, hr) in feat.chunks_exact_mut(2 * hd).zip(h.chunks_exact(hd)) {
                        f[..hd].copy_from_slice(hr);
                    }
                    attention_train_forward(
                        block_keys,
                        &h,
                        &mut attention[s * nb * t_len..(s + 1) * nb * t_len],
                        &mut feat[hd..],
                        2 * hd,
                        t_len,
                        hd,
                    );
                    let y = &mut out[s * nb * pose..(s + 1) * nb * pose];
                    head.gemm(feat, nb, 2 * hd, y, pose, Epilogue::Bias);
                    if j + 1 < steps {
                        inputs[(j + 1) * nb * pose..(j + 2) * nb * pose].copy_from_slice(y);
                    }
                }
                let saved = BlockSaved {
                    start: r0,
                    end: r1,
                    inputs,
                    gates,
                    states,
                    attention,
                    features,
                };
                (out, saved)
            })
            .collect();
        let mut out = vec![0f32; g * b * pose];
        let mut saved = Vec::with_capacity(blocks.len());
        for (block_out, s) in blocks {
            let nb = s.end - s.start;
            for k in 0..g {
                out[(k * b + s.start) * pose..(k * b + s.end) * pose]
                    .copy_from_slice(&block_out[k * nb * pose..(k + 1) * nb * pose]);
            }
            saved.push(s);
        }
        *self.saved.lock().unwrap_or_else(|e| e.into_inner()) = Some(saved);
        Ok((CpuStorage::F32(out), Shape::from((g, b, pose))))
    }

    fn bwd(
        &self,
        keys: &Tensor,
        h0: &Tensor,
        weights: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, t_len, hd) = keys.dims3()?;
        let (p_len, pose, g) = (self.p_len, self.pose, self.max_gen);
        let steps = p_len + g;
        let Some(saved) = self.saved.lock().unwrap_or_else(|e| e.into_inner()).take() else {
            candle_core::bail!("fused decoder: backward without a forward")
        };
        let w = self.unpack(&f32_data(weights)?)?;
        // the products with the transposed weights: dh_prev = W_hhᵀ dgh, dx = W_ihᵀ dgi and
        // d[h; c] = W_outᵀ dy
        let recurrent_t = PackedLinear::from_transposed(&w.w_hh, hd, 3 * hd);
        let input_t = PackedLinear::from_transposed(&w.w_ih, pose, 3 * hd);
        let head_t = PackedLinear::from_transposed(&w.w_out, 2 * hd, pose);
        let (keys_v, h0_v, d_poses) = (f32_data(keys)?, f32_data(h0)?, f32_data(grad_res)?);
        let (keys_v, h0_v, d_poses) = (&*keys_v, &*h0_v, &*d_poses);
        /// dh0 and dkeys of the block's rows, its gradients of W_ih, W_hh and W_out
        type Block = (
            Vec<f32>,
            Vec<f32>,
            WeightGradient,
            WeightGradient,
            WeightGradient,
        );
        let blocks: Vec<Block> = saved
            .par_iter()
            .map(|s| {
                let (r0, r1) = (s.start, s.end);
                let nb = r1 - r0;
                let block_keys = &keys_v[r0 * t_len * hd..r1 * t_len * hd];
                let mut dkeys = vec![0f32; nb * t_len * hd];
                let mut dh = vec![0f32; nb * hd];
                let mut dx = vec![0f32; nb * pose];
                let mut dfeat = vec![0f32; nb * 2 * hd];
                let mut d_state = vec![0f32; nb * hd];
                let mut back = vec![0f32; nb * hd];
                // every step's gate gradients and the states it started from, in step order
                let mut dgi = vec![0f32; steps * nb * 3 * hd];
                let mut dgh = vec![0f32; steps * nb * 3 * hd];
                let mut h_prevs = vec![0f32; steps * nb * hd];
                // the gradient of each generated pose, what reached it from the loss and from
                // the next step's input
                let mut dys = vec![0f32; g * nb * pose];
                for j in (0..steps).rev() {
                    let state = &s.states[j * nb * hd..(j + 1) * nb * hd];
                    if j >= p_len {
                        let k = j - p_len;
                        let dy = &mut dys[k * nb * pose..(k + 1) * nb * pose];
                        let from_loss = &d_poses[(k * b + r0) * pose..(k * b + r1) * pose];
                        for ((d, l), x) in dy.iter_mut().zip(from_loss).zip(&dx) {
                            *d = l + x;
                        }
                        head_t.gemm(dy, nb, pose, &mut dfeat, 2 * hd, Epilogue::Bias);
                        for (d, f) in d_state.chunks_exact_mut(hd).zip(dfeat.chunks_exact(2 * hd)) {
                            d.copy_from_slice(&f[..hd]);
                        }
                        attention_train_backward(
                            block_keys,
                            state,
                            &s.attention[k * nb * t_len..(k + 1) * nb * t_len],
                            &dfeat[hd..],
                            2 * hd,
                            &mut d_state,
                            &mut dkeys,
                            t_len,
                            hd,
                        );
                    } else {
                        // a warm-up state reaches the loss only through the next step
                        d_state.fill(0.0);
                    }
                    let h_prev: &[f32] = if j == 0 {
                        &h0_v[r0 * hd..r1 * hd]
                    } else {
                        &s.states[(j - 1) * nb * hd..j * nb * hd]
                    };
                    h_prevs[j * nb * hd..(j + 1) * nb * hd].copy_from_slice(h_prev);
                    let dgi_j = &mut dgi[j * nb * 3 * hd..(j + 1) * nb * 3 * hd];
                    let dgh_j = &mut dgh[j * nb * 3 * hd..(j + 1) * nb * 3 * hd];
                    gru_train_backward(
                        &s.gates[j * nb * 4 * hd..(j + 1) * nb * 4 * hd],
                        h_prev,
                        &d_state,
                        &mut dh,
                        dgi_j,
                        dgh_j,
                        hd,
                    );
                    recurrent_t.gemm(dgh_j, nb, 3 * hd, &mut back, hd, Epilogue::Bias);
                    for (a, v) in dh.iter_mut().zip(&back) {
                        *a += v;
                    }
                    if j > p_len {
                        // this step's input is the pose generated one step before
                        input_t.gemm(dgi_j, nb, 3 * hd, &mut dx, pose, Epilogue::Bias);
                    }
                }
                let mut d_ih = WeightGradient::new(3 * hd, pose);
                d_ih.add(&dgi, &s.inputs, steps * nb);
                let mut d_hh = WeightGradient::new(3 * hd, hd);
                d_hh.add(&dgh, &h_prevs, steps * nb);
                let mut d_out = WeightGradient::new(pose, 2 * hd);
                d_out.add(&dys, &s.features, g * nb);
                (dh, dkeys, d_ih, d_hh, d_out)
            })
            .collect();
        let mut dh0 = vec![0f32; b * hd];
        let mut dkeys = vec![0f32; b * t_len * hd];
        let mut d_ih = WeightGradient::new(3 * hd, pose);
        let mut d_hh = WeightGradient::new(3 * hd, hd);
        let mut d_out = WeightGradient::new(pose, 2 * hd);
        // the blocks' weight gradients are summed in block order: the same for any thread count
        for (s, (block_dh, block_dkeys, block_ih, block_hh, block_out)) in saved.iter().zip(&blocks)
        {
            dh0[s.start * hd..s.end * hd].copy_from_slice(block_dh);
            dkeys[s.start * t_len * hd..s.end * t_len * hd].copy_from_slice(block_dkeys);
            d_ih.merge(block_ih);
            d_hh.merge(block_hh);
            d_out.merge(block_out);
        }
        let device = keys.device();
        let d_weights = Tensor::cat(
            &[
                d_ih.to_augmented(device)?.flatten_all()?,
                d_hh.to_augmented(device)?.flatten_all()?,
                d_out.to_augmented(device)?.flatten_all()?,
            ],
            0,
        )?;
        Ok((
            Some(Tensor::from_vec(dkeys, (b, t_len, hd), device)?),
            Some(Tensor::from_vec(dh0, (b, hd), device)?),
            Some(d_weights),
        ))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor, Var};

    use crate::generator::{Generator, Hparams, ModelKind};
    use crate::test_support::{max_rel, random};

    #[test]
    fn poses_and_gradients_equal_candle_autograd() {
        let hp = Hparams {
            kind: ModelKind::Seq2Seq,
            vocab_size: 10,
            predicted_poses: 20,
            previous_poses: 10,
        };
        let weights = Generator::random_weights(&hp, 11).unwrap();
        let varmap = candle_nn::VarMap::new();
        {
            let mut data = varmap.data().lock().unwrap();
            for (name, t) in &weights.tensors {
                if name.starts_with("decoder.") {
                    data.insert(name.clone(), Var::from_tensor(t).unwrap());
                }
            }
        }
        let vb = candle_nn::VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &Device::Cpu);
        let decoder = crate::decoder::decoder(20, false, vb.pp("decoder")).unwrap();
        // batch sizes: one block, a full and a partial one, several
        for (b, t_len, seed) in [(5, 20, 1), (50, 20, 2), (70, 7, 3)] {
            let enc_out = Var::from_tensor(&random(&[t_len, b, 300], seed, 0.6, 0.0)).unwrap();
            let enc_h = Var::from_tensor(&random(&[2, b, 150], seed + 10, 0.8, 0.0)).unwrap();
            let prev = random(&[10, b, 45], seed + 20, 0.5, 0.0);
            let loss_weights = random(&[20, b, 45], seed + 30, 1.0, 0.0);
            let fused = super::decode(&decoder, &enc_out, &enc_h, &prev).unwrap();
            let slow =
                crate::cpu::with_candle_autograd(|| decoder.forward(&enc_out, &enc_h, &prev, None))
                    .unwrap();
            assert!(max_rel(&fused, &slow) < 1e-5, "poses, batch {b}");
            let grads = |y: &Tensor| {
                (y * &loss_weights)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap()
            };
            let (g_fused, g_slow) = (grads(&fused), grads(&slow));
            let mut checked = vec![
                ("enc_out", enc_out.as_tensor()),
                ("enc_h", enc_h.as_tensor()),
            ];
            let vars = varmap.data().lock().unwrap().clone();
            let mut names: Vec<_> = vars.keys().cloned().collect();
            names.sort();
            for name in &names {
                checked.push((name.as_str(), vars[name].as_tensor()));
            }
            for (name, t) in checked {
                let (Some(a), Some(e)) = (g_fused.get(t), g_slow.get(t)) else {
                    panic!("{name}: no gradient (batch {b})");
                };
                let err = max_rel(a, e);
                assert!(err < 1e-5, "d{name}, batch {b}: {err}");
            }
        }
    }
}
