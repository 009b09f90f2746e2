//! The encoders of every generator for CPU inference on the [`crate::kernels`]: the same maths as
//! the candle forwards ([`crate::encoder::Encoder`], [`crate::context_encoder::ContextEncoder`]),
//! batched over all chunks, with the weights packed once per prediction and no tensor per step.
//!
//! Layout: rows are chunk-major (row c·T + t is frame t of chunk c), which is the layout the
//! decoder reads its attention keys in, so nothing is transposed.

use candle_core::{DType, Result, Tensor};
use candle_nn::{Embedding, Linear};

use crate::context_encoder::ContextEncoder;
use crate::encoder::{AUDIO_DIM, CONTEXT_LEN, Encoder};
use crate::gru::{Gru, GruCell};
use crate::inference::FrameInput;
use crate::kernels::{Epilogue, PackedLinear, affine_relu, gru_update};

/// Windows whose context-position pipeline runs together (the activations of one position stay
/// in the L1/L2 cache; the weights, ~0.7 MB, in L2). A multiple of the AVX2 micro-kernel's 6 rows
/// (and of the narrow panel's 12), so that no tile ends in a short block of rows, whose few
/// accumulators leave the FMA units idle (32 rows, ending in 2, were ≈ 4 % slower: Threads in
/// docs/performance.md); any size gives the same bits.
const WINDOW_TILE: usize = 36;

fn to_vec(t: &Tensor) -> Result<Vec<f32>> {
    t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()
}

/// Pack a candle Linear (weight (out, in), optional bias).
pub fn pack_linear(l: &Linear) -> Result<PackedLinear> {
    let (n, k) = l.weight().dims2()?;
    let bias = l.bias().map(to_vec).transpose()?;
    Ok(PackedLinear::new(
        &to_vec(l.weight())?,
        n,
        k,
        bias.as_deref(),
    ))
}

/// One GRU direction: input projection (3H × I, with b_ih) and recurrent projection (3H × H,
/// with b_hh).
#[derive(Debug, Clone)]
struct PackedCell {
    ih: PackedLinear,
    hh: PackedLinear,
    hidden: usize,
}

impl PackedCell {
    fn new(cell: &GruCell) -> Result<Self> {
        let (rows, i) = cell.weight_ih.dims2()?;
        let hidden = cell.hidden();
        Ok(Self {
            ih: PackedLinear::new(
                &to_vec(&cell.weight_ih)?,
                rows,
                i,
                Some(&to_vec(&cell.bias_ih)?),
            ),
            hh: PackedLinear::new(
                &to_vec(&cell.weight_hh)?,
                rows,
                hidden,
                Some(&to_vec(&cell.bias_hh)?),
            ),
            hidden,
        })
    }
}

/// Scratch buffers reused across layers and calls.
#[derive(Debug, Default)]
struct Scratch {
    gi: Vec<f32>,
    gh: Vec<f32>,
    h: Vec<f32>,
}

/// Run one direction of a GRU layer over `t_len` steps for `batch` sequences from a zero state.
/// `gi` holds the input projections, row b·t_len + t of `gi_stride` values starting at
/// `gi_offset`; the state after step t goes to `out[(b·t_len + t)·out_stride + out_offset ..]`
/// when `out` is given as (out, out_stride, out_offset). The final states are left in `h`.
#[allow(clippy::too_many_arguments)]
fn run_direction(
    cell: &PackedCell,
    gi: &[f32],
    gi_stride: usize,
    gi_offset: usize,
    batch: usize,
    t_len: usize,
    reverse: bool,
    mut out: Option<(&mut [f32], usize, usize)>,
    gh: &mut Vec<f32>,
    h: &mut Vec<f32>,
) {
    let hd = cell.hidden;
    h.clear();
    h.resize(batch * hd, 0.0);
    gh.resize(batch * 3 * hd, 0.0);
    for s in 0..t_len {
        let t = if reverse { t_len - 1 - s } else { s };
        cell.hh.gemm(h, batch, hd, gh, 3 * hd, Epilogue::Bias);
        gru_update(
            &gi[t * gi_stride + gi_offset..],
            t_len * gi_stride,
            gh,
            h,
            hd,
        );
        if let Some((out, stride, offset)) = out.as_mut() {
            for (b, row) in h.chunks_exact(hd).enumerate() {
                let o = (b * t_len + t) * *stride + *offset;
                out[o..o + hd].copy_from_slice(row);
            }
        }
    }
}

