//! Chunked inference as the original `predict.py` (spec §8): 20-frame chunks, AVERAGE_POSE as the
//! first previous poses, the last 10 predictions carried to the next chunk, the encoder fresh per
//! chunk. Every chunk's encoder is independent, so they run batched; only the decoder runs chunk
//! after chunk. Optionally the last N mod 20 frames, which the original drops, are predicted too.
//!
//! On the CPU the encoders run on the packed-weight kernels of [`crate::fast_encoder`] /
//! [`crate::kernels`] and the decoder on [`DecoderKernel`]; on another device (a `cuda` build)
//! the candle forwards of the model structs run instead. Both compute the same maths (tested).

use candle_core::{IndexOp, Tensor};
use rayon::prelude::*;

use crate::dataset::PrevPose;
use crate::decoder::POSE_DIM;
use crate::decoder_kernel::DecoderKernel;
use crate::encoder::{AUDIO_DIM, CONTEXT_LEN};
use crate::error::{ModelError, Result};
use crate::fast_encoder::{
    FastContextEncoder, FastEncoder, FastWordEncoder, WindowSource, pack_linear,
};
use crate::generator::Generator;
use crate::kernels::{Epilogue, PackedLinear};
use crate::seq2seq::AudioEncoder;

/// spec §12: the hard-coded previous poses of the first chunk, raw expmap radians (not normalised,
/// as in the original; float64 as written there, fed to the float32 model rounded to nearest).
pub const AVERAGE_POSE: [f64; POSE_DIM] = [
    -4.87763543e-03,
    -3.28306228e-03,
    -3.52207881e-02,
    2.91140693e-01,
    -1.30582738e+00,
    -2.67789574e-01,
    4.93647768e-01,
    2.97261734e-02,
    -1.03489816e+00,
    -1.12113014e-02,
    2.60010556e-01,
    -1.77651438e-02,
    1.04002508e-03,
    -8.69302131e-02,
    7.29609870e-03,
    2.77519515e-01,
    1.19936582e+00,
    2.08790903e-01,
    3.82341444e-01,
    6.83493300e-02,
    1.01232966e+00,
    -2.05920467e-02,
    -2.67993718e-01,
    4.26632091e-02,
    -3.06026048e-01,
    -6.61230600e-03,
    -6.86834346e-03,
    -4.11315190e-02,
    -7.51190893e-02,
    -1.41461157e-02,
    1.89925843e-01,
    -7.22872507e-03,
    -4.27592980e-03,
    3.45107884e-02,
    -2.24161020e-02,
    3.37464364e-02,
    8.40320133e-03,
    -1.86894631e-02,
    -2.31109196e-02,
    8.54747952e-02,
    9.69810320e-03,
    -2.45954971e-02,
    2.53486126e-02,
    -3.35889872e-03,
    -8.27389301e-02,
];

/// Chunks encoded together at most (bounds memory: a ContextSeq2Seq chunk needs ~1 MB per layer).
const ENCODER_BATCH_CHUNKS: usize = 64;

/// Chunks encoded together on the CPU kernels: enough rows for efficient products (320), few
/// enough that the buffers of a batch (~1 MB) stay in the L2 cache.
const FAST_BATCH_CHUNKS: usize = 16;

/// Word ids for the text models, one entry per 20-frame chunk (what the text crate produces).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChunkWords {
    /// ContextSeq2Seq: per chunk, the 20 per-frame id lists right-padded with PAD (0) to the
    /// chunk's longest list, an empty frame being one PAD (spec §3.3).
    PerFrame(Vec<Vec<Vec<i64>>>),
    /// WordsSeq2Seq: per chunk, one flat id list (may be empty).
    PerChunk(Vec<Vec<i64>>),
}

impl ChunkWords {
    fn len(&self) -> usize {
        match self {
            ChunkWords::PerFrame(c) => c.len(),
            ChunkWords::PerChunk(c) => c.len(),
        }
    }

    /// The entries of chunks `start..start + count` (fewer where the list ends first), for a
    /// [`StreamingPredictor`] fed the chunks of a sequence whose words are all known.
    pub fn range(&self, start: usize, count: usize) -> ChunkWords {
        let pick = |len: usize| start.min(len)..(start + count).min(len);
        match self {
            ChunkWords::PerFrame(c) => ChunkWords::PerFrame(c[pick(c.len())].to_vec()),
            ChunkWords::PerChunk(c) => ChunkWords::PerChunk(c[pick(c.len())].to_vec()),
        }
    }
}

/// What to do with the last N mod 20 frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tail {
    /// Drop them, as the original does (output length 20·⌊N/20⌋).
    Drop,
    /// Predict them too: the last chunk is padded as if the audio went on with silence, then cut
    /// back to N frames. The frames the original produces are unchanged.
    Predict,
}

/// Normalised poses predicted for a sequence of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Number of frames.
    pub frames: usize,
    /// frames × 45 values, row-major, in the normalised space of `mean_pose.npz`.
    pub poses: Vec<f32>,
}

/// A sequence's audio frames as a model takes them (f32, normalised): the context window of
/// every frame, or, for a model that reads only the windows' centre frames
/// ([`Generator::reads_windows`] false), those frames alone — a 61st of the values.
#[derive(Debug, Clone, Copy)]
pub enum FrameInput<'a> {
    /// (N, 61, 26) row-major, the audio crate's `ContextWindows`.
    Windows(&'a [f32]),
    /// (N, 26) row-major, and the frame the windows hold outside the audio (the silence padding,
    /// spec §2), which continues the sequence past its end.
    Centres {
        /// The N frames.
        frames: &'a [f32],
        /// 26 values.
        padding: &'a [f32; AUDIO_DIM],
    },
}

impl<'a> FrameInput<'a> {
    /// The layout a model reads ([`Generator::reads_windows`]) over `values`: its context
    /// windows, or their centre frames continued by `padding`.
    pub fn of(reads_windows: bool, values: &'a [f32], padding: &'a [f32; AUDIO_DIM]) -> Self {
        if reads_windows {
            FrameInput::Windows(values)
        } else {
            FrameInput::Centres {
                frames: values,
                padding,
            }
        }
    }

    /// Values per frame: 61 × 26 or 26.
    pub fn width(&self) -> usize {
        Self::width_for(matches!(self, FrameInput::Windows(_)))
    }

