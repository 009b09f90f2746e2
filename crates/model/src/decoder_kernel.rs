//! The decoder's generation loop for one sequence in plain f32 loops. The batched candle
//! [`Decoder`] computes the same maths, but at batch size 1 (chunks must be decoded one after the
//! other, spec §8) candle's per-operation overhead dominates its ~100 k multiply-adds per step, so
//! inference runs this kernel on the decoder's weights (packed for the blocked matrix-vector
//! products of [`crate::kernels`]), with all buffers allocated once.

use candle_core::{DType, Result, Tensor};

use crate::decoder::{DEC_HIDDEN, Decoder, POSE_DIM};
use crate::fast_encoder::pack_linear;
use crate::kernels::{Epilogue, PackedLinear, attend, gru_update};

/// The decoder's weights as plain arrays plus the scratch buffers of one run.
#[derive(Debug, Clone)]
pub struct DecoderKernel {
    /// W_ih with b_ih, packed (450 × 45).
    w_ih: PackedLinear,
    /// W_hh with b_hh, packed (450 × 150).
    w_hh: PackedLinear,
    /// The output layer (45 × 300 or 45 × 450).
    head: PackedLinear,
    with_words: bool,
    max_gen: usize,
    gi: Vec<f32>,
    /// The warm-up steps' input projections (P × 3H).
    gi_warm: Vec<f32>,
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
        let vec =
            |t: &Tensor| -> Result<Vec<f32>> { t.to_dtype(DType::F32)?.flatten_all()?.to_vec1() };
        let pack = |w: &Tensor, b: &Tensor| -> Result<PackedLinear> {
            let (n, k) = w.dims2()?;
            Ok(PackedLinear::new(&vec(w)?, n, k, Some(&vec(b)?)))
        };
        let head = pack_linear(&decoder.linear)?;
        Ok(Self {
            w_ih: pack(&cell.weight_ih, &cell.bias_ih)?,
            w_hh: pack(&cell.weight_hh, &cell.bias_hh)?,
            features: vec![0.0; head.k()],
            head,
            with_words: decoder.word_attention.is_some(),
            max_gen: decoder.max_gen(),
            gi: vec![0.0; 3 * DEC_HIDDEN],
            gi_warm: Vec::new(),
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
    fn gru_step(&mut self, x: &[f32], h: &mut [f32]) {
        self.w_ih.gemv(x, &mut self.gi, Epilogue::Bias);
        Self::gru_step_projected(&self.w_hh, &mut self.gh, &self.gi, h);
    }

    /// One GRU cell step from the input projection `gi` (3H), `gh` being scratch.
    #[inline(always)]
    fn gru_step_projected(w_hh: &PackedLinear, gh: &mut [f32], gi: &[f32], h: &mut [f32]) {
        w_hh.gemv(h, gh, Epilogue::Bias);
        gru_update(gi, 3 * DEC_HIDDEN, gh, h, DEC_HIDDEN);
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
        if crate::kernels::Isa::detect() != crate::kernels::Isa::Portable {
            // SAFETY: both non-portable instruction sets include AVX2 and FMA, and `detect` only
            // returns what this CPU supports.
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
        // warm-up: the input projections of all previous poses in one product
        let p_len = prev.len() / POSE_DIM;
        self.gi_warm.resize(p_len * 3 * hd, 0.0);
        self.w_ih.gemm(
            prev,
            p_len,
            POSE_DIM,
            &mut self.gi_warm,
            3 * hd,
            Epilogue::Bias,
        );
        for gi in self.gi_warm.chunks_exact(3 * hd) {
            Self::gru_step_projected(&self.w_hh, &mut self.gh, gi, &mut h);
        }
        let mut y = [0f32; POSE_DIM];
        y.copy_from_slice(&prev[prev.len() - POSE_DIM..]);
        let mut features = std::mem::take(&mut self.features);
        for step in out.chunks_exact_mut(POSE_DIM).take(self.max_gen) {
            self.gru_step(&y, &mut h);
            features[..hd].copy_from_slice(&h);
            self.scores.resize(keys.len() / hd, 0.0);
            attend::<FMA>(keys, &h, &mut self.scores, &mut features[hd..2 * hd]);
            if self.with_words {
                let word_keys = word_keys.unwrap_or(&[]);
                self.scores.resize(word_keys.len() / hd, 0.0);
                attend::<FMA>(
                    word_keys,
                    &h,
                    &mut self.scores,
                    &mut features[2 * hd..3 * hd],
                );
            }
            self.head.gemv(&features, step, Epilogue::Bias);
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