/// A bidirectional GRU of any number of layers, packed.
#[derive(Debug, Clone)]
pub struct PackedBiGru {
    /// Per layer: the two directions' input projections stacked (6H × I) and the two cells.
    layers: Vec<(PackedLinear, [PackedCell; 2])>,
    hidden: usize,
}

impl PackedBiGru {
    /// Pack a bidirectional [`Gru`].
    pub fn new(gru: &Gru) -> Result<Self> {
        let hidden = gru.hidden();
        let mut layers = Vec::with_capacity(gru.num_layers());
        for l in 0..gru.num_layers() {
            let (Some(f), Some(b)) = (gru.cell(l, false), gru.cell(l, true)) else {
                candle_core::bail!("fast encoder: the GRU is not bidirectional");
            };
            let (rows, i) = f.weight_ih.dims2()?;
            let mut w = to_vec(&f.weight_ih)?;
            w.extend(to_vec(&b.weight_ih)?);
            let mut bias = to_vec(&f.bias_ih)?;
            bias.extend(to_vec(&b.bias_ih)?);
            let both = PackedLinear::new(&w, 2 * rows, i, Some(&bias));
            layers.push((both, [PackedCell::new(f)?, PackedCell::new(b)?]));
        }
        Ok(Self { layers, hidden })
    }

    /// `x`: `batch` sequences of `t_len` rows of the input size, chunk-major → (output
    /// (batch, t_len, 2H), last layer's [forward final; backward final] (batch, 2H)).
    fn forward(
        &self,
        x: &[f32],
        batch: usize,
        t_len: usize,
        scratch: &mut Scratch,
    ) -> (Vec<f32>, Vec<f32>) {
        let hd = self.hidden;
        let rows = batch * t_len;
        let mut input = std::borrow::Cow::Borrowed(x);
        let mut out = vec![0f32; rows * 2 * hd];
        for (both, cells) in &self.layers {
            let k = both.k();
            scratch.gi.resize(rows * 6 * hd, 0.0);
            both.gemm(&input, rows, k, &mut scratch.gi, 6 * hd, Epilogue::Bias);
            for (d, cell) in cells.iter().enumerate() {
                run_direction(
                    cell,
                    &scratch.gi,
                    6 * hd,
                    d * 3 * hd,
                    batch,
                    t_len,
                    d == 1,
                    Some((&mut out, 2 * hd, d * hd)),
                    &mut scratch.gh,
                    &mut scratch.h,
                );
            }
            input = std::borrow::Cow::Owned(std::mem::replace(&mut out, vec![0f32; rows * 2 * hd]));
        }
        let out = input.into_owned();
        // h_n of the last layer: forward state after step T−1, backward state after step 0
        let mut last = vec![0f32; batch * 2 * hd];
        for b in 0..batch {
            let f = (b * t_len + t_len - 1) * 2 * hd;
            last[b * 2 * hd..b * 2 * hd + hd].copy_from_slice(&out[f..f + hd]);
            let r = b * t_len * 2 * hd + hd;
            last[b * 2 * hd + hd..(b + 1) * 2 * hd].copy_from_slice(&out[r..r + hd]);
        }
        (out, last)
    }
}

/// Where the frames to encode come from: frames first..first+count of a sequence (`input`);
/// frames past its end continue with silence (spec §8 tail, [`FrameInput::extend_frame`]).
#[derive(Debug, Clone, Copy)]
pub struct WindowSource<'a> {
    /// The sequence's context windows or centre frames.
    pub input: FrameInput<'a>,
    /// First frame to encode.
    pub first: usize,
    /// Frames to encode (chunks × 20).
    pub count: usize,
}

