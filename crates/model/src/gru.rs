//! `torch.nn.GRU` in PyTorch layout: any number of layers, uni- or bidirectional, gate order r, z, n
//! (spec §6 "PyTorch GRU maths"). Tensors are time-major `(T, B, I)` like the original.

use candle_core::{D, Result, Tensor};
use candle_nn::VarBuilder;
use candle_nn::ops::sigmoid;

use crate::kernels::{Epilogue, PackedLinear, gru_update};

/// The weights of one direction of one layer (`weight_ih_l{k}[_reverse]`, …).
#[derive(Debug, Clone)]
pub struct GruCell {
    /// `[W_ir; W_iz; W_in]`, shape (3H, I).
    pub weight_ih: Tensor,
    /// `[W_hr; W_hz; W_hn]`, shape (3H, H).
    pub weight_hh: Tensor,
    /// `[b_ir; b_iz; b_in]`, shape (3H).
    pub bias_ih: Tensor,
    /// `[b_hr; b_hz; b_hn]`, shape (3H).
    pub bias_hh: Tensor,
    hidden: usize,
}

impl GruCell {
    fn new(in_dim: usize, hidden: usize, suffix: &str, vb: &VarBuilder) -> Result<Self> {
        Ok(Self {
            weight_ih: vb.get((3 * hidden, in_dim), &format!("weight_ih{suffix}"))?,
            weight_hh: vb.get((3 * hidden, hidden), &format!("weight_hh{suffix}"))?,
            bias_ih: vb.get(3 * hidden, &format!("bias_ih{suffix}"))?,
            bias_hh: vb.get(3 * hidden, &format!("bias_hh{suffix}"))?,
            hidden,
        })
    }

    /// A cell from its four tensors: W_ih (3H, I), W_hh (3H, H), b_ih and b_hh (3H).
    pub fn from_tensors(
        weight_ih: Tensor,
        weight_hh: Tensor,
        bias_ih: Tensor,
        bias_hh: Tensor,
    ) -> Result<Self> {
        let (three_h, hidden) = weight_hh.dims2()?;
        if three_h != 3 * hidden
            || weight_ih.dim(0)? != three_h
            || bias_ih.dims() != [three_h]
            || bias_hh.dims() != [three_h]
        {
            candle_core::bail!(
                "GRU cell: W_ih {:?}, W_hh {:?}, b_ih {:?}, b_hh {:?} do not fit",
                weight_ih.dims(),
                weight_hh.dims(),
                bias_ih.dims(),
                bias_hh.dims()
            );
        }
        Ok(Self {
            weight_ih,
            weight_hh,
            bias_ih,
            bias_hh,
            hidden,
        })
    }

    /// Hidden size H.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// `W_ih x + b_ih` for any number of rows: (N, I) → (N, 3H). Done once for a whole sequence.
    pub fn input_projection(&self, x: &Tensor) -> Result<Tensor> {
        x.matmul(&self.weight_ih.t()?)?.broadcast_add(&self.bias_ih)
    }

    /// One step from an already projected input `gi` (B, 3H) and the hidden state `h` (B, H).
    pub fn step_projected(&self, gi: &Tensor, h: &Tensor) -> Result<Tensor> {
        let hd = self.hidden;
        let gh = h
            .matmul(&self.weight_hh.t()?)?
            .broadcast_add(&self.bias_hh)?;
        let rz = sigmoid(&(gi.narrow(D::Minus1, 0, 2 * hd)? + gh.narrow(D::Minus1, 0, 2 * hd)?)?)?;
        let r = rz.narrow(D::Minus1, 0, hd)?;
        let z = rz.narrow(D::Minus1, hd, hd)?;
        let n = (gi.narrow(D::Minus1, 2 * hd, hd)? + (r * gh.narrow(D::Minus1, 2 * hd, hd)?)?)?
            .tanh()?;
        // h' = (1 − z)·n + z·h, written as n + z·(h − n)
        &n + (z * (h - &n)?)?
    }

    /// One step of the cell: x (B, I), h (B, H) → h' (B, H).
    pub fn step(&self, x: &Tensor, h: &Tensor) -> Result<Tensor> {
        self.step_projected(&self.input_projection(x)?, h)
    }

    /// Run over a time-major sequence (T, B, I) from `h0` (B, H); returns the hidden states
    /// (T, B, H) in time order (for `reverse`, the state at t has seen x_{T−1} … x_t).
    pub fn run(&self, x: &Tensor, h0: &Tensor, reverse: bool) -> Result<Tensor> {
        let (t_len, b, i) = x.dims3()?;
        let weights_tracked = self.weight_ih.track_op() || self.weight_hh.track_op();
        if crate::cpu::fused_training(x) && weights_tracked && !h0.track_op() {
            // training: the fused sequence with its own backward
            return crate::gru_train::gru_sequence(self, x, h0, reverse);
        }
        let gi = self.input_projection(&x.reshape((t_len * b, i))?)?;
        if crate::cpu::fusable(&gi) && crate::cpu::fusable(h0) {
            return self.run_fused(&gi, h0, t_len, reverse);
        }
        let gi = gi.reshape((t_len, b, 3 * self.hidden))?;
        let mut states = vec![h0.clone(); t_len];
        let mut h = h0.clone();
        for k in 0..t_len {
            let t = if reverse { t_len - 1 - k } else { k };
            h = self.step_projected(&gi.get(t)?, &h)?;
            states[t] = h.clone();
        }
        Tensor::stack(&states, 0)
    }