    /// Values per frame of the layout a model reads ([`FrameInput::of`]).
    pub const fn width_for(reads_windows: bool) -> usize {
        if reads_windows {
            CONTEXT_LEN * AUDIO_DIM
        } else {
            AUDIO_DIM
        }
    }

    /// All the values, frame after frame.
    pub(crate) fn values(&self) -> &'a [f32] {
        match self {
            FrameInput::Windows(v) => v,
            FrameInput::Centres { frames, .. } => frames,
        }
    }

    /// Frames N (whole ones; [`FrameInput::check`] says whether the values are whole frames).
    pub fn frames(&self) -> usize {
        self.values().len() / self.width()
    }

    /// An error unless the values are whole frames and `generator` can read this layout.
    fn check(&self, generator: &Generator) -> Result<()> {
        if !self.values().len().is_multiple_of(self.width()) {
            return Err(ModelError::Input(match self {
                FrameInput::Windows(_) => format!(
                    "{} values are not a whole number of 61×26 context windows",
                    self.values().len()
                ),
                FrameInput::Centres { .. } => format!(
                    "{} values are not a whole number of 26-value frames",
                    self.values().len()
                ),
            }));
        }
        if matches!(self, FrameInput::Centres { .. }) && generator.reads_windows() {
            return Err(ModelError::Input(
                "this model reads whole 61×26 context windows, not only their centre frames".into(),
            ));
        }
        Ok(())
    }

    /// Append frame `i`'s values to `out`, past the end (i ≥ N ≥ 1) as if the audio continued
    /// with silence: window i is then window N−1 shifted by i−N+1 positions and filled with its
    /// last position (the silence padding, spec §2); a centre frame is the padding.
    pub(crate) fn extend_frame(&self, i: usize, out: &mut Vec<f32>) {
        let (w, n) = (self.width(), self.frames());
        if i < n {
            out.extend_from_slice(&self.values()[i * w..(i + 1) * w]);
            return;
        }
        match self {
            FrameInput::Windows(windows) => {
                let last = &windows[(n - 1) * w..n * w];
                let shift = i - n + 1;
                for j in 0..CONTEXT_LEN {
                    let src = (j + shift).min(CONTEXT_LEN - 1);
                    out.extend_from_slice(&last[src * AUDIO_DIM..(src + 1) * AUDIO_DIM]);
                }
            }
            FrameInput::Centres { padding, .. } => out.extend_from_slice(&padding[..]),
        }
    }

    /// Frame `i`'s centre frame (26 values), past the end as [`FrameInput::extend_frame`].
    pub(crate) fn extend_centre(&self, i: usize, out: &mut Vec<f32>) {
        match self {
            FrameInput::Windows(_) => {
                let at = out.len();
                self.extend_frame(i, out);
                let mid = (CONTEXT_LEN / 2) * AUDIO_DIM;
                out.copy_within(at + mid..at + mid + AUDIO_DIM, at);
                out.truncate(at + AUDIO_DIM);
            }
            FrameInput::Centres { .. } => self.extend_frame(i, out),
        }
    }
}

impl Generator {
    /// The decoder of this generator.
    fn decoder(&self) -> &crate::decoder::Decoder {
        match self {
            Generator::Context(m) => &m.decoder,
            Generator::Seq2Seq(m) => &m.decoder,
            Generator::Words(m) => &m.decoder,
        }
    }

    /// Whether the model reads whole context windows (else only their centre frame).
    pub fn reads_windows(&self) -> bool {
        match self {
            Generator::Context(_) => true,
            Generator::Seq2Seq(m) => matches!(m.encoder, crate::seq2seq::AudioEncoder::Context(_)),
            Generator::Words(m) => m.encoder.context_gru.is_some(),
        }
    }

    fn vocab_size(&self) -> Option<usize> {
        let table = match self {
            Generator::Context(m) => &m.embedder,
            Generator::Words(m) => &m.word_embedder,
            Generator::Seq2Seq(_) => return None,
        };
        table.embeddings().dim(0).ok()
    }

    /// Predict normalised poses for context windows `windows` ((N, 61, 26) row-major f32, the
    /// audio crate's `ContextWindows`) and, for the text models, the word ids of every chunk
    /// (⌈N/20⌉ chunks, or ⌊N/20⌋ with [`Tail::Drop`]).
    pub fn predict(
        &self,
        windows: &[f32],
        words: Option<&ChunkWords>,
        tail: Tail,
    ) -> Result<Prediction> {
        self.predict_from(windows, words, tail, PrevPose::Average)
    }

    /// [`Generator::predict`] with the first chunk's previous poses as the model was trained
    /// ([`crate::BundleInfo::prev_pose`]): the original's AVERAGE_POSE, or the normalised mean.
    pub fn predict_from(
        &self,
        windows: &[f32],
        words: Option<&ChunkWords>,
        tail: Tail,
        first: PrevPose,
    ) -> Result<Prediction> {
        self.predict_frames(FrameInput::Windows(windows), words, tail, first)
    }

    /// [`Generator::predict_from`] with the frames in either layout of [`FrameInput`] (the centre
    /// frames alone for a model that reads no more of the windows): the same poses.
    pub fn predict_frames(
        &self,
        input: FrameInput,
        words: Option<&ChunkWords>,
        tail: Tail,
        first: PrevPose,
    ) -> Result<Prediction> {
        // The portable loops are far slower than candle's gemm (which has its own NEON/SSE code), so
        // without AVX2 the encoders run on candle.
        let kernels = crate::kernels::Isa::detect() != crate::kernels::Isa::Portable;
        self.predict_with(input, words, tail, kernels, first, encoder_wave())
    }

