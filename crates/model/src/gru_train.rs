//! A GRU over a whole sequence — input projection and recurrence — as one candle operation with a
//! hand-written backward (backpropagation through time), for training on the CPU.
//!
//! Candle's autograd over [`GruCell::step_projected`](crate::gru::GruCell::step_projected) records
//! about fifteen tensor operations per step and as many backward operations, each over the whole
//! (B, 3H) gate tensor. Here only what feeds the recurrence runs step by step: one packed matrix
//! product (W_hh h forward, W_hhᵀ dgh backward; the kernels of [`crate::kernels`]) and one
//! vectorised loop over the gates, whose values the forward keeps for the backward. The input
//! projections of all the steps, dx and both weight gradients are products over all the steps at
//! once. The rows (independent sequences) are cut into blocks ([`row_blocks`]) that the rayon
//! threads share, so results do not depend on the number of threads.
//!
//! Inputs: x (T, B, I), [W_ih | b_ih] (3H, I + 1) and [W_hh | b_hh] (3H, H + 1); the initial
//! state is a constant of the operation (no gradient: training starts every GRU from zeros).
//! Output: the states (T, B, H) in time order, as [`GruCell::run`](crate::gru::GruCell::run). The
//! maths is spec §6's (PyTorch's): gi = W_ih x + b_ih, gh = W_hh h + b_hh, r = σ(gi_r + gh_r),
//! z = σ(gi_z + gh_z), n = tanh(gi_n + r ⊙ gh_n), h' = n + z ⊙ (h − n).

use std::borrow::Cow;
use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::cpu::{f32_data, storage_f32};
use crate::gru::GruCell;
use crate::kernels::{Epilogue, PackedLinear, gru_train_backward, gru_train_update};
use crate::scratch;

/// The most rows (sequences) per block of work.
const ROWS_PER_BLOCK: usize = 128;

/// The GRU of `cell` over x (T, B, I) from the state h0 (B, H); returns the states (T, B, H) in
/// time order. h0 gets no gradient.
pub fn gru_sequence(cell: &GruCell, x: &Tensor, h0: &Tensor, reverse: bool) -> Result<Tensor> {
    let (_, b, i) = x.dims3()?;
    let hidden = cell.hidden();
    if h0.dims() != [b, hidden] || cell.weight_ih.dims() != [3 * hidden, i] {
        candle_core::bail!(
            "gru_sequence: x {:?}, h0 {:?} and W_ih {:?} do not fit",
            x.dims(),
            h0.dims(),
            cell.weight_ih.dims()
        );
    }
    let augmented = |w: &Tensor, b: &Tensor| -> Result<Tensor> {
        Tensor::cat(&[w, &b.unsqueeze(1)?], 1)?.contiguous()
    };
    let w_ih = augmented(&cell.weight_ih, &cell.bias_ih)?;
    let w_hh = augmented(&cell.weight_hh, &cell.bias_hh)?;
    x.contiguous()?.apply_op3(
        &w_ih,
        &w_hh,
        GruSequence {
            reverse,
            hidden,
            h0: h0.detach().flatten_all()?.to_vec1()?,
            input_grad: x.track_op(),
            gates: Mutex::new(None),
        },
    )
}

/// The state of the GRU of `cell` after the last step of x (T, B, I), run from zeros (the context
/// encoders' GRU over the 61 positions).
pub fn last_state_from_zero(cell: &GruCell, x: &Tensor) -> Result<Tensor> {
    let (t_len, b, _) = x.dims3()?;
    if t_len == 0 {
        candle_core::bail!("the GRU needs at least one step");
    }
    let h0 = Tensor::zeros((b, cell.hidden()), x.dtype(), x.device())?;
    gru_sequence(cell, x, &h0, false)?.get(t_len - 1)
}

/// The operation; `gates` keeps, per row block of the forward, (T, rows, 4H) = [r, z, n, gh_n]
/// for the backward (which works on the same blocks).
struct GruSequence {
    reverse: bool,
    hidden: usize,
    h0: Vec<f32>,
    /// Whether x needs its gradient (not for the encoders' untracked inputs).
    input_grad: bool,
    gates: Mutex<Option<Vec<BlockGates>>>,
}

/// The saved gates of the rows [start, end).
struct BlockGates {
    start: usize,
    end: usize,
    gates: Vec<f32>,
}

