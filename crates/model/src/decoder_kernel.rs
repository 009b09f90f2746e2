//! The decoder's generation loop for one sequence in plain f32 loops. The batched candle
//! [`Decoder`] computes the same maths, but at batch size 1 (chunks must be decoded one after the
//! other, spec §8) candle's per-operation overhead dominates its ~100 k multiply-adds per step, so
//! inference runs this kernel on the decoder's weights, with all buffers allocated once.

use candle_core::{DType, Result, Tensor};

use crate::cpu::{sigmoid, tanh};
use crate::decoder::{DEC_HIDDEN, Decoder, POSE_DIM};

/// Row-major f32 copy of a weight matrix.
#[derive(Debug, Clone)]
struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Matrix {
    fn from_tensor(t: &Tensor) -> Result<Self> {
        let (rows, cols) = t.dims2()?;
        Ok(Self {
            rows,
            cols,
            data: t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?,
        })
    }

    /// out = W·x + b.
    #[inline(always)]
    fn affine<const FMA: bool>(&self, x: &[f32], b: &[f32], out: &mut [f32]) {
        debug_assert_eq!(x.len(), self.cols);
        debug_assert_eq!(out.len(), self.rows);
        #[cfg(target_arch = "x86_64")]
        if FMA {
            // SAFETY: `FMA` is only true inside `generate_avx2_fma`, entered after detecting AVX2 + FMA.
            unsafe { affine_avx2_fma(&self.data, self.cols, x, b, out) };
            return;
        }
        for ((o, row), bias) in out.iter_mut().zip(self.data.chunks_exact(self.cols)).zip(b) {
            *o = dot::<FMA>(row, x) + bias;
        }
    }
}

/// Dot product. `FMA` selects the AVX2 + FMA version (only called where the CPU has both);
/// otherwise eight independent accumulators. Summation order differs from BLAS only by rounding.
#[inline(always)]
fn dot<const FMA: bool>(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if FMA {
        // SAFETY: `FMA` is only true inside `generate_avx2_fma`, entered after detecting AVX2 + FMA.
        return unsafe { dot_avx2_fma(a, b) };
    }
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0f32;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// out = W·x + b with AVX2 + FMA, four rows at a time so that four independent FMA chains hide
/// the FMA latency and each load of x serves four rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn affine_avx2_fma(w: &[f32], cols: usize, x: &[f32], b: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::*;
    let rows = out.len().min(b.len()).min(w.len() / cols.max(1));
    let cols = cols.min(x.len());
    let hsum = |v: __m256| -> f32 {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds 8 f32.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
        ((lanes[0] + lanes[4]) + (lanes[1] + lanes[5]))
            + ((lanes[2] + lanes[6]) + (lanes[3] + lanes[7]))
    };
    let mut r = 0;
    while r + 4 <= rows {
        let base = [r * cols, (r + 1) * cols, (r + 2) * cols, (r + 3) * cols];
        let mut acc = [_mm256_setzero_ps(); 4];
        let mut c = 0;
        // SAFETY: c + 8 ≤ cols, so every load stays inside x and inside rows r..r+4 of w.
        unsafe {
            while c + 8 <= cols {
                let xv = _mm256_loadu_ps(x.as_ptr().add(c));
                for k in 0..4 {
                    acc[k] =
                        _mm256_fmadd_ps(_mm256_loadu_ps(w.as_ptr().add(base[k] + c)), xv, acc[k]);
                }
                c += 8;
            }
        }
        for k in 0..4 {
            let mut sum = hsum(acc[k]);
            for j in c..cols {
                sum += w[base[k] + j] * x[j];
            }
            out[r + k] = sum + b[r + k];
        }
        r += 4;
    }
    while r < rows {
        // SAFETY: same CPU features as this function.
        out[r] = unsafe { dot_avx2_fma(&w[r * cols..(r + 1) * cols], x) } + b[r];
        r += 1;
    }
}

/// AVX2 + FMA dot product over min(a.len(), b.len()) values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_avx2_fma(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    let mut acc0 = _mm256_setzero_ps();
    let mut acc1 = _mm256_setzero_ps();
    let mut i = 0;
    // SAFETY: every load reads 8 values at i..i+8 ≤ n, inside both slices.
    unsafe {
        while i + 16 <= n {
            acc0 = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc0);
            acc1 = _mm256_fmadd_ps(
                _mm256_loadu_ps(pa.add(i + 8)),
                _mm256_loadu_ps(pb.add(i + 8)),
                acc1,
            );
            i += 16;
        }
        if i + 8 <= n {
            acc0 = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc0);
            i += 8;
        }
    }
    let mut lanes = [0f32; 8];
    // SAFETY: `lanes` holds 8 f32.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), _mm256_add_ps(acc0, acc1)) };
    let mut sum = ((lanes[0] + lanes[4]) + (lanes[1] + lanes[5]))
        + ((lanes[2] + lanes[6]) + (lanes[3] + lanes[7]));
    while i < n {
        sum += a[i] * b[i];
        i += 1;
    }
    sum
}