    /// [`Generator::predict`]; `kernels` false forces the candle encoders (what runs on a GPU);
    /// `wave` encoder batches are encoded in parallel on the CPU kernels.
    fn predict_with(
        &self,
        input: FrameInput,
        words: Option<&ChunkWords>,
        tail: Tail,
        kernels: bool,
        first: PrevPose,
        wave: usize,
    ) -> Result<Prediction> {
        input.check(self)?;
        let n = input.frames();
        let chunk = self.decoder().max_gen();
        let full = n / chunk;
        let chunks = if tail == Tail::Predict {
            n.div_ceil(chunk)
        } else {
            full
        };
        let out_frames = if tail == Tail::Predict {
            n
        } else {
            full * chunk
        };
        self.check_words(words, n, chunks)?;
        let mut poses = vec![0f32; chunks * chunk * POSE_DIM];
        let mut decoder = ChunkDecoder::new(self, first)?;
        let fast = if kernels { FastParts::new(self)? } else { None };
        self.run_chunks(
            fast.as_ref(),
            &mut decoder,
            input,
            words,
            chunks,
            wave,
            &mut poses,
        )?;
        poses.truncate(out_frames * POSE_DIM);
        Ok(Prediction {
            frames: out_frames,
            poses,
        })
    }

    /// Encode and decode the first `chunks` chunks of `input` (a last partial chunk is padded as
    /// [`Tail::Predict`] pads it) into `poses` (chunks × 20 × 45), carrying the previous poses in
    /// `decoder`. The encoders of a batch of chunks are independent of every
    /// other batch, so on the CPU kernels a wave of `wave` batches is encoded in parallel; then the
    /// decoder runs through the wave's chunks in order. Batch boundaries do not depend on the
    /// thread count, so neither do the results. A wave bounds the memory.
    #[allow(clippy::too_many_arguments)]
    fn run_chunks(
        &self,
        fast: Option<&FastParts>,
        decoder: &mut ChunkDecoder,
        input: FrameInput,
        words: Option<&ChunkWords>,
        chunks: usize,
        wave: usize,
        poses: &mut [f32],
    ) -> Result<()> {
        let chunk = self.decoder().max_gen();
        let batch = if fast.is_some() {
            FAST_BATCH_CHUNKS
        } else {
            ENCODER_BATCH_CHUNKS
        };
        let wave = if fast.is_some() { wave.max(1) } else { 1 };
        let mut start = 0;
        while start < chunks {
            // The wave's chunks split evenly over its batches (a short last wave would otherwise
            // leave a thread idle while the others encode full batches).
            let end = chunks.min(start + wave * batch);
            let per = (end - start).div_ceil(wave);
            let batches: Vec<(usize, usize)> = (0..wave)
                .map(|i| start + i * per)
                .filter(|&s| s < end)
                .map(|s| (s, (end - s).min(per)))
                .collect();
            let encode = |&(s, count): &(usize, usize)| match fast {
                Some(fast) => self.encode_chunks_fast(fast, input, s, count, words),
                None => self.encode_chunks(input, s, count, words),
            };
            // One batch (a live chunk) is encoded here, without a trip through the pool.
            let encoded: Vec<Encoded> = if batches.len() > 1 {
                batches.par_iter().map(encode).collect::<Result<_>>()?
            } else {
                batches.iter().map(encode).collect::<Result<_>>()?
            };
            for (&(s, count), encoded) in batches.iter().zip(&encoded) {
                for c in 0..count {
                    let k = s + c;
                    let out = &mut poses[k * chunk * POSE_DIM..(k + 1) * chunk * POSE_DIM];
                    decoder.decode(encoded, c, out);
                }
                start = s + count;
            }
        }
        Ok(())
    }

    fn check_words(&self, words: Option<&ChunkWords>, n: usize, chunks: usize) -> Result<()> {
        let chunk = self.decoder().max_gen();
        let vocab = self.vocab_size();
        let (Some(vocab), Some(words)) = (vocab, words) else {
            return match (vocab, words) {
                (Some(_), None) => Err(ModelError::Input(
                    "this model needs word ids for every chunk".into(),
                )),
                (None, Some(_)) => Err(ModelError::Input("this model takes no word ids".into())),
                _ => Ok(()),
            };
        };
        if words.len() < chunks || words.len() > n.div_ceil(chunk) {
            return Err(ModelError::Input(format!(
                "word ids for {} chunks given, {n} frames need {chunks}{}",
                words.len(),
                if chunks < n.div_ceil(chunk) {
                    format!(" (or {})", n.div_ceil(chunk))
                } else {
                    String::new()
                }
            )));
        }
        let check_ids =
            |k: usize, ids: &[i64]| match ids.iter().find(|&&id| id < 0 || id as usize >= vocab) {
                Some(id) => Err(ModelError::Input(format!(
                    "chunk {k}: word id {id} is outside the vocabulary of {vocab}"
                ))),
                None => Ok(()),
            };
        match (self, words) {
            (Generator::Context(_), ChunkWords::PerFrame(c)) => {
                for (k, lists) in c.iter().enumerate().take(chunks) {
                    let width = lists.first().map_or(0, Vec::len);
                    if lists.len() != chunk || width == 0 || lists.iter().any(|l| l.len() != width)
                    {
                        return Err(ModelError::Input(format!(
                            "chunk {k}: expected {chunk} per-frame word lists of one common, non-zero length (padded as the original)"
                        )));
                    }
                    for l in lists {
                        check_ids(k, l)?;
                    }
                }
                Ok(())
            }
            (Generator::Words(_), ChunkWords::PerChunk(c)) => c
                .iter()
                .enumerate()
                .take(chunks)
                .try_for_each(|(k, ids)| check_ids(k, ids)),
            (Generator::Context(_), _) => Err(ModelError::Input(
                "ContextSeq2Seq needs per-frame word lists".into(),
            )),
            _ => Err(ModelError::Input(
                "WordsSeq2Seq needs one word list per chunk".into(),
            )),
        }
    }