/// Row blocks [start, end) of `rows` (independent sequences), the unit of work the rayon threads
/// share in the fused training operations: as many blocks as [`ROWS_PER_BLOCK`] rows need, at least
/// two where there are more than eight rows (a batch of 50 sequences keeps two cores busy), all of
/// the same size but the last (so that the threads get equal shares). The blocks depend on `rows`
/// alone, never on the number of threads, and the operations sum their blocks' weight gradients in
/// block order: results are the same for any thread count.
pub(crate) fn row_blocks(rows: usize) -> Vec<(usize, usize)> {
    let count = rows
        .div_ceil(ROWS_PER_BLOCK)
        .max(if rows > 8 { 2 } else { 1 });
    let size = rows.div_ceil(count).max(1);
    (0..rows.div_ceil(size))
        .map(|k| (k * size, ((k + 1) * size).min(rows)))
        .collect()
}

/// The rows [r0, r1) of every step of x (T, B, I), as (T, r1 − r0, I).
fn block_rows(x: &[f32], t_len: usize, b: usize, r0: usize, r1: usize, i: usize) -> Cow<'_, [f32]> {
    if r0 == 0 && r1 == b {
        return Cow::Borrowed(&x[..t_len * b * i]);
    }
    let mut out = Vec::with_capacity(t_len * (r1 - r0) * i);
    for t in 0..t_len {
        out.extend_from_slice(&x[(t * b + r0) * i..(t * b + r1) * i]);
    }
    Cow::Owned(out)
}

/// Time index of processing step k.
fn time_of(k: usize, t_len: usize, reverse: bool) -> usize {
    if reverse { t_len - 1 - k } else { k }
}

/// W (n × k) and b (n) from the (n, k + 1) [W | b].
pub(crate) fn split_augmented(w_aug: &[f32], k: usize) -> (Vec<f32>, Vec<f32>) {
    let mut w = Vec::with_capacity(w_aug.len());
    let mut bias = Vec::new();
    for row in w_aug.chunks_exact(k + 1) {
        w.extend_from_slice(&row[..k]);
        bias.push(row[k]);
    }
    (w, bias)
}

/// Write Wᵀ (k × n) of a row-major W (n × k) to `t`: eight rows of W at a time, each column of
/// them written as eight contiguous values (2–3× faster than element by element).
fn transpose_into(w: &[f32], n: usize, k: usize, t: &mut [f32]) {
    const G: usize = 8;
    assert!(
        w.len() >= n * k && t.len() >= n * k,
        "transpose: buffers too short"
    );
    let full = n / G * G;
    for r in (0..full).step_by(G) {
        let rows: [&[f32]; G] = std::array::from_fn(|j| &w[(r + j) * k..(r + j + 1) * k]);
        for c in 0..k {
            let column = &mut t[c * n + r..c * n + r + G];
            for (v, row) in column.iter_mut().zip(&rows) {
                *v = row[c];
            }
        }
    }
    for r in full..n {
        for c in 0..k {
            t[c * n + r] = w[r * k + c];
        }
    }
}

/// The rows of a weight gradient's depth per packed product: the f32 sums inside one product run
/// over at most this many terms, the sums over products are kept in f64 (a gradient is a sum of
/// many terms of both signs, and f32 partial sums over thousands would lose digits).
const GRADIENT_ROWS: usize = 256;

/// The weight gradient Σ dᵀ · inputs (n × k) and the bias gradient Σ d (n) of a linear layer
/// with n outputs and k inputs, summed over blocks of rows.
pub(crate) struct WeightGradient {
    n: usize,
    k: usize,
    /// Σ inputsᵀ · d (k × n): the products run with the inputs as their rows (k of them,
    /// transposed from `rows` × k) and d packed from its rows as it is, no transpose.
    acc_t: Vec<f64>,
    bias: Vec<f64>,
}

impl WeightGradient {
    pub(crate) fn new(n: usize, k: usize) -> Self {
        Self {
            n,
            k,
            acc_t: vec![0f64; k * n],
            bias: vec![0f64; n],
        }
    }

    /// Add the `rows` rows of d (rows × n) and inputs (rows × k).
    pub(crate) fn add(&mut self, d: &[f32], inputs: &[f32], rows: usize) {
        let (n, k) = (self.n, self.k);
        assert!(
            d.len() >= rows * n && inputs.len() >= rows * k,
            "weight gradient: buffers too short"
        );
        let mut inputs_t = scratch::take(k * GRADIENT_ROWS.min(rows));
        let mut product = scratch::take(k * n);
        for start in (0..rows).step_by(GRADIENT_ROWS) {
            let c = GRADIENT_ROWS.min(rows - start);
            let d_c = &d[start * n..(start + c) * n];
            transpose_into(&inputs[start * k..(start + c) * k], c, k, &mut inputs_t);
            let packed = PackedLinear::from_transposed(d_c, n, c);
            packed.gemm(&inputs_t, k, c, &mut product, n, Epilogue::Bias);
            for (a, p) in self.acc_t.iter_mut().zip(&product) {
                *a += f64::from(*p);
            }
            for row in d_c.chunks_exact(n) {
                for (a, v) in self.bias.iter_mut().zip(row) {
                    *a += f64::from(*v);
                }
            }
        }
        scratch::give(inputs_t);
        scratch::give(product);
    }