    /// Inference path of [`GruCell::run`]: the recurrent product and the gate arithmetic of each
    /// step on the packed kernels ([`crate::kernels`]: one product, one vectorised gate loop)
    /// instead of ~15 tensor operations.
    fn run_fused(&self, gi: &Tensor, h0: &Tensor, t_len: usize, reverse: bool) -> Result<Tensor> {
        let hd = self.hidden;
        let (b, _) = h0.dims2()?;
        let values = |t: &Tensor| -> Result<Vec<f32>> { t.flatten_all()?.to_vec1() };
        let recurrent = PackedLinear::new(
            &values(&self.weight_hh)?,
            3 * hd,
            hd,
            Some(&values(&self.bias_hh)?),
        );
        let gi = crate::cpu::f32_data(gi)?;
        let mut h = values(h0)?;
        let mut gh = vec![0f32; b * 3 * hd];
        let mut out = vec![0f32; t_len * b * hd];
        for k in 0..t_len {
            let t = if reverse { t_len - 1 - k } else { k };
            recurrent.gemm(&h, b, hd, &mut gh, 3 * hd, Epilogue::Bias);
            let gi_t = &gi[t * b * 3 * hd..(t + 1) * b * 3 * hd];
            gru_update(gi_t, 3 * hd, &gh, &mut h, hd);
            out[t * b * hd..(t + 1) * b * hd].copy_from_slice(&h);
        }
        Tensor::from_vec(out, (t_len, b, hd), h0.device())
    }
}

/// A multi-layer, optionally bidirectional GRU with PyTorch parameter names.
#[derive(Debug, Clone)]
pub struct Gru {
    /// `layers[k][0]` is the forward cell of layer k, `layers[k][1]` (bidirectional only) the reverse one.
    layers: Vec<Vec<GruCell>>,
    hidden: usize,
}

/// `torch.nn.GRU(in_dim, hidden, num_layers, bidirectional=…)` reading `weight_ih_l{k}`, `…_reverse`.
pub fn gru(
    in_dim: usize,
    hidden: usize,
    num_layers: usize,
    bidirectional: bool,
    vb: VarBuilder,
) -> Result<Gru> {
    let dirs = if bidirectional { 2 } else { 1 };
    let mut layers = Vec::with_capacity(num_layers);
    for k in 0..num_layers {
        let layer_in = if k == 0 { in_dim } else { dirs * hidden };
        let mut cells = vec![GruCell::new(layer_in, hidden, &format!("_l{k}"), &vb)?];
        if bidirectional {
            cells.push(GruCell::new(
                layer_in,
                hidden,
                &format!("_l{k}_reverse"),
                &vb,
            )?);
        }
        layers.push(cells);
    }
    Ok(Gru { layers, hidden })
}

impl Gru {
    /// Hidden size H.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// The cell of `layer`, forward (`reverse == false`) or backward direction.
    pub fn cell(&self, layer: usize, reverse: bool) -> Option<&GruCell> {
        self.layers.get(layer)?.get(usize::from(reverse))
    }