    /// [`Generator::encode_chunks`] on the CPU kernels (same maths, chunk-major throughout).
    fn encode_chunks_fast(
        &self,
        fast: &FastParts,
        input: FrameInput,
        start: usize,
        count: usize,
        words: Option<&ChunkWords>,
    ) -> Result<Encoded> {
        let chunk = self.decoder().max_gen();
        let src = WindowSource {
            input,
            first: start * chunk,
            count: count * chunk,
        };
        let mut word_keys = None;
        let (out, last) = match (self, &fast.encoder, words) {
            (Generator::Context(m), FastModel::Context(e), Some(ChunkWords::PerFrame(lists))) => {
                let words_last = e.words_last(&m.embedder, &lists[start..start + count])?;
                e.encode(&src, chunk, Some(&words_last))?
            }
            (Generator::Seq2Seq(_), FastModel::Context(e), _) => e.encode(&src, chunk, None)?,
            (Generator::Seq2Seq(_), FastModel::Frames(e), _) => e.encode(&src, chunk),
            (Generator::Words(m), FastModel::Frames(e), Some(ChunkWords::PerChunk(lists))) => {
                let Some(words) = &fast.word_encoder else {
                    return Err(ModelError::Input("this model takes no word ids".into()));
                };
                word_keys = Some(words.word_keys(&m.word_embedder, &lists[start..start + count])?);
                e.encode(&src, chunk)
            }
            _ => {
                return Err(ModelError::Input(
                    "word ids of the wrong kind for this model".into(),
                ));
            }
        };
        let frames = count * chunk;
        let hd = fast.keys.n();
        let mut keys = vec![0f32; frames * hd];
        fast.keys
            .gemm(&out, frames, fast.keys.k(), &mut keys, hd, Epilogue::Bias);
        let mut h0 = vec![0f32; count * hd];
        fast.enc_dec
            .gemm(&last, count, fast.enc_dec.k(), &mut h0, hd, Epilogue::Bias);
        Ok(Encoded {
            keys,
            key_len: chunk * hd,
            h0,
            word_keys,
        })
    }

    /// Run the encoders of chunks start..start+count in one batch.
    fn encode_chunks(
        &self,
        input: FrameInput,
        start: usize,
        count: usize,
        words: Option<&ChunkWords>,
    ) -> Result<Encoded> {
        let chunk = self.decoder().max_gen();
        // Inputs go where the weights are (the CPU, or a GPU in a `cuda` build).
        let dev = self.decoder().linear.weight().device().clone();
        // time-major batch: row t·count + c holds frame (start + c)·20 + t
        let centre_only = !self.reads_windows();
        let width = if centre_only {
            AUDIO_DIM
        } else {
            CONTEXT_LEN * AUDIO_DIM
        };
        let mut data = Vec::with_capacity(chunk * count * width);
        for t in 0..chunk {
            for c in 0..count {
                let i = (start + c) * chunk + t;
                if centre_only {
                    input.extend_centre(i, &mut data);
                } else {
                    input.extend_frame(i, &mut data);
                }
            }
        }
        let x = if centre_only {
            Tensor::from_vec(data, (chunk, count, AUDIO_DIM), &dev)?
        } else {
            Tensor::from_vec(data, (chunk, count, CONTEXT_LEN, AUDIO_DIM), &dev)?
        };
        let (out, hn, word_states) = match (self, words) {
            (Generator::Context(m), Some(ChunkWords::PerFrame(lists))) => {
                let words_last = context_words_last(m, &lists[start..start + count], chunk)?;
                let (out, hn) = m.encoder.forward(&x, Some(&words_last), None)?;
                (out, hn, None)
            }
            (Generator::Seq2Seq(m), _) => {
                let (out, hn) = m.encode(&x, None)?;
                (out, hn, None)
            }
            (Generator::Words(m), Some(ChunkWords::PerChunk(lists))) => {
                let (out, hn) = m.encoder.forward(&x, None)?;
                let states = encode_chunk_words(m, &lists[start..start + count])?;
                (out, hn, Some(states))
            }
            _ => {
                return Err(ModelError::Input(
                    "word ids of the wrong kind for this model".into(),
                ));
            }
        };
        let decoder = self.decoder();
        let keys = decoder.attention.keys(&out)?; // (count, 20, 150)
        let key_len = keys.dim(1)? * keys.dim(2)?;
        let h0 = decoder.initial_hidden(&hn)?; // (count, 150)
        let word_keys = match word_states {
            Some(states) => Some(word_attention_keys(decoder, states)?),
            None => None,
        };
        Ok(Encoded {
            keys: keys.flatten_all()?.to_vec1()?,
            key_len,
            h0: h0.flatten_all()?.to_vec1()?,
            word_keys,
        })
    }
}

/// Each chunk's projected word keys (L × 150, empty for no words) from its encoded words.
fn word_attention_keys(
    decoder: &crate::decoder::Decoder,
    states: Vec<Option<Tensor>>,
) -> Result<Vec<Vec<f32>>> {
    let Some(att) = &decoder.word_attention else {
        return Err(ModelError::Input("this model takes no word ids".into()));
    };
    Ok(states
        .iter()
        .map(|s| match s {
            Some(s) => att.keys(s)?.i(0)?.flatten_all()?.to_vec1::<f32>(),
            None => Ok(Vec::new()),
        })
        .collect::<candle_core::Result<Vec<_>>>()?)
}

/// A generator's encoder packed for the CPU kernels (one per prediction: sizes do not matter).
#[allow(clippy::large_enum_variant)]
enum FastModel {
    /// The MFCC encoder (audio-only Seq2Seq, WordsSeq2Seq).
    Frames(FastEncoder),
    /// The context encoder (ContextSeq2Seq, Seq2Seq `--with_context`).
    Context(FastContextEncoder),
}

/// Everything of a generator's encoder side packed for the CPU kernels.
/// The decoder side of chunked inference: its kernel and the state carried from chunk to chunk
/// (the last predicted poses, spec §8). Batch and streaming prediction both decode through it.
struct ChunkDecoder {
    kernel: DecoderKernel,
    prev: Vec<f32>,
    chunk: usize,
}

impl ChunkDecoder {
    fn new(g: &Generator, first: PrevPose) -> Result<Self> {
        Ok(ChunkDecoder {
            kernel: DecoderKernel::new(g.decoder())?,
            prev: first.pose().repeat(10),
            chunk: g.decoder().max_gen(),
        })
    }

    /// Generate chunk `c` of `encoded` into `out` (chunk × 45) and carry its last poses on.
    fn decode(&mut self, encoded: &Encoded, c: usize, out: &mut [f32]) {
        let keys = &encoded.keys[c * encoded.key_len..(c + 1) * encoded.key_len];
        let h0 = &encoded.h0[c * crate::decoder::DEC_HIDDEN..(c + 1) * crate::decoder::DEC_HIDDEN];
        let word_keys = encoded.word_keys.as_ref().map(|wk| wk[c].as_slice());
        self.kernel.generate(h0, keys, word_keys, &self.prev, out);
        // spec §8: the next chunk's previous poses are the last predictions — of this chunk
        // alone where it is at least as long as the previous poses (the original's 20 and 10),
        // else of the chunks before it too (a short chunk, `train --chunk`)
        let p_len = self.prev.len() / POSE_DIM;
        if self.chunk >= p_len {
            self.prev
                .copy_from_slice(&out[(self.chunk - p_len) * POSE_DIM..]);
        } else {
            self.prev.drain(..self.chunk * POSE_DIM);
            self.prev.extend_from_slice(&out[..self.chunk * POSE_DIM]);
        }
    }
}