/// The decoder's weights as plain arrays plus the scratch buffers of one run.
#[derive(Debug, Clone)]
pub struct DecoderKernel {
    w_ih: Matrix,
    w_hh: Matrix,
    b_ih: Vec<f32>,
    b_hh: Vec<f32>,
    head: Matrix,
    head_b: Vec<f32>,
    with_words: bool,
    max_gen: usize,
    gi: Vec<f32>,
    gh: Vec<f32>,
    features: Vec<f32>,
    scores: Vec<f32>,
}

impl DecoderKernel {
    /// Copy the weights of `decoder` (its GRU, output layer; the attention keys come projected).
    pub fn new(decoder: &Decoder) -> Result<Self> {
        let cell = decoder
            .rnn
            .cell(0, false)
            .expect("decoder GRU has one layer");
        let vec = |t: &Tensor| -> Result<Vec<f32>> { t.to_dtype(DType::F32)?.to_vec1() };
        let head_b = match decoder.linear.bias() {
            Some(b) => vec(b)?,
            None => vec![0.0; POSE_DIM],
        };
        let head = Matrix::from_tensor(decoder.linear.weight())?;
        Ok(Self {
            w_ih: Matrix::from_tensor(&cell.weight_ih)?,
            w_hh: Matrix::from_tensor(&cell.weight_hh)?,
            b_ih: vec(&cell.bias_ih)?,
            b_hh: vec(&cell.bias_hh)?,
            features: vec![0.0; head.cols],
            head,
            head_b,
            with_words: decoder.word_attention.is_some(),
            max_gen: decoder.max_gen(),
            gi: vec![0.0; 3 * DEC_HIDDEN],
            gh: vec![0.0; 3 * DEC_HIDDEN],
            scores: Vec::new(),
        })
    }

    /// Poses generated per run.
    pub fn max_gen(&self) -> usize {
        self.max_gen
    }

    /// One GRU cell step on `x`, updating `h` in place (spec §6 GRU maths).
    #[inline(always)]
    fn gru_step<const FMA: bool>(&mut self, x: &[f32], h: &mut [f32]) {
        let hd = DEC_HIDDEN;
        self.w_ih.affine::<FMA>(x, &self.b_ih, &mut self.gi);
        self.w_hh.affine::<FMA>(h, &self.b_hh, &mut self.gh);
        for (j, hj) in h.iter_mut().enumerate() {
            let r = sigmoid(self.gi[j] + self.gh[j]);
            let z = sigmoid(self.gi[hd + j] + self.gh[hd + j]);
            let n = tanh(self.gi[2 * hd + j] + r * self.gh[2 * hd + j]);
            *hj = n + z * (*hj - n);
        }
    }

    /// Softmax-weighted sum of the projected keys (T × 150, row-major) scored by `h`, into `out`.
    #[inline(always)]
    fn attend<const FMA: bool>(scores: &mut Vec<f32>, keys: &[f32], h: &[f32], out: &mut [f32]) {
        out.fill(0.0);
        if keys.is_empty() {
            return; // no words: zero context (the original fails here, spec §3.3)
        }
        scores.clear();
        scores.extend(keys.chunks_exact(DEC_HIDDEN).map(|k| dot::<FMA>(k, h)));
        let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for s in scores.iter_mut() {
            *s = (*s - max).exp();
            sum += *s;
        }
        for (s, k) in scores.iter().zip(keys.chunks_exact(DEC_HIDDEN)) {
            let a = s / sum;
            for (o, v) in out.iter_mut().zip(k) {
                *o += a * v;
            }
        }
    }