    /// Number of layers.
    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// Time-major forward from a zero state: x (T, B, I) → (output (T, B, D·H), h_n (L·D, B, H)),
    /// h_n ordered [l0 fwd, l0 bwd, l1 fwd, …] as PyTorch. Dropout between layers is a training
    /// feature and not applied (eval mode).
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let (t_len, b, _) = x.dims3()?;
        if t_len == 0 {
            candle_core::bail!("GRU input has no time steps");
        }
        let h0 = Tensor::zeros((b, self.hidden), x.dtype(), x.device())?;
        let mut input = x.clone();
        let mut finals = Vec::new();
        for cells in &self.layers {
            let mut outs = Vec::with_capacity(cells.len());
            for (d, cell) in cells.iter().enumerate() {
                let reverse = d == 1;
                let states = cell.run(&input, &h0, reverse)?;
                finals.push(states.get(if reverse { 0 } else { t_len - 1 })?);
                outs.push(states);
            }
            input = Tensor::cat(&outs, 2)?;
        }
        Ok((input, Tensor::stack(&finals, 0)?))
    }

    /// Batch-first forward (`batch_first=True`): x (B, T, I) → (output (B, T, D·H), h_n (L·D, B, H)).
    pub fn forward_batch_first(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let (out, hn) = self.forward(&x.transpose(0, 1)?.contiguous()?)?;
        Ok((out.transpose(0, 1)?.contiguous()?, hn))
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use candle_core::{DType, Device, Tensor};
    use candle_nn::VarBuilder;

    use super::gru;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| {
                ((i as u32).wrapping_mul(2654435761).wrapping_add(seed * 97) % 1000) as f32 / 1000.0
                    - 0.5
            })
            .collect()
    }

    /// PyTorch's GRU equations in f64, one direction, from a zero state: returns all states.
    fn reference(
        x: &[Vec<f64>],
        w_ih: &[f32],
        w_hh: &[f32],
        b_ih: &[f32],
        b_hh: &[f32],
        h: usize,
    ) -> Vec<Vec<f64>> {
        let i_dim = x[0].len();
        let mv = |w: &[f32], v: &[f64], b: &[f32], cols: usize| -> Vec<f64> {
            (0..3 * h)
                .map(|r| {
                    (0..cols)
                        .map(|c| f64::from(w[r * cols + c]) * v[c])
                        .sum::<f64>()
                        + f64::from(b[r])
                })
                .collect()
        };
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let mut state = vec![0.0; h];
        let mut out = Vec::new();
        for xt in x {
            let gi = mv(w_ih, xt, b_ih, i_dim);
            let gh = mv(w_hh, &state, b_hh, h);
            state = (0..h)
                .map(|j| {
                    let r = sig(gi[j] + gh[j]);
                    let z = sig(gi[h + j] + gh[h + j]);
                    let n = (gi[2 * h + j] + r * gh[2 * h + j]).tanh();
                    (1.0 - z) * n + z * state[j]
                })
                .collect();
            out.push(state.clone());
        }
        out
    }

    #[test]
    fn a_two_layer_bidirectional_gru_follows_the_pytorch_equations_and_layout() {
        let (t_len, b, i_dim, h) = (5, 2, 3, 4);
        let mut ts = HashMap::new();
        let mut raw = HashMap::new();
        let mut seed = 1;
        for k in 0..2 {
            let in_k = if k == 0 { i_dim } else { 2 * h };
            for sfx in ["", "_reverse"] {
                for (name, n, shape) in [
                    ("weight_ih", 3 * h * in_k, vec![3 * h, in_k]),
                    ("weight_hh", 3 * h * h, vec![3 * h, h]),
                    ("bias_ih", 3 * h, vec![3 * h]),
                    ("bias_hh", 3 * h, vec![3 * h]),
                ] {
                    let key = format!("{name}_l{k}{sfx}");
                    let v = values(n, seed);
                    seed += 1;
                    ts.insert(
                        key.clone(),
                        Tensor::from_vec(v.clone(), shape, &Device::Cpu).unwrap(),
                    );
                    raw.insert(key, v);
                }
            }
        }
        let vb = VarBuilder::from_tensors(ts, DType::F32, &Device::Cpu);
        let g = gru(i_dim, h, 2, true, vb).unwrap();
        let xv = values(t_len * b * i_dim, 99);
        let x = Tensor::from_vec(xv.clone(), (t_len, b, i_dim), &Device::Cpu).unwrap();
        let (out, hn) = g.forward(&x).unwrap();
        assert_eq!(out.dims(), [t_len, b, 2 * h]);
        assert_eq!(hn.dims(), [4, b, h]);
        let out = out.to_vec3::<f32>().unwrap();
        let hn = hn.to_vec3::<f32>().unwrap();
        for bi in 0..b {
            let mut input: Vec<Vec<f64>> = (0..t_len)
                .map(|t| {
                    (0..i_dim)
                        .map(|c| f64::from(xv[(t * b + bi) * i_dim + c]))
                        .collect()
                })
                .collect();
            for k in 0..2 {
                let run = |sfx: &str, seq: &[Vec<f64>]| {
                    let p = |n: &str| raw[&format!("{n}_l{k}{sfx}")].clone();
                    reference(
                        seq,
                        &p("weight_ih"),
                        &p("weight_hh"),
                        &p("bias_ih"),
                        &p("bias_hh"),
                        h,
                    )
                };
                let fwd = run("", &input);
                let rev_in: Vec<Vec<f64>> = input.iter().rev().cloned().collect();
                let mut bwd = run("_reverse", &rev_in);
                bwd.reverse();
                for j in 0..h {
                    assert!(
                        (f64::from(hn[2 * k][bi][j]) - fwd[t_len - 1][j]).abs() < 1e-5,
                        "h_n fwd l{k}"
                    );
                    assert!(
                        (f64::from(hn[2 * k + 1][bi][j]) - bwd[0][j]).abs() < 1e-5,
                        "h_n bwd l{k}"
                    );
                }
                input = (0..t_len)
                    .map(|t| fwd[t].iter().chain(&bwd[t]).copied().collect())
                    .collect();
            }
            for t in 0..t_len {
                for j in 0..2 * h {
                    assert!(
                        (f64::from(out[t][bi][j]) - input[t][j]).abs() < 1e-5,
                        "output t={t} j={j}"
                    );
                }
            }
        }
    }
}