/// Chunk-by-chunk prediction for audio that arrives over time (live input): push the context
/// windows of one 20-frame chunk (and, for the text models, its words), get its 20 normalised
/// poses. The previous poses are carried as in [`Generator::predict`], whose batch path decodes
/// through the same code; pushing the chunks of a sequence one after the other gives the batch
/// prediction bit for bit on the CPU kernels (tested; within 1e-6 where candle's encoders run, on
/// CPUs without AVX2), the last chunk possibly shorter (the [`Tail::Predict`] case).
pub struct StreamingPredictor<'g> {
    generator: &'g Generator,
    fast: Option<FastParts>,
    decoder: ChunkDecoder,
}

impl<'g> StreamingPredictor<'g> {
    /// A predictor starting from `first` (see [`Generator::predict_from`]).
    pub fn new(generator: &'g Generator, first: PrevPose) -> Result<Self> {
        let kernels = crate::kernels::Isa::detect() != crate::kernels::Isa::Portable;
        Ok(StreamingPredictor {
            fast: if kernels {
                FastParts::new(generator)?
            } else {
                None
            },
            decoder: ChunkDecoder::new(generator, first)?,
            generator,
        })
    }

    /// Frames per chunk (20).
    pub fn chunk_frames(&self) -> usize {
        self.decoder.chunk
    }

    /// The model's input layout over `values` ([`FrameInput::of`]): its context windows, or their
    /// centre frames continued by `padding`.
    pub fn frame_input<'a>(
        &self,
        values: &'a [f32],
        padding: &'a [f32; AUDIO_DIM],
    ) -> FrameInput<'a> {
        FrameInput::of(self.generator.reads_windows(), values, padding)
    }

    /// Values per frame of [`StreamingPredictor::frame_input`].
    pub fn frame_width(&self) -> usize {
        FrameInput::width_for(self.generator.reads_windows())
    }

    /// Chunks worth pushing at once to [`StreamingPredictor::push_chunks`] so that every
    /// thread of rayon's pool encodes a batch (one where this runs on one of its workers).
    pub fn parallel_chunks(&self) -> usize {
        match &self.fast {
            Some(_) => FAST_BATCH_CHUNKS * encoder_wave(),
            None => 1,
        }
    }

    /// Predict the next chunk from its context windows (up to 20 × 61 × 26 values: fewer only for
    /// the last chunk, which is then padded as [`Tail::Predict`] pads it) and its words (one chunk's
    /// entry: 20 per-frame lists for ContextSeq2Seq, one list for WordsSeq2Seq). Returns the poses
    /// of the frames given (frames × 45, normalised).
    pub fn push_chunk(&mut self, windows: &[f32], words: Option<&ChunkWords>) -> Result<Vec<f32>> {
        let w = CONTEXT_LEN * AUDIO_DIM;
        let chunk = self.decoder.chunk;
        if windows.len() > chunk * w {
            return Err(ModelError::Input(format!(
                "a chunk takes 1 to {chunk} whole 61×26 context windows, got {} values",
                windows.len()
            )));
        }
        self.push_chunks(windows, words)
    }

    /// [`StreamingPredictor::push_chunk`] of several chunks at once: the context windows of whole
    /// 20-frame chunks, the last possibly shorter (then the sequence's last, padded as
    /// [`Tail::Predict`] pads it), and one words entry per chunk. Their encoders run in parallel
    /// (see [`StreamingPredictor::parallel_chunks`]); the poses are those of pushing the chunks one
    /// at a time, bit for bit.
    pub fn push_chunks(&mut self, windows: &[f32], words: Option<&ChunkWords>) -> Result<Vec<f32>> {
        self.push_frames(FrameInput::Windows(windows), words)
    }

    /// [`StreamingPredictor::push_chunks`] with the frames in either layout of [`FrameInput`]
    /// (the centre frames alone for a model that reads no more of the windows): the same poses.
    pub fn push_frames(
        &mut self,
        input: FrameInput,
        words: Option<&ChunkWords>,
    ) -> Result<Vec<f32>> {
        let g = self.generator;
        input.check(g)?;
        let n = input.frames();
        if n == 0 {
            return Err(ModelError::Input(
                "chunks take at least one frame, got none".into(),
            ));
        }
        let chunk = self.decoder.chunk;
        let chunks = n.div_ceil(chunk);
        g.check_words(words, n, chunks)?;
        let mut out = vec![0f32; chunks * chunk * POSE_DIM];
        g.run_chunks(
            self.fast.as_ref(),
            &mut self.decoder,
            input,
            words,
            chunks,
            encoder_wave(),
            &mut out,
        )?;
        out.truncate(n * POSE_DIM);
        Ok(out)
    }
}

/// Encoder batches run in parallel, one per thread, unless this is called from a rayon worker
/// (batch mode runs files in parallel): nested parallel work would let a waiting worker start
/// another file meanwhile, and the files in flight would no longer be bounded by the threads.
fn encoder_wave() -> usize {
    if rayon::current_thread_index().is_none() {
        rayon::current_num_threads().max(1)
    } else {
        1
    }
}

struct FastParts {
    encoder: FastModel,
    /// The attention's `enc_to_dec` (keys of all encoder states, once per chunk).
    keys: PackedLinear,
    /// `enc_dec_linear` (the decoder's initial state).
    enc_dec: PackedLinear,
    /// WordsSeq2Seq: the word encoder and the word attention's keys.
    word_encoder: Option<FastWordEncoder>,
}