impl WindowSource<'_> {
    /// The values of frames first+start .. first+start+len, contiguous (the input's width a
    /// frame): borrowed where they exist, else built into `buf`.
    fn tile<'b>(&'b self, start: usize, len: usize, buf: &'b mut Vec<f32>) -> &'b [f32] {
        let from = self.first + start;
        if from + len <= self.input.frames() {
            let w = self.input.width();
            return &self.input.values()[from * w..(from + len) * w];
        }
        buf.clear();
        for i in from..from + len {
            self.input.extend_frame(i, buf);
        }
        buf
    }

    /// The context windows of [`WindowSource::tile`]; the caller checked that the input has them
    /// ([`FrameInput::check`]).
    fn window_tile<'b>(&'b self, start: usize, len: usize, buf: &'b mut Vec<f32>) -> &'b [f32] {
        assert!(
            matches!(self.input, FrameInput::Windows(_)),
            "this encoder reads whole context windows"
        );
        self.tile(start, len, buf)
    }
}

/// Whether the `len` windows of `tile` ((len, 61, 26)) are consecutive context windows of one
/// sequence: position j + 1 of each window equals (bit for bit) position j of the next.
fn overlapping(tile: &[f32], len: usize) -> bool {
    let w = CONTEXT_LEN * AUDIO_DIM;
    (1..len).all(|i| {
        let prev = &tile[(i - 1) * w + AUDIO_DIM..i * w];
        let next = &tile[i * w..(i + 1) * w - AUDIO_DIM];
        prev.iter()
            .zip(next)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    })
}

/// The MFCC encoder ([`Encoder`]) packed: optional context GRU, highway, bi-GRU.
#[derive(Debug, Clone)]
pub struct FastEncoder {
    context_gru: Option<PackedCell>,
    highway0: PackedLinear,
    highway2: PackedLinear,
    rnn: PackedBiGru,
}

impl FastEncoder {
    /// Pack `e`.
    pub fn new(e: &Encoder) -> Result<Self> {
        let context_gru = match &e.context_gru {
            Some(g) => Some(PackedCell::new(
                g.cell(0, false).expect("context GRU has one layer"),
            )?),
            None => None,
        };
        Ok(Self {
            context_gru,
            highway0: pack_linear(&e.highway0)?,
            highway2: pack_linear(&e.highway2)?,
            rnn: PackedBiGru::new(&e.rnn)?,
        })
    }

    /// Encode `src.count` frames as chunks of `t_len` → (output (C, T, 300), [fwd; bwd] final
    /// states of the last layer (C, 300)).
    pub fn encode(&self, src: &WindowSource, t_len: usize) -> (Vec<f32>, Vec<f32>) {
        let frames = src.count;
        let mut scratch = Scratch::default();
        // the per-frame 26-d input: the centre frame, or the context GRU's final state
        let mut x = vec![0f32; frames * AUDIO_DIM];
        let mut buf = Vec::new();
        let mut start = 0;
        while start < frames {
            let len = WINDOW_TILE.min(frames - start);
            let dst = &mut x[start * AUDIO_DIM..(start + len) * AUDIO_DIM];
            match &self.context_gru {
                None => match src.input {
                    FrameInput::Centres { .. } => {
                        dst.copy_from_slice(src.tile(start, len, &mut buf))
                    }
                    FrameInput::Windows(_) => {
                        let mid = CONTEXT_LEN / 2;
                        for (d, w) in dst.chunks_exact_mut(AUDIO_DIM).zip(
                            src.tile(start, len, &mut buf)
                                .chunks_exact(CONTEXT_LEN * AUDIO_DIM),
                        ) {
                            d.copy_from_slice(&w[mid * AUDIO_DIM..(mid + 1) * AUDIO_DIM]);
                        }
                    }
                },
                Some(cell) => {
                    let tile = src.window_tile(start, len, &mut buf);
                    // GRU(26 → 26) over the 61 positions of each window; keep the final state
                    let rows = len * CONTEXT_LEN;
                    scratch.gi.resize(rows * 3 * AUDIO_DIM, 0.0);
                    cell.ih.gemm(
                        tile,
                        rows,
                        AUDIO_DIM,
                        &mut scratch.gi,
                        3 * AUDIO_DIM,
                        Epilogue::Bias,
                    );
                    run_direction(
                        cell,
                        &scratch.gi,
                        3 * AUDIO_DIM,
                        0,
                        len,
                        CONTEXT_LEN,
                        false,
                        None,
                        &mut scratch.gh,
                        &mut scratch.h,
                    );
                    dst.copy_from_slice(&scratch.h[..len * AUDIO_DIM]);
                }
            }
            start += len;
        }
        let hd = self.highway0.n();
        let mut h1 = vec![0f32; frames * hd];
        self.highway0
            .gemm(&x, frames, AUDIO_DIM, &mut h1, hd, Epilogue::BiasRelu);
        let mut h2 = vec![0f32; frames * hd];
        self.highway2
            .gemm(&h1, frames, hd, &mut h2, hd, Epilogue::BiasRelu);
        self.rnn.forward(&h2, frames / t_len, t_len, &mut scratch)
    }
}