    /// Add another sum of the same layer.
    pub(crate) fn merge(&mut self, other: &WeightGradient) {
        for (a, v) in self.acc_t.iter_mut().zip(&other.acc_t) {
            *a += v;
        }
        for (a, v) in self.bias.iter_mut().zip(&other.bias) {
            *a += v;
        }
    }

    /// [W | b] (n, k + 1) as a tensor.
    pub(crate) fn to_augmented(&self, device: &candle_core::Device) -> Result<Tensor> {
        let (n, k) = (self.n, self.k);
        let mut out = Vec::with_capacity(n * (k + 1));
        for (row, bias) in self.bias.iter().enumerate() {
            out.extend((0..k).map(|c| self.acc_t[c * n + row] as f32));
            out.push(*bias as f32);
        }
        Tensor::from_vec(out, (n, k + 1), device)
    }
}

impl CustomOp3 for GruSequence {
    fn name(&self) -> &'static str {
        "gru-sequence"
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
        let (x, w_ih_aug, w_hh_aug) = (
            storage_f32(s1, l1)?,
            storage_f32(s2, l2)?,
            storage_f32(s3, l3)?,
        );
        let (t_len, b, i) = l1.shape().dims3()?;
        let hd = self.hidden;
        let (w_ih, b_ih) = split_augmented(w_ih_aug, i);
        let (w_hh, b_hh) = split_augmented(w_hh_aug, hd);
        let input = PackedLinear::new(&w_ih, 3 * hd, i, Some(&b_ih));
        let recurrent = PackedLinear::new(&w_hh, 3 * hd, hd, Some(&b_hh));
        let blocks: Vec<(Vec<f32>, BlockGates)> = row_blocks(b)
            .into_par_iter()
            .map(|(r0, r1)| {
                let nb = r1 - r0;
                // the input projections of every step before the recurrence: one product over
                // the T·rows rows where they are contiguous, else a product per step (the same
                // values: a row's product does not depend on the rows beside it)
                let mut gi = scratch::take(t_len * nb * 3 * hd);
                if nb == b {
                    input.gemm(x, t_len * b, i, &mut gi, 3 * hd, Epilogue::Bias);
                } else {
                    for (t, gi_t) in gi.chunks_exact_mut(nb * 3 * hd).enumerate() {
                        let x_t = &x[(t * b + r0) * i..(t * b + r1) * i];
                        input.gemm(x_t, nb, i, gi_t, 3 * hd, Epilogue::Bias);
                    }
                }
                let mut h = self.h0[r0 * hd..r1 * hd].to_vec();
                let mut gh = vec![0f32; nb * 3 * hd];
                let mut out = scratch::take(t_len * nb * hd);
                let mut gates = scratch::take(t_len * nb * 4 * hd);
                for k in 0..t_len {
                    let t = time_of(k, t_len, self.reverse);
                    recurrent.gemm(&h, nb, hd, &mut gh, 3 * hd, Epilogue::Bias);
                    gru_train_update(
                        &gi[t * nb * 3 * hd..(t + 1) * nb * 3 * hd],
                        &gh,
                        &mut h,
                        &mut gates[t * nb * 4 * hd..(t + 1) * nb * 4 * hd],
                        hd,
                    );
                    out[t * nb * hd..(t + 1) * nb * hd].copy_from_slice(&h);
                }
                scratch::give(gi);
                let saved = BlockGates {
                    start: r0,
                    end: r1,
                    gates,
                };
                (out, saved)
            })
            .collect();
        let (outs, saved): (Vec<Vec<f32>>, Vec<BlockGates>) = blocks.into_iter().unzip();
        let out = if saved.len() == 1 {
            // one block holds every row: its states are already in (T, B, H) order
            outs.into_iter().next().unwrap_or_default()
        } else {
            let mut out = scratch::take(t_len * b * hd);
            for (block_out, s) in outs.into_iter().zip(&saved) {
                let nb = s.end - s.start;
                for t in 0..t_len {
                    out[(t * b + s.start) * hd..(t * b + s.end) * hd]
                        .copy_from_slice(&block_out[t * nb * hd..(t + 1) * nb * hd]);
                }
                scratch::give(block_out);
            }
            out
        };
        *self.gates.lock().unwrap_or_else(|e| e.into_inner()) = Some(saved);
        Ok((CpuStorage::F32(out), Shape::from((t_len, b, hd))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w_ih_aug: &Tensor,
        w_hh_aug: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (t_len, b, i) = x.dims3()?;
        let hd = self.hidden;
        let Some(saved) = self.gates.lock().unwrap_or_else(|e| e.into_inner()).take() else {
            candle_core::bail!("gru_sequence: backward without a forward")
        };
        let (w_ih, _) = split_augmented(&w_ih_aug.detach().flatten_all()?.to_vec1()?, i);
        let (w_hh, _) = split_augmented(&w_hh_aug.detach().flatten_all()?.to_vec1()?, hd);
        // dh_prev = W_hhᵀ dgh and dx = W_ihᵀ dgi: "linear layers" with the transposed weights
        let recurrent_t = PackedLinear::from_transposed(&w_hh, hd, 3 * hd);
        let input_t = PackedLinear::from_transposed(&w_ih, i, 3 * hd);
        let (states, x_v, d_states) = (f32_data(res)?, f32_data(x)?, f32_data(grad_res)?);
        let (states, x_v, d_states) = (&*states, &*x_v, &*d_states);
        let (reverse, h0, input_grad) = (self.reverse, &self.h0, self.input_grad);
        /// rows, dx, and the block's weight gradients of W_ih and W_hh
        type Block = (usize, usize, Vec<f32>, WeightGradient, WeightGradient);
        let blocks: Vec<Block> = saved
            .par_iter()
            .map(|s| {
                let (r0, r1, gates) = (s.start, s.end, &s.gates);
                let nb = r1 - r0;
                let mut dh = vec![0f32; nb * hd];
                // every step's gate gradients and the states it started from, in time order
                let mut dgi = scratch::take(t_len * nb * 3 * hd);
                let mut dgh = scratch::take(t_len * nb * 3 * hd);
                let mut h_prevs = scratch::take(t_len * nb * hd);
                let mut back = vec![0f32; nb * hd];
                for k in (0..t_len).rev() {
                    let t = time_of(k, t_len, reverse);
                    // the states this step started from, rows r0..r1 (contiguous)
                    let h_prev: &[f32] = if k == 0 {
                        &h0[r0 * hd..r1 * hd]
                    } else {
                        let tp = time_of(k - 1, t_len, reverse);
                        &states[(tp * b + r0) * hd..(tp * b + r1) * hd]
                    };
                    h_prevs[t * nb * hd..(t + 1) * nb * hd].copy_from_slice(h_prev);
                    let dgh_t = &mut dgh[t * nb * 3 * hd..(t + 1) * nb * 3 * hd];
                    gru_train_backward(
                        &gates[t * nb * 4 * hd..(t + 1) * nb * 4 * hd],
                        h_prev,
                        &d_states[(t * b + r0) * hd..(t * b + r1) * hd],
                        &mut dh,
                        &mut dgi[t * nb * 3 * hd..(t + 1) * nb * 3 * hd],
                        dgh_t,
                        hd,
                    );
                    recurrent_t.gemm(dgh_t, nb, 3 * hd, &mut back, hd, Epilogue::Bias);
                    for (a, v) in dh.iter_mut().zip(&back) {
                        *a += v;
                    }
                }
                // what does not feed the recurrence, as products over all the steps at once
                let mut dx = scratch::take(if input_grad { t_len * nb * i } else { 0 });
                if input_grad {
                    input_t.gemm(&dgi, t_len * nb, 3 * hd, &mut dx, i, Epilogue::Bias);
                }
                let mut d_ih = WeightGradient::new(3 * hd, i);
                d_ih.add(&dgi, &block_rows(x_v, t_len, b, r0, r1, i), t_len * nb);
                let mut d_hh = WeightGradient::new(3 * hd, hd);
                d_hh.add(&dgh, &h_prevs, t_len * nb);
                for buffer in [dgi, dgh, h_prevs] {
                    scratch::give(buffer);
                }
                (r0, r1, dx, d_ih, d_hh)
            })
            .collect();
        for s in saved {
            scratch::give(s.gates);
        }
        let mut dx = scratch::take(if input_grad { t_len * b * i } else { 0 });
        let mut d_ih = WeightGradient::new(3 * hd, i);
        let mut d_hh = WeightGradient::new(3 * hd, hd);
        // the blocks' weight gradients are summed in block order: the same for any thread count
        for (r0, r1, block_dx, block_ih, block_hh) in blocks {
            let nb = r1 - r0;
            if input_grad {
                for t in 0..t_len {
                    dx[(t * b + r0) * i..(t * b + r1) * i]
                        .copy_from_slice(&block_dx[t * nb * i..(t + 1) * nb * i]);
                }
            }
            scratch::give(block_dx);
            d_ih.merge(&block_ih);
            d_hh.merge(&block_hh);
        }
        let device = x.device();
        let d_w_ih = d_ih.to_augmented(device)?;
        let d_w_hh = d_hh.to_augmented(device)?;
        let dx = if input_grad {
            Some(Tensor::from_vec(dx, (t_len, b, i), device)?)
        } else {
            None
        };
        Ok((dx, Some(d_w_ih), Some(d_w_hh)))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Var;

    use super::{gru_sequence, transpose_into};
    use crate::gru::GruCell;
    use crate::test_support::{max_rel, random};

    #[test]
    fn row_blocks_cover_the_rows_once_and_split_a_batch_for_two_cores() {
        for rows in [0, 1, 8, 9, 50, 127, 128, 1000, 61_000] {
            let blocks = super::row_blocks(rows);
            let mut next = 0;
            for &(start, end) in &blocks {
                assert!(
                    start == next && end > start && end - start <= 128,
                    "{rows}: {blocks:?}"
                );
                next = end;
            }
            assert_eq!(next, rows);
            if rows > 8 {
                assert!(blocks.len() >= 2, "{rows} rows in one block");
            }
        }
        assert_eq!(super::row_blocks(50), [(0, 25), (25, 50)]);
        // the 1 000 sequences of a context GRU: eight equal blocks
        assert!(super::row_blocks(1000).iter().all(|(s, e)| e - s == 125));
    }

    #[test]
    fn transposes_any_shape() {
        for (n, k) in [(1, 1), (7, 3), (8, 8), (37, 11), (256, 150)] {
            let w: Vec<f32> = (0..n * k).map(|v| v as f32).collect();
            let mut t = vec![f32::NAN; n * k];
            transpose_into(&w, n, k, &mut t);
            for r in 0..n {
                for c in 0..k {
                    assert_eq!(t[c * n + r], w[r * k + c], "{n}×{k} [{r},{c}]");
                }
            }
        }
    }

    #[test]
    fn forward_and_gradients_equal_candle_autograd() {
        // odd sizes: last panels of the packed products that are not full, several row blocks
        for (t_len, b, i, hd, reverse) in [
            (7, 37, 11, 19, false),
            (5, 40, 24, 24, true),
            (1, 3, 2, 5, false),
            // the context GRU of a seq2seq-context batch of 6 windows
            (61, 120, 150, 150, false),
        ] {
            let x = Var::from_tensor(&random(&[t_len, b, i], 1, 1.5, 0.0)).unwrap();
            let h0 = random(&[b, hd], 2, 0.8, 0.0);
            let vars = [
                Var::from_tensor(&random(&[3 * hd, i], 3, 0.4, 0.0)).unwrap(),
                Var::from_tensor(&random(&[3 * hd, hd], 4, 0.4, 0.0)).unwrap(),
                Var::from_tensor(&random(&[3 * hd], 5, 0.3, 0.0)).unwrap(),
                Var::from_tensor(&random(&[3 * hd], 6, 0.3, 0.0)).unwrap(),
            ];
            let cell = GruCell::from_tensors(
                vars[0].as_tensor().clone(),
                vars[1].as_tensor().clone(),
                vars[2].as_tensor().clone(),
                vars[3].as_tensor().clone(),
            )
            .unwrap();
            // a loss that weighs every state differently
            let weights = random(&[t_len, b, hd], 7, 1.0, 0.0);
            let fused = gru_sequence(&cell, &x, &h0, reverse).unwrap();
            let slow = crate::cpu::with_candle_autograd(|| cell.run(&x, &h0, reverse)).unwrap();
            assert!(max_rel(&fused, &slow) < 1e-5, "forward {t_len} {b} {hd}");
            let g_fused = (&fused * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g_slow = (&slow * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let names = ["x", "W_ih", "W_hh", "b_ih", "b_hh"];
            for (name, v) in names
                .iter()
                .zip([&x, &vars[0], &vars[1], &vars[2], &vars[3]])
            {
                let a = g_fused.get(v.as_tensor()).unwrap();
                let e = g_slow.get(v.as_tensor()).unwrap();
                let err = max_rel(a, e);
                assert!(
                    err < 1e-5,
                    "d{name} ({t_len}, {b}, {hd}, reverse {reverse}): {err}"
                );
            }
        }
    }
}