impl FastParts {
    /// Pack `g`'s weights, or `None` where they are not on the CPU (then the candle path runs).
    fn new(g: &Generator) -> Result<Option<Self>> {
        let decoder = g.decoder();
        if !decoder.linear.weight().device().is_cpu() {
            return Ok(None);
        }
        let encoder = match g {
            Generator::Context(m) => FastModel::Context(FastContextEncoder::new(&m.encoder)?),
            Generator::Seq2Seq(m) => match &m.encoder {
                AudioEncoder::Frames(e) => FastModel::Frames(FastEncoder::new(e)?),
                AudioEncoder::Context(e) => FastModel::Context(FastContextEncoder::new(e)?),
            },
            Generator::Words(m) => FastModel::Frames(FastEncoder::new(&m.encoder)?),
        };
        let word_encoder = match (g, &decoder.word_attention) {
            (Generator::Words(m), Some(att)) => {
                Some(FastWordEncoder::new(&m.word_encoder, &att.enc_to_dec)?)
            }
            _ => None,
        };
        Ok(Some(Self {
            encoder,
            keys: pack_linear(&decoder.attention.enc_to_dec)?,
            enc_dec: pack_linear(&decoder.enc_dec_linear)?,
            word_encoder,
        }))
    }
}

/// The encoder outputs the decoder needs, per chunk, as plain arrays.
struct Encoded {
    keys: Vec<f32>,
    key_len: usize,
    h0: Vec<f32>,
    word_keys: Option<Vec<Vec<f32>>>,
}

/// ContextSeq2Seq's words-GRU features (20·C, 200), rows t·C + c, for the chunks' per-frame lists.
/// spec §6.2: the GRU is read at the last padded slot, so chunks are grouped by their padded width
/// and each group runs at exactly the width the original used for it.
fn context_words_last(
    m: &crate::context_seq2seq::ContextSeq2Seq,
    lists: &[Vec<Vec<i64>>],
    chunk: usize,
) -> Result<Tensor> {
    let dev = m.embedder.embeddings().device().clone();
    let count = lists.len();
    let mut widths: Vec<usize> = lists.iter().map(|l| l[0].len()).collect();
    widths.sort_unstable();
    widths.dedup();
    let mut parts = Vec::with_capacity(widths.len());
    let mut order = vec![0u32; chunk * count];
    let mut row = 0u32;
    for &width in &widths {
        let members: Vec<usize> = (0..count).filter(|&c| lists[c][0].len() == width).collect();
        // (T, B_g, W) ids: frame t of member g
        let mut ids = Vec::with_capacity(chunk * members.len() * width);
        for t in 0..chunk {
            for &c in &members {
                ids.extend_from_slice(&lists[c][t]);
                order[t * count + c] = row;
                row += 1;
            }
        }
        let ids = Tensor::from_vec(ids, (chunk, members.len(), width), &dev)?;
        parts.push(m.words_last_slot(&ids)?);
    }
    let all = Tensor::cat(&parts, 0)?;
    Ok(all.index_select(&Tensor::from_vec(order, chunk * count, &dev)?, 0)?)
}