/// ContextSeq2Seq's / Seq2Seq `--with_context`'s [`ContextEncoder`] packed.
#[derive(Debug, Clone)]
pub struct FastContextEncoder {
    /// The three highway Linears with each position's BatchNorm (alpha, beta).
    highway: Vec<(PackedLinear, Vec<f32>, Vec<f32>)>,
    context_gru: PackedCell,
    /// BatchNorm1d(150) after the context GRU, (alpha, beta) per feature.
    batch_norm: (Vec<f32>, Vec<f32>),
    merge: Option<PackedLinear>,
    words: Option<FastWords>,
    rnn: PackedBiGru,
}

/// ContextSeq2Seq's words GRU packed (spec §6.2): per frame, [forward state after all W slots;
/// backward state after only slot W−1] of the bidirectional GRU over the frame's word slots.
#[derive(Debug, Clone)]
struct FastWords {
    fwd: PackedCell,
    bwd_ih: PackedLinear,
    bwd_b_hh: Vec<f32>,
}

impl FastWords {
    fn new(gru: &Gru) -> Result<Self> {
        let (Some(f), Some(b)) = (gru.cell(0, false), gru.cell(0, true)) else {
            candle_core::bail!("fast encoder: the words GRU is not bidirectional");
        };
        let (rows, i) = b.weight_ih.dims2()?;
        Ok(Self {
            fwd: PackedCell::new(f)?,
            bwd_ih: PackedLinear::new(&to_vec(&b.weight_ih)?, rows, i, Some(&to_vec(&b.bias_ih)?)),
            bwd_b_hh: to_vec(&b.bias_hh)?,
        })
    }

    /// The words features (C·T, 200), chunk-major, for each chunk's T per-frame id lists (one
    /// common width per chunk, ids checked against the vocabulary). The input projections are
    /// those of each distinct word (the embedding of a word does not depend on its slot), so
    /// they are computed once per word instead of once per slot.
    fn words_last(&self, embedder: &Embedding, lists: &[Vec<Vec<i64>>]) -> Result<Vec<f32>> {
        let hd = self.fwd.hidden;
        let t_len = lists.first().map_or(0, Vec::len);
        let mut ids: Vec<u32> = lists
            .iter()
            .flatten()
            .flatten()
            .map(|&id| id as u32)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        let index = |id: i64| ids.binary_search(&(id as u32)).unwrap_or(0);
        let table = Tensor::from_slice(&ids, ids.len(), embedder.embeddings().device())?;
        let emb = to_vec(&embedder.embeddings().index_select(&table, 0)?)?;
        let d = ids.len();
        let e_dim = self.fwd.ih.k();
        let mut gi_f = vec![0f32; d * 3 * hd];
        self.fwd
            .ih
            .gemm(&emb, d, e_dim, &mut gi_f, 3 * hd, Epilogue::Bias);
        let mut gi_b = vec![0f32; d * 3 * hd];
        self.bwd_ih
            .gemm(&emb, d, e_dim, &mut gi_b, 3 * hd, Epilogue::Bias);

        let mut out = vec![0f32; lists.len() * t_len * 2 * hd];
        let mut widths: Vec<usize> = lists
            .iter()
            .map(|l| l.first().map_or(0, Vec::len))
            .collect();
        widths.sort_unstable();
        widths.dedup();
        let (mut gi, mut gh, mut h) = (Vec::new(), Vec::new(), Vec::new());
        for width in widths.into_iter().filter(|&w| w > 0) {
            // spec §6.2: chunks of one padded width run together at exactly that width
            let members: Vec<usize> = (0..lists.len())
                .filter(|&c| lists[c].first().map_or(0, Vec::len) == width)
                .collect();
            let rows = members.len() * t_len;
            let frame_ids = |slot: usize| {
                members
                    .iter()
                    .flat_map(move |&c| lists[c].iter().map(move |l| l[slot]))
            };
            h.clear();
            h.resize(rows * hd, 0.0);
            gh.resize(rows * 3 * hd, 0.0);
            for slot in 0..width {
                gi.clear();
                for id in frame_ids(slot) {
                    let r = index(id);
                    gi.extend_from_slice(&gi_f[r * 3 * hd..(r + 1) * 3 * hd]);
                }
                self.fwd
                    .hh
                    .gemm(&h, rows, hd, &mut gh, 3 * hd, Epilogue::Bias);
                gru_update(&gi, 3 * hd, &gh, &mut h, hd);
            }
            // backward direction: one step from the zero state on the last slot (W_hh·0 = 0)
            gi.clear();
            for id in frame_ids(width - 1) {
                let r = index(id);
                gi.extend_from_slice(&gi_b[r * 3 * hd..(r + 1) * 3 * hd]);
            }
            for row in gh.chunks_exact_mut(3 * hd) {
                row.copy_from_slice(&self.bwd_b_hh);
            }
            let mut hb = vec![0f32; rows * hd];
            gru_update(&gi, 3 * hd, &gh, &mut hb, hd);
            for (m, &c) in members.iter().enumerate() {
                for t in 0..t_len {
                    let (r, o) = (m * t_len + t, (c * t_len + t) * 2 * hd);
                    out[o..o + hd].copy_from_slice(&h[r * hd..(r + 1) * hd]);
                    out[o + hd..o + 2 * hd].copy_from_slice(&hb[r * hd..(r + 1) * hd]);
                }
            }
        }
        Ok(out)
    }
}

