//! `torch.nn.GRU` in PyTorch layout: any number of layers, uni- or bidirectional, gate order r, z, n
//! (spec §6 "PyTorch GRU maths"). Tensors are time-major `(T, B, I)` like the original.

use candle_core::{D, Result, Tensor};
use candle_nn::VarBuilder;
use candle_nn::ops::sigmoid;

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
        let gh = h.matmul(&self.weight_hh.t()?)?.broadcast_add(&self.bias_hh)?;
        let rz = sigmoid(&(gi.narrow(D::Minus1, 0, 2 * hd)? + gh.narrow(D::Minus1, 0, 2 * hd)?)?)?;
        let r = rz.narrow(D::Minus1, 0, hd)?;
        let z = rz.narrow(D::Minus1, hd, hd)?;
        let n = (gi.narrow(D::Minus1, 2 * hd, hd)? + (r * gh.narrow(D::Minus1, 2 * hd, hd)?)?)?.tanh()?;
        // h' = (1 − z)·n + z·h, written as n + z·(h − n)
        &n + (z * (h - &n)?)?
    }

    /// One step of the cell: x (B, I), h (B, H) → h' (B, H).
    pub fn step(&self, x: &Tensor, h: &Tensor) -> Result<Tensor> {
        self.step_projected(&self.input_projection(x)?, h)
    }

    /// Run over a time-major sequence (T, B, I) from `h0` (B, H); returns the T hidden states in
    /// time order (for `reverse`, the state at t has seen x_{T−1} … x_t).
    pub fn run(&self, x: &Tensor, h0: &Tensor, reverse: bool) -> Result<Vec<Tensor>> {
        let (t_len, b, i) = x.dims3()?;
        let gi = self.input_projection(&x.reshape((t_len * b, i))?)?.reshape((t_len, b, 3 * self.hidden))?;
        let mut states = vec![h0.clone(); t_len];
        let mut h = h0.clone();
        for k in 0..t_len {
            let t = if reverse { t_len - 1 - k } else { k };
            h = self.step_projected(&gi.get(t)?, &h)?;
            states[t] = h.clone();
        }
        Ok(states)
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
pub fn gru(in_dim: usize, hidden: usize, num_layers: usize, bidirectional: bool, vb: VarBuilder) -> Result<Gru> {
    let dirs = if bidirectional { 2 } else { 1 };
    let mut layers = Vec::with_capacity(num_layers);
    for k in 0..num_layers {
        let layer_in = if k == 0 { in_dim } else { dirs * hidden };
        let mut cells = vec![GruCell::new(layer_in, hidden, &format!("_l{k}"), &vb)?];
        if bidirectional {
            cells.push(GruCell::new(layer_in, hidden, &format!("_l{k}_reverse"), &vb)?);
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
                finals.push(if reverse { states[0].clone() } else { states[t_len - 1].clone() });
                outs.push(Tensor::stack(&states, 0)?);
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