/// WordsSeq2Seq's word encoder for many chunks in one batch, exactly as one chunk at a time: the
/// forward direction runs over the lists padded at the end (a state never sees later slots), the
/// backward direction over each list reversed and padded at the end, so no padding reaches a kept
/// state. Returns each chunk's (L, 1, 200) outputs, `None` for an empty list.
fn encode_chunk_words(
    m: &crate::words_seq2seq::WordsSeq2Seq,
    lists: &[Vec<i64>],
) -> Result<Vec<Option<Tensor>>> {
    let dev = m.word_embedder.embeddings().device().clone();
    let count = lists.len();
    let l_max = lists.iter().map(Vec::len).max().unwrap_or(0);
    if l_max == 0 {
        return Ok(vec![None; count]);
    }
    let mut fwd_ids = vec![0i64; l_max * count];
    let mut rev_ids = vec![0i64; l_max * count];
    for (c, ids) in lists.iter().enumerate() {
        for (p, &id) in ids.iter().enumerate() {
            fwd_ids[p * count + c] = id;
            rev_ids[(ids.len() - 1 - p) * count + c] = id;
        }
    }
    let embed = |ids: Vec<i64>| -> Result<Tensor> {
        Ok(candle_nn::Module::forward(
            &m.word_embedder,
            &Tensor::from_vec(ids, (l_max, count), &dev)?,
        )?)
    };
    let h0 = Tensor::zeros(
        (count, crate::context_encoder::WORD_DIM),
        candle_core::DType::F32,
        &dev,
    )?;
    let cell = |reverse: bool| {
        m.word_encoder
            .cell(0, reverse)
            .ok_or_else(|| ModelError::Input("the word encoder is not bidirectional".into()))
    };
    let fwd = cell(false)?.run(&embed(fwd_ids)?, &h0, false)?;
    let bwd = cell(true)?.run(&embed(rev_ids)?, &h0, false)?;
    lists
        .iter()
        .enumerate()
        .map(|(c, ids)| {
            let l = ids.len();
            if l == 0 {
                return Ok(None);
            }
            let f = fwd.narrow(0, 0, l)?.narrow(1, c, 1)?;
            let order = Tensor::from_vec((0..l as u32).rev().collect::<Vec<_>>(), l, &dev)?;
            let b = bwd
                .narrow(0, 0, l)?
                .narrow(1, c, 1)?
                .contiguous()?
                .index_select(&order, 0)?;
            Ok(Some(Tensor::cat(&[&f, &b], 2)?))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use candle_core::Device;

    use super::{ChunkWords, PrevPose, Tail};
    use crate::generator::{Generator, Hparams, ModelKind};

    /// A generator of `kind` with [`Generator::random_weights`] of `seed` (a vocabulary of 50).
    fn random_generator(kind: ModelKind, seed: u64) -> Generator {
        let hp = Hparams {
            kind,
            vocab_size: if kind.uses_words() { 50 } else { 0 },
            predicted_poses: 20,
            previous_poses: 10,
        };
        let weights = Generator::random_weights(&hp, seed).unwrap();
        Generator::from_weights(&hp, &weights, &Device::Cpu).unwrap()
    }

    /// Encoder batches run in parallel on the CPU kernels; the predictions do not depend on the
    /// number of threads (3 batches of 16 chunks and a tail, every kind).
    #[test]
    fn predictions_are_the_same_on_one_thread_and_on_several() {
        let frames: usize = 3 * 16 * 20 + 7;
        let windows: Vec<f32> = (0..frames * 61 * 26)
            .map(|i| ((i * 7919 % 1000) as f32 / 100.0) - 5.0)
            .collect();
        let chunks = frames.div_ceil(20);
        for kind in ModelKind::ALL {
            let generator = random_generator(kind, 9);
            let words = match kind {
                ModelKind::Context => Some(ChunkWords::PerFrame(
                    (0..chunks)
                        .map(|c| (0..20).map(|t| vec![((c + t) % 50) as i64]).collect())
                        .collect(),
                )),
                ModelKind::Words | ModelKind::WordsContext => Some(ChunkWords::PerChunk(
                    (0..chunks)
                        .map(|c| (0..c % 4).map(|k| ((c * 3 + k) % 50) as i64).collect())
                        .collect(),
                )),
                _ => None,
            };
            let run = |threads: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| {
                        generator.predict_with(
                            super::FrameInput::Windows(&windows),
                            words.as_ref(),
                            Tail::Predict,
                            true,
                            PrevPose::Average,
                            threads,
                        )
                    })
                    .unwrap()
            };
            let one = run(1);
            assert_eq!(one.frames, frames);
            assert_eq!(run(3), one, "{kind:?}");
            // The streaming predictor given many chunks at once (17, then the other 32 with the
            // short last one), its encoder batches in waves on the global pool: the same poses.
            let mut stream = super::StreamingPredictor::new(&generator, PrevPose::Average).unwrap();
            let w = 61 * 26;
            let split = 17;
            let part =
                |r: std::ops::Range<usize>| words.as_ref().map(|w| w.range(r.start, r.len()));
            let mut poses = stream
                .push_chunks(&windows[..split * 20 * w], part(0..split).as_ref())
                .unwrap();
            poses.extend(
                stream
                    .push_chunks(&windows[split * 20 * w..], part(split..chunks).as_ref())
                    .unwrap(),
            );
            // Bit for bit on the CPU kernels; candle's encoders (no AVX2) round differently for
            // different batch sizes.
            let kernels = crate::kernels::Isa::detect() != crate::kernels::Isa::Portable;
            let tolerance = if kernels { 0.0 } else { 1e-6 };
            let max_diff = poses
                .iter()
                .zip(&one.poses)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert_eq!(poses.len(), one.poses.len());
            assert!(max_diff <= tolerance, "{kind:?}: {max_diff}");
        }
    }

    /// Pushing the chunks one by one gives the batch prediction bit for bit, for every kind, a
    /// short last chunk included.
    #[test]
    fn the_streaming_predictor_equals_the_batch_prediction() {
        let frames: usize = 3 * 20 + 7;
        let windows: Vec<f32> = (0..frames * 61 * 26)
            .map(|i| ((i * 4253 % 997) as f32 / 90.0) - 5.0)
            .collect();
        let chunks = frames.div_ceil(20);
        let mut diffs = Vec::new();
        for kind in ModelKind::ALL {
            let generator = random_generator(kind, 4);
            let per_frame: Vec<Vec<Vec<i64>>> = (0..chunks)
                .map(|c| {
                    (0..20)
                        .map(|t| vec![((c * 5 + t) % 50) as i64, 0])
                        .collect()
                })
                .collect();
            let per_chunk: Vec<Vec<i64>> = (0..chunks)
                .map(|c| (0..c % 3 + 1).map(|k| ((c + k * 7) % 50) as i64).collect())
                .collect();
            let all = match kind {
                ModelKind::Context => Some(ChunkWords::PerFrame(per_frame.clone())),
                ModelKind::Words | ModelKind::WordsContext => {
                    Some(ChunkWords::PerChunk(per_chunk.clone()))
                }
                _ => None,
            };
            let batch = generator
                .predict(&windows, all.as_ref(), Tail::Predict)
                .unwrap();
            let mut stream = super::StreamingPredictor::new(&generator, PrevPose::Average).unwrap();
            let w = 61 * 26;
            let mut poses = Vec::new();
            for c in 0..chunks {
                let end = ((c + 1) * 20).min(frames);
                let words = match &all {
                    Some(ChunkWords::PerFrame(_)) => {
                        Some(ChunkWords::PerFrame(vec![per_frame[c].clone()]))
                    }
                    Some(ChunkWords::PerChunk(_)) => {
                        Some(ChunkWords::PerChunk(vec![per_chunk[c].clone()]))
                    }
                    None => None,
                };
                poses.extend(
                    stream
                        .push_chunk(&windows[c * 20 * w..end * w], words.as_ref())
                        .unwrap(),
                );
            }
            assert_eq!(poses.len(), frames * 45);
            let max_diff = poses
                .iter()
                .zip(&batch.poses)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            diffs.push((kind, max_diff));
        }
        // Bit for bit on the CPU kernels; without AVX2 candle's encoders run, whose products
        // round differently for different batch sizes.
        let kernels = crate::kernels::Isa::detect() != crate::kernels::Isa::Portable;
        let tolerance = if kernels { 0.0 } else { 1e-6 };
        assert!(diffs.iter().all(|d| d.1 <= tolerance), "{diffs:?}");
    }

    /// A model that reads only the centre frames, given only those (and the padding that
    /// continues them), predicts what it predicts from the whole windows, a short last chunk
    /// included; a model that reads the windows refuses them.
    #[test]
    fn centre_frames_alone_give_the_poses_of_the_windows() {
        let frames: usize = 2 * 16 * 20 + 13;
        let padding: [f32; 26] = std::array::from_fn(|j| if j == 0 { -36.0 } else { 0.25 });
        let mfcc: Vec<f32> = (0..frames * 26)
            .map(|i| ((i * 6007 % 1000) as f32 / 80.0) - 6.0)
            .collect();
        let frame = |k: isize| -> &[f32] {
            if (0..frames as isize).contains(&k) {
                &mfcc[k as usize * 26..(k as usize + 1) * 26]
            } else {
                &padding
            }
        };
        let windows: Vec<f32> = (0..frames as isize)
            .flat_map(|i| (i - 30..=i + 30).flat_map(move |k| frame(k).iter().copied()))
            .collect();
        let chunks = frames.div_ceil(20);
        let kernels = crate::kernels::Isa::detect() != crate::kernels::Isa::Portable;
        for kind in ModelKind::ALL {
            let generator = random_generator(kind, 11);
            let words = kind.uses_words().then(|| match kind {
                ModelKind::Context => ChunkWords::PerFrame(
                    (0..chunks)
                        .map(|c| (0..20).map(|t| vec![((c + 2 * t) % 50) as i64]).collect())
                        .collect(),
                ),
                _ => ChunkWords::PerChunk(
                    (0..chunks)
                        .map(|c| (0..c % 3).map(|k| ((c * 7 + k) % 50) as i64).collect())
                        .collect(),
                ),
            });
            let mut stream = super::StreamingPredictor::new(&generator, PrevPose::Average).unwrap();
            let centres = |r: std::ops::Range<usize>| super::FrameInput::Centres {
                frames: &mfcc[r.start * 20 * 26..(r.end * 20).min(frames) * 26],
                padding: &padding,
            };
            let part =
                |r: std::ops::Range<usize>| words.as_ref().map(|w| w.range(r.start, r.len()));
            if generator.reads_windows() {
                let refused = stream.push_frames(centres(0..chunks), part(0..chunks).as_ref());
                assert!(
                    refused.is_err_and(|e| e.to_string().contains("whole 61×26 context windows")),
                    "{kind:?}"
                );
                continue;
            }
            let batch = generator
                .predict(&windows, words.as_ref(), Tail::Predict)
                .unwrap();
            let split = 5;
            let mut poses = stream
                .push_frames(centres(0..split), part(0..split).as_ref())
                .unwrap();
            poses.extend(
                stream
                    .push_frames(centres(split..chunks), part(split..chunks).as_ref())
                    .unwrap(),
            );
            assert_eq!(poses.len(), batch.poses.len(), "{kind:?}");
            let max_diff = poses
                .iter()
                .zip(&batch.poses)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            // Bit for bit on the CPU kernels; candle's encoders round differently for different
            // batch sizes.
            assert!(
                max_diff <= if kernels { 0.0 } else { 1e-6 },
                "{kind:?}: {max_diff}"
            );
        }
    }

    /// The first chunk starts from the previous poses the model was trained with: `predict` is the
    /// original's AVERAGE_POSE start, `predict_from` with the normalised mean starts from zeros,
    /// which changes the first chunk's poses.
    #[test]
    fn the_first_chunk_starts_from_the_recorded_previous_poses() {
        let hp = Hparams {
            kind: ModelKind::Seq2Seq,
            vocab_size: 0,
            predicted_poses: 20,
            previous_poses: 10,
        };
        let weights = Generator::random_weights(&hp, 5).unwrap();
        let generator = Generator::from_weights(&hp, &weights, &Device::Cpu).unwrap();
        let windows: Vec<f32> = (0..40 * 61 * 26)
            .map(|i| ((i * 7919 % 1000) as f32 / 100.0) - 5.0)
            .collect();
        let original = generator.predict(&windows, None, Tail::Drop).unwrap();
        let average = generator
            .predict_from(&windows, None, Tail::Drop, PrevPose::Average)
            .unwrap();
        assert_eq!(original.poses, average.poses);
        let mean = generator
            .predict_from(&windows, None, Tail::Drop, PrevPose::NormalisedMean)
            .unwrap();
        let first_chunk_diff = original.poses[..20 * 45]
            .iter()
            .zip(&mean.poses[..20 * 45])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(first_chunk_diff > 1e-4, "{first_chunk_diff}");
    }

    /// The CPU-kernel encoders and the candle encoders give the same predictions for every model
    /// kind (Seq2Seq `--with_context` has no parity case of its own), with a predicted tail.
    #[test]
    fn the_kernel_encoders_match_the_candle_encoders_for_every_kind() {
        let frames = 67; // 3 full chunks and a 7-frame tail
        // unrelated windows, and true context windows of one sequence (whose first Linear the
        // kernels share between overlapping windows)
        let unrelated: Vec<f32> = (0..frames * 61 * 26)
            .map(|i| ((i * 7919 % 1000) as f32 / 100.0) - 5.0)
            .collect();
        let sequence: Vec<f32> = (0..(frames + 60) * 26)
            .map(|i| ((i * 4253 % 997) as f32 / 90.0) - 5.0)
            .collect();
        let context: Vec<f32> = (0..frames)
            .flat_map(|f| sequence[f * 26..(f + 61) * 26].iter().copied())
            .collect();
        for (kind, windows) in ModelKind::ALL
            .into_iter()
            .flat_map(|k| [(k, &unrelated), (k, &context)])
        {
            let generator = random_generator(kind, 3);
            let words = match kind {
                // chunk widths 1, 3, 2, 3 (one frame list per frame, padded with PAD = 0)
                ModelKind::Context => Some(ChunkWords::PerFrame(
                    [1usize, 3, 2, 3]
                        .iter()
                        .enumerate()
                        .map(|(c, &w)| {
                            (0..20)
                                .map(|t| {
                                    (0..w)
                                        .map(|k| {
                                            if k + t % 2 == w {
                                                0
                                            } else {
                                                ((c * 7 + t + k) % 50) as i64
                                            }
                                        })
                                        .collect()
                                })
                                .collect()
                        })
                        .collect(),
                )),
                // one empty word list
                ModelKind::Words | ModelKind::WordsContext => Some(ChunkWords::PerChunk(vec![
                    vec![3, 4, 5],
                    vec![],
                    vec![7; 9],
                    vec![1, 2],
                ])),
                ModelKind::Seq2Seq | ModelKind::Seq2SeqContext => None,
            };
            let fast = generator
                .predict_with(
                    super::FrameInput::Windows(windows),
                    words.as_ref(),
                    Tail::Predict,
                    true,
                    PrevPose::Average,
                    2,
                )
                .unwrap();
            let candle = generator
                .predict_with(
                    super::FrameInput::Windows(windows),
                    words.as_ref(),
                    Tail::Predict,
                    false,
                    PrevPose::Average,
                    2,
                )
                .unwrap();
            assert_eq!(fast.frames, frames);
            assert_eq!(candle.frames, frames);
            let err = fast
                .poses
                .iter()
                .zip(&candle.poses)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            let scale = candle.poses.iter().map(|v| v.abs()).fold(0.0, f32::max);
            eprintln!("{kind}: max abs difference {err:e} (scale {scale})");
            assert!(scale > 1e-3, "{kind}: degenerate test output");
            assert!(err < 2e-6, "{kind}: kernels and candle differ by {err:e}");
        }
    }
}