impl FastContextEncoder {
    /// Pack `e`.
    pub fn new(e: &ContextEncoder) -> Result<Self> {
        let highway = e
            .context_highway
            .iter()
            .map(|l| {
                let (alpha, beta) = l.batch_norm.eval_affine()?;
                Ok((pack_linear(&l.linear)?, to_vec(&alpha)?, to_vec(&beta)?))
            })
            .collect::<Result<Vec<_>>>()?;
        let (alpha, beta) = e.batch_norm.eval_affine()?;
        Ok(Self {
            highway,
            context_gru: PackedCell::new(
                e.context_gru
                    .cell(0, false)
                    .expect("context GRU has one layer"),
            )?,
            batch_norm: (to_vec(&alpha)?, to_vec(&beta)?),
            merge: e.merge_layer.as_ref().map(pack_linear).transpose()?,
            words: e.words_gru.as_ref().map(FastWords::new).transpose()?,
            rnn: PackedBiGru::new(&e.rnn)?,
        })
    }

    /// ContextSeq2Seq's words-GRU features (C·T, 200), chunk-major, for each chunk's T per-frame
    /// id lists padded as the original (spec §3.3).
    pub fn words_last(&self, embedder: &Embedding, lists: &[Vec<Vec<i64>>]) -> Result<Vec<f32>> {
        match &self.words {
            Some(w) => w.words_last(embedder, lists),
            None => candle_core::bail!("this encoder takes no words"),
        }
    }