    /// Generate `max_gen` poses into `out` (max_gen × 45) from the initial hidden state `h0`
    /// (150), the projected attention keys (T × 150), for WordsSeq2Seq the projected word keys
    /// (L × 150), and the previous poses `prev` (P × 45): warm-up over `prev`, then the last
    /// previous pose fed again (spec §6.1).
    pub fn generate(
        &mut self,
        h0: &[f32],
        keys: &[f32],
        word_keys: Option<&[f32]>,
        prev: &[f32],
        out: &mut [f32],
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA, checked just above.
            unsafe { self.generate_avx2_fma(h0, keys, word_keys, prev, out) };
            return;
        }
        self.generate_impl::<false>(h0, keys, word_keys, prev, out);
    }

    /// [`DecoderKernel::generate`] compiled for AVX2 + FMA (the loops vectorise to 256 bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn generate_avx2_fma(
        &mut self,
        h0: &[f32],
        keys: &[f32],
        word_keys: Option<&[f32]>,
        prev: &[f32],
        out: &mut [f32],
    ) {
        self.generate_impl::<true>(h0, keys, word_keys, prev, out);
    }

    #[inline(always)]
    fn generate_impl<const FMA: bool>(
        &mut self,
        h0: &[f32],
        keys: &[f32],
        word_keys: Option<&[f32]>,
        prev: &[f32],
        out: &mut [f32],
    ) {
        let hd = DEC_HIDDEN;
        let mut h = [0f32; DEC_HIDDEN];
        h.copy_from_slice(h0);
        for pose in prev.chunks_exact(POSE_DIM) {
            self.gru_step::<FMA>(pose, &mut h);
        }
        let mut y = [0f32; POSE_DIM];
        y.copy_from_slice(&prev[prev.len() - POSE_DIM..]);
        let mut features = std::mem::take(&mut self.features);
        for step in out.chunks_exact_mut(POSE_DIM).take(self.max_gen) {
            self.gru_step::<FMA>(&y, &mut h);
            features[..hd].copy_from_slice(&h);
            Self::attend::<FMA>(&mut self.scores, keys, &h, &mut features[hd..2 * hd]);
            if self.with_words {
                Self::attend::<FMA>(
                    &mut self.scores,
                    word_keys.unwrap_or(&[]),
                    &h,
                    &mut features[2 * hd..3 * hd],
                );
            }
            self.head.affine::<FMA>(&features, &self.head_b, step);
            y.copy_from_slice(step);
        }
        self.features = features;
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, IndexOp, Tensor};

    use super::DecoderKernel;
    use crate::generator::{Generator, Hparams, ModelKind};

    /// The kernel and the batched candle decoder compute the same poses (both decoder variants).
    #[test]
    fn the_kernel_matches_the_candle_decoder() {
        for kind in [ModelKind::Seq2Seq, ModelKind::Words] {
            let hp = Hparams {
                kind,
                vocab_size: 10,
                predicted_poses: 20,
                previous_poses: 10,
            };
            let weights = Generator::random_weights(&hp, 7).unwrap();
            let generator = Generator::from_weights(&hp, &weights, &Device::Cpu).unwrap();
            let decoder = match &generator {
                Generator::Seq2Seq(m) => &m.decoder,
                Generator::Words(m) => &m.decoder,
                Generator::Context(_) => unreachable!(),
            };
            let dev = Device::Cpu;
            let enc_out = (Tensor::randn(0f32, 1.0, (20, 1, 300), &dev).unwrap() * 0.5).unwrap();
            let enc_h = Tensor::randn(0f32, 1.0, (4, 1, 150), &dev).unwrap();
            let prev = Tensor::randn(0f32, 0.3, (10, 1, 45), &dev).unwrap();
            let words = Tensor::randn(0f32, 1.0, (7, 1, 200), &dev).unwrap();
            let words = (kind == ModelKind::Words).then_some(&words);
            let expected = decoder.forward(&enc_out, &enc_h, &prev, words).unwrap();

            let keys = decoder
                .attention
                .keys(&enc_out)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let h0 = decoder
                .initial_hidden(&enc_h)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let word_keys = words.map(|w| {
                let att = decoder.word_attention.as_ref().unwrap();
                att.keys(w)
                    .unwrap()
                    .i(0)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            });
            let prev_v = prev.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let mut out = vec![0f32; 20 * 45];
            let mut kernel = DecoderKernel::new(decoder).unwrap();
            kernel.generate(&h0, &keys, word_keys.as_deref(), &prev_v, &mut out);
            let expected = expected.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let err = out
                .iter()
                .zip(&expected)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(err < 1e-5, "{kind}: kernel differs by {err}");
            // a second run reuses the buffers and gives the same result
            let mut again = vec![0f32; 20 * 45];
            kernel.generate(&h0, &keys, word_keys.as_deref(), &prev_v, &mut again);
            assert_eq!(out, again);
        }
    }
}