    /// Encode `src.count` frames as chunks of `t_len`; `words_last` (frames × 200, chunk-major,
    /// the words GRU's last-slot output before ReLU) for ContextSeq2Seq → as [`FastEncoder::encode`].
    pub fn encode(
        &self,
        src: &WindowSource,
        t_len: usize,
        words_last: Option<&[f32]>,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let frames = src.count;
        let hd = self.context_gru.hidden;
        let mut audio = vec![0f32; frames * hd];
        let mut scratch = Scratch::default();
        let mut buf = Vec::new();
        let (mut a, mut b) = (vec![0f32; WINDOW_TILE * hd], vec![0f32; WINDOW_TILE * hd]);
        let mut gi = vec![0f32; WINDOW_TILE * 3 * hd];
        let mut frames_l0 = Vec::new();
        let wlen = CONTEXT_LEN * AUDIO_DIM;
        let mut start = 0;
        while start < frames {
            let len = WINDOW_TILE.min(frames - start);
            let tile = src.window_tile(start, len, &mut buf);
            scratch.h.clear();
            scratch.h.resize(len * hd, 0.0);
            scratch.gh.resize(len * 3 * hd, 0.0);
            // The first Linear sees only the MFCC frame, not its position: where the windows
            // overlap as context windows do (window w+1 = window w shifted by one frame), it runs
            // once per frame of the tile (len + 60) instead of once per position (61·len).
            let shared = overlapping(tile, len);
            if shared {
                let hw0 = &self.highway[0].0;
                // frames 0..=60: window 0; frame 60 + w: window w's last position
                frames_l0.resize((len + CONTEXT_LEN - 1) * hd, 0.0);
                hw0.gemm(
                    tile,
                    CONTEXT_LEN,
                    AUDIO_DIM,
                    &mut frames_l0,
                    hd,
                    Epilogue::Bias,
                );
                if len > 1 {
                    hw0.gemm(
                        &tile[wlen + (CONTEXT_LEN - 1) * AUDIO_DIM..],
                        len - 1,
                        wlen,
                        &mut frames_l0[CONTEXT_LEN * hd..],
                        hd,
                        Epilogue::Bias,
                    );
                }
            }
            for j in 0..CONTEXT_LEN {
                // spec §6.2: Linear, BatchNorm1d over the 61 positions (channel j), ReLU, ×3
                let epi = |l: usize| Epilogue::BiasAffineRelu {
                    alpha: self.highway[l].1[j],
                    beta: self.highway[l].2[j],
                };
                if shared {
                    // window w at position j is frame w + j
                    affine_relu(
                        &frames_l0[j * hd..(j + len) * hd],
                        self.highway[0].1[j],
                        self.highway[0].2[j],
                        &mut a[..len * hd],
                    );
                } else {
                    self.highway[0]
                        .0
                        .gemm(&tile[j * AUDIO_DIM..], len, wlen, &mut a, hd, epi(0));
                }
                self.highway[1].0.gemm(&a, len, hd, &mut b, hd, epi(1));
                self.highway[2].0.gemm(&b, len, hd, &mut a, hd, epi(2));
                // one step of the context GRU at position j for every window of the tile
                let cell = &self.context_gru;
                cell.ih.gemm(&a, len, hd, &mut gi, 3 * hd, Epilogue::Bias);
                if j == 0 {
                    // zero initial state: W_hh·0 + b_hh = b_hh
                    for row in scratch.gh.chunks_exact_mut(3 * hd).take(len) {
                        row.copy_from_slice(cell.hh.bias());
                    }
                } else {
                    cell.hh
                        .gemm(&scratch.h, len, hd, &mut scratch.gh, 3 * hd, Epilogue::Bias);
                }
                gru_update(&gi, 3 * hd, &scratch.gh, &mut scratch.h, hd);
            }
            // BatchNorm1d(150) and ReLU on the output at the last position
            let (alpha, beta) = &self.batch_norm;
            for (dst, src) in audio[start * hd..(start + len) * hd]
                .chunks_exact_mut(hd)
                .zip(scratch.h.chunks_exact(hd))
            {
                for (((d, s), al), be) in dst.iter_mut().zip(src).zip(alpha).zip(beta) {
                    *d = (s * al + be).max(0.0);
                }
            }
            start += len;
        }
        let merged = match (&self.merge, words_last) {
            (Some(merge), Some(words)) => {
                let wd = words.len() / frames.max(1);
                let cat_len = hd + wd;
                let mut cat = vec![0f32; frames * cat_len];
                for ((c, a), w) in cat
                    .chunks_exact_mut(cat_len)
                    .zip(audio.chunks_exact(hd))
                    .zip(words.chunks_exact(wd))
                {
                    c[..hd].copy_from_slice(a);
                    for (d, s) in c[hd..].iter_mut().zip(w) {
                        *d = s.max(0.0);
                    }
                }
                let mut m = vec![0f32; frames * merge.n()];
                merge.gemm(&cat, frames, cat_len, &mut m, merge.n(), Epilogue::Bias);
                m
            }
            (None, None) => audio,
            (Some(_), None) => candle_core::bail!("ContextSeq2Seq needs word ids"),
            (None, Some(_)) => candle_core::bail!("this encoder takes no words"),
        };
        Ok(self
            .rnn
            .forward(&merged, frames / t_len, t_len, &mut scratch))
    }
}

/// The distinct ids of `ids`, sorted, and their embedding rows (D × dim).
fn distinct_embeddings(
    embedder: &Embedding,
    ids: impl Iterator<Item = i64>,
) -> Result<(Vec<u32>, Vec<f32>)> {
    let mut ids: Vec<u32> = ids.map(|id| id as u32).collect();
    ids.sort_unstable();
    ids.dedup();
    if ids.is_empty() {
        return Ok((ids, Vec::new()));
    }
    let table = embedder.embeddings();
    let index = Tensor::from_slice(&ids, ids.len(), table.device())?;
    let rows = to_vec(&table.index_select(&index, 0)?)?;
    Ok((ids, rows))
}

/// WordsSeq2Seq's word encoder (bi-GRU over each chunk's word list, spec §6.3) and the word
/// attention's key projection, packed.
#[derive(Debug, Clone)]
pub struct FastWordEncoder {
    cells: [PackedCell; 2],
    keys: PackedLinear,
}

impl FastWordEncoder {
    /// Pack the bidirectional `word_encoder` and the word attention's `enc_to_dec`.
    pub fn new(word_encoder: &Gru, enc_to_dec: &Linear) -> Result<Self> {
        let (Some(f), Some(b)) = (word_encoder.cell(0, false), word_encoder.cell(0, true)) else {
            candle_core::bail!("fast encoder: the word encoder is not bidirectional");
        };
        Ok(Self {
            cells: [PackedCell::new(f)?, PackedCell::new(b)?],
            keys: pack_linear(enc_to_dec)?,
        })
    }

    /// Each chunk's projected word keys (L × 150; empty for an empty list), every chunk exactly
    /// as if encoded alone: the chunks run as one batch, a shorter list's state is kept only up
    /// to its own length, and the backward direction reads each list from its own end.
    pub fn word_keys(&self, embedder: &Embedding, lists: &[Vec<i64>]) -> Result<Vec<Vec<f32>>> {
        let hd = self.cells[0].hidden;
        let (ids, emb) = distinct_embeddings(embedder, lists.iter().flatten().copied())?;
        if ids.is_empty() {
            return Ok(vec![Vec::new(); lists.len()]);
        }
        let index = |id: i64| ids.binary_search(&(id as u32)).unwrap_or(0);
        let e_dim = self.cells[0].ih.k();
        let d = ids.len();
        let count = lists.len();
        let l_max = lists.iter().map(Vec::len).max().unwrap_or(0);
        // states of chunk c at position p: row offset[c] + p, [forward; backward]
        let mut offset = Vec::with_capacity(count + 1);
        offset.push(0);
        for l in lists {
            offset.push(offset.last().copied().unwrap_or(0) + l.len());
        }
        let total = offset[count];
        let mut states = vec![0f32; total * 2 * hd];
        let (mut gi, mut gh, mut h) = (Vec::new(), vec![0f32; count * 3 * hd], Vec::new());
        for (dir, cell) in self.cells.iter().enumerate() {
            let mut table = vec![0f32; d * 3 * hd];
            cell.ih
                .gemm(&emb, d, e_dim, &mut table, 3 * hd, Epilogue::Bias);
            h.clear();
            h.resize(count * hd, 0.0);
            for s in 0..l_max {
                // the slot read at step s (forward: s; backward: from the list's end)
                let pos = |l: usize| if dir == 0 { s } else { l.wrapping_sub(1 + s) };
                gi.clear();
                for list in lists {
                    // past its end a list's row is never kept: any input will do
                    let r = list.get(pos(list.len())).map_or(0, |&id| index(id));
                    gi.extend_from_slice(&table[r * 3 * hd..(r + 1) * 3 * hd]);
                }
                cell.hh.gemm(&h, count, hd, &mut gh, 3 * hd, Epilogue::Bias);
                gru_update(&gi, 3 * hd, &gh, &mut h, hd);
                for (c, list) in lists.iter().enumerate() {
                    if s < list.len() {
                        let o = (offset[c] + pos(list.len())) * 2 * hd + dir * hd;
                        states[o..o + hd].copy_from_slice(&h[c * hd..(c + 1) * hd]);
                    }
                }
            }
        }
        let kd = self.keys.n();
        let mut keys = vec![0f32; total * kd];
        self.keys
            .gemm(&states, total, 2 * hd, &mut keys, kd, Epilogue::Bias);
        Ok((0..count)
            .map(|c| keys[offset[c] * kd..offset[c + 1] * kd].to_vec())
            .collect())
    }
}
