//! Hand-written f32 kernels for CPU inference: a packed-weight matrix product `y = W x + b` for
//! many rows (register-blocked micro-kernels) and for one row (a blocked matrix-vector product),
//! and the GRU gate arithmetic with a vectorisable `exp`.
//!
//! Why not candle's matmul: the encoders run hundreds of small products (M ≤ 1200, N ≤ 450,
//! K ≤ 350) whose operation overhead, transposes and temporaries cost more than the arithmetic,
//! and libm's scalar `expf` in the gates was a large share of the time. The machine code is
//! chosen at run time (`is_x86_feature_detected!`): AVX-512F, AVX2 + FMA, or portable loops, so
//! the binary runs on any x86-64 (and other architectures through the portable loops).
//! Summation order differs from BLAS only by rounding (a few 1e-7 relative).

pub use isa::Isa;

/// Run the build of a kernel for the instruction set `$isa`: `x86::$avx512` or `x86::$avx2` (the
/// portable body compiled with those target features, see `isa_builds!`) or the portable
/// `$portable`. The instruction set is checked to be this CPU's before any of them runs.
macro_rules! on_isa {
    ($isa:expr, $avx512:ident, $avx2:ident, $portable:expr, ($($arg:expr),* $(,)?)) => {{
        let isa: Isa = $isa;
        assert!(isa.supported(), "{isa:?} is not supported by this CPU");
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX-512F, AVX2 and FMA (checked just above).
            Isa::Avx512 => unsafe { x86::$avx512($($arg),*) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            Isa::Avx2Fma => unsafe { x86::$avx2($($arg),*) },
            _ => $portable($($arg),*),
        }
    }};
}

/// Panel width (output columns per packed panel) of the kernels for `isa`.
fn panel_width(isa: Isa) -> usize {
    match isa {
        Isa::Avx512 => 32,
        Isa::Avx2Fma | Isa::Portable => 16,
    }
}

/// Rows of input per call of a gemm driver: about 96 KB of inputs, a multiple of every
/// micro-kernel's row count (4, 6, 8), at least one tile.
fn gemm_row_block(lda: usize) -> usize {
    const BYTES: usize = 96 * 1024;
    const TILE: usize = 24;
    (BYTES / (4 * lda.max(1)) / TILE * TILE).max(TILE)
}

/// What is done to `acc = W x` before it is stored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Epilogue {
    /// `acc + b`.
    Bias,
    /// `max(acc + b, 0)`.
    BiasRelu,
    /// `max((acc + b)·alpha + beta, 0)`: Linear, eval-mode BatchNorm of one channel, ReLU
    /// (the order of operations of [`crate::context_encoder::LinearWithBatchNorm`]).
    BiasAffineRelu {
        /// weight / sqrt(running_var + eps).
        alpha: f32,
        /// bias − running_mean·alpha.
        beta: f32,
    },
}

impl Epilogue {
    #[inline(always)]
    fn apply(self, v: f32) -> f32 {
        match self {
            Epilogue::Bias => v,
            Epilogue::BiasRelu => v.max(0.0),
            Epilogue::BiasAffineRelu { alpha, beta } => (v * alpha + beta).max(0.0),
        }
    }
}

/// A Linear layer's weight (out × in, PyTorch layout) packed into column panels: panel p holds,
/// for every input index k, the `nr` weights `W[p·nr + j][k]` (j < nr, zero-padded), so that the
/// micro-kernels read the weights as one contiguous stream. A last panel of at most nr/2 columns
/// is packed nr/2 wide (the narrow panel): for AVX-512 16 wide, the width of an AVX2 panel, which
/// the AVX2 kernels compute (450 outputs: 14·32 + 16 instead of 15·32 computed columns); for AVX2
/// 8 wide, computed one vector a row (450 = 28·16 + 8 instead of 29·16, 150 = 9·16 + 8 instead
/// of 10·16: the padding of the context encoder's products, 3.9 % of its multiply-adds, falls to
/// 1.2 %). Every column of a product then sums its inputs in order from zero with one FMA each,
/// whatever its panel or tile, so AVX-512 and AVX2 products are the same bits; the one-vector
/// product excepted, whose AVX-512 build sums even and odd inputs apart (the narrow panel too)
/// to keep more FMAs in flight.
#[derive(Debug, Clone)]
pub struct PackedLinear {
    isa: Isa,
    n: usize,
    k: usize,
    /// Full `nr`-wide panels; a narrow (nr/2-wide) panel follows them where `narrow`.
    full: usize,
    narrow: bool,
    data: Vec<f32>,
    bias: Vec<f32>,
}

impl PackedLinear {
    /// Pack `weight` (n rows of k values, row-major) and `bias` (n values, or none = zeros) for
    /// this CPU's instruction set.
    pub fn new(weight: &[f32], n: usize, k: usize, bias: Option<&[f32]>) -> Self {
        Self::with_isa(Isa::detect(), weight, n, k, bias)
    }

    /// [`PackedLinear::new`] for a chosen instruction set (which must be
    /// [`supported`](Isa::supported) when the product runs).
    pub fn with_isa(isa: Isa, weight: &[f32], n: usize, k: usize, bias: Option<&[f32]>) -> Self {
        assert_eq!(weight.len(), n * k, "weight is not {n}×{k}");
        let mut packed = Self::zeroed(isa, n, k, bias);
        let (nr, full) = (panel_width(isa), packed.full);
        for (row, w) in weight.chunks_exact(k.max(1)).enumerate().take(n) {
            let (p, j) = (row / nr, row % nr);
            // the narrow panel has rows of nr/2 values
            let (start, width) = if p < full {
                (p * k * nr, nr)
            } else {
                (full * k * nr, nr / 2)
            };
            for (kk, &v) in w.iter().enumerate() {
                packed.data[start + kk * width + j] = v;
            }
        }
        packed
    }

    /// [`PackedLinear::new`] (no bias) from the transposed weight `weight_t` (k rows of n values,
    /// row-major): each of its rows is copied whole into the panels, so packing a matrix whose
    /// rows are the product's depth (the inputs of a weight gradient) needs no transpose.
    pub fn from_transposed(weight_t: &[f32], n: usize, k: usize) -> Self {
        Self::from_transposed_with_isa(Isa::detect(), weight_t, n, k)
    }

    /// [`PackedLinear::from_transposed`] for a chosen instruction set.
    pub fn from_transposed_with_isa(isa: Isa, weight_t: &[f32], n: usize, k: usize) -> Self {
        assert_eq!(weight_t.len(), n * k, "transposed weight is not {k}×{n}");
        let mut packed = Self::zeroed(isa, n, k, None);
        let (nr, full) = (panel_width(packed.isa), packed.full);
        for (kk, row) in weight_t.chunks_exact(n.max(1)).enumerate().take(k) {
            for (p, cols) in row.chunks(nr).enumerate() {
                let start = if p < full {
                    p * k * nr + kk * nr
                } else {
                    full * k * nr + kk * nr / 2
                };
                packed.data[start..start + cols.len()].copy_from_slice(cols);
            }
        }
        packed
    }

    /// The panel layout for n × k weights under `isa`, the weights all zero.
    fn zeroed(isa: Isa, n: usize, k: usize, bias: Option<&[f32]>) -> Self {
        let nr = panel_width(isa);
        let rest = n % nr;
        let narrow = isa != Isa::Portable && rest > 0 && rest <= nr / 2;
        let full = if narrow { n / nr } else { n.div_ceil(nr) };
        let data = vec![0f32; full * k * nr + if narrow { k * nr / 2 } else { 0 }];
        let mut b = vec![0f32; (full + usize::from(narrow)) * nr];
        if let Some(bias) = bias {
            b[..n].copy_from_slice(&bias[..n]);
        }
        Self {
            isa,
            n,
            k,
            full,
            narrow,
            data,
            bias: b,
        }
    }

    /// Output size (rows of W).
    pub fn n(&self) -> usize {
        self.n
    }

    /// Input size (columns of W).
    pub fn k(&self) -> usize {
        self.k
    }

    /// The bias (n values; zeros when the layer has none).
    pub fn bias(&self) -> &[f32] {
        &self.bias[..self.n]
    }

    /// For each of the `m` input rows `a[i·lda .. i·lda + k]`, write `epi(W·row + b)` to
    /// `out[i·ldc .. i·ldc + n]`.
    pub fn gemm(
        &self,
        a: &[f32],
        m: usize,
        lda: usize,
        out: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        if m == 0 || self.n == 0 {
            return;
        }
        // The micro-kernels use raw pointers: check every row they read and write is in bounds.
        assert!(
            lda >= self.k && (m - 1) * lda + self.k <= a.len(),
            "gemm: input too short"
        );
        assert!(
            ldc >= self.n && (m - 1) * ldc + self.n <= out.len(),
            "gemm: output too short"
        );
        // No shortcut to `gemv` for one row: the micro-kernels compute every row with the same
        // operations whatever the number of rows, so a row's result does not depend on the batch
        // it is in (what makes chunk-by-chunk prediction equal the batched one bit for bit).
        // The drivers run each weight panel over all their rows, so they get the rows in blocks
        // whose inputs stay in the L2 cache while every panel passes over them.
        let block = gemm_row_block(lda);
        let mut r = 0;
        while r < m {
            let rows = block.min(m - r);
            let (a, out) = (&a[r * lda..], &mut out[r * ldc..]);
            match self.isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: packed for AVX-512 only where the CPU has it; the bounds are checked
                // above (these rows are a part of the m checked).
                Isa::Avx512 => unsafe { x86::gemm_avx512(self, a, rows, lda, out, ldc, epi) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: packed for AVX2 + FMA only where the CPU has both; bounds checked above.
                Isa::Avx2Fma => unsafe { x86::gemm_avx2(self, a, rows, lda, out, ldc, epi) },
                _ => self.gemm_portable(a, rows, lda, out, ldc, epi),
            }
            r += rows;
        }
    }

    /// `out = epi(W·x + b)` for one input vector.
    pub fn gemv(&self, x: &[f32], out: &mut [f32], epi: Epilogue) {
        assert!(x.len() >= self.k && out.len() >= self.n, "gemv: bad sizes");
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: packed for AVX-512 only where the CPU has it; the sizes are checked above.
            Isa::Avx512 => unsafe { x86::gemv_avx512(self, x, out, epi) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: packed for AVX2 + FMA only where the CPU has both; sizes checked above.
            Isa::Avx2Fma => unsafe { x86::gemv_avx2(self, x, out, epi) },
            _ => self.gemm_portable(x, 1, self.k, out, self.n, epi),
        }
    }

    /// Portable version: 4-row × 16-column tiles of independent accumulators.
    fn gemm_portable(
        &self,
        a: &[f32],
        m: usize,
        lda: usize,
        out: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        const NR: usize = 16;
        const MR: usize = 4;
        let k = self.k;
        for (p, panel) in self.data.chunks_exact(k * NR).enumerate() {
            let cols = NR.min(self.n - p * NR);
            let bias = &self.bias[p * NR..(p + 1) * NR];
            let mut r = 0;
            while r < m {
                let rows = MR.min(m - r);
                let mut acc = [[0f32; NR]; MR];
                for (kk, w) in panel.chunks_exact(NR).enumerate() {
                    for (i, acc_row) in acc.iter_mut().enumerate().take(rows) {
                        let av = a[(r + i) * lda + kk];
                        for (c, wv) in acc_row.iter_mut().zip(w) {
                            *c += av * wv;
                        }
                    }
                }
                for (i, acc_row) in acc.iter().enumerate().take(rows) {
                    let o = &mut out[(r + i) * ldc + p * NR..(r + i) * ldc + p * NR + cols];
                    for ((o, c), b) in o.iter_mut().zip(acc_row).zip(bias) {
                        *o = epi.apply(c + b);
                    }
                }
                r += rows;
            }
        }
    }
}

/// `out = max(x·alpha + beta, 0)` (the BatchNorm + ReLU of [`Epilogue::BiasAffineRelu`] on
/// values that already include the bias), with the same operations as the products' epilogue.
pub fn affine_relu(x: &[f32], alpha: f32, beta: f32, out: &mut [f32]) {
    on_isa!(
        Isa::detect(),
        affine_relu_fma,
        affine_relu_fma,
        affine_relu_impl::<false>,
        (x, alpha, beta, out)
    );
}

#[inline(always)]
fn affine_relu_impl<const FMA: bool>(x: &[f32], alpha: f32, beta: f32, out: &mut [f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = madd::<FMA>(v, alpha, beta).max(0.0);
    }
}

/// `a·b + c`: one fused multiply-add where the code is compiled for FMA, else a multiply and an
/// add (`f32::mul_add` without hardware FMA is a slow library call).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Cephes-style `exp` for f32 (about 1 ulp on [−87, 88]; inputs are clamped there), branch-free
/// so that loops over slices vectorise. 2ⁿ is built from the bits of the rounding sum.
#[inline(always)]
pub fn exp<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // round-to-nearest by the 1.5·2²³ trick (valid for |x·log2 e| < 2²²)
    const MAGIC: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = madd::<FMA>(x, LOG2E, MAGIC);
    let n = t - MAGIC;
    // x − n·ln 2 in two parts (Cephes C1 + C2 = ln 2)
    let r = madd::<FMA>(n, -0.693_359_4, x);
    let r = madd::<FMA>(n, 2.121_944_4e-4, r);
    let mut p = 1.987_569_1e-4_f32;
    p = madd::<FMA>(p, r, 1.398_199_9e-3);
    p = madd::<FMA>(p, r, 8.333_452e-3);
    p = madd::<FMA>(p, r, 4.166_579_6e-2);
    p = madd::<FMA>(p, r, 1.666_666_5e-1);
    p = madd::<FMA>(p, r, 0.5); // Cephes 5.0000001201e-1 rounds to 0.5 in f32
    let y = madd::<FMA>(p, r * r, r) + 1.0;
    let bits = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    y * f32::from_bits((bits.wrapping_add(127) << 23) as u32)
}

/// The logistic function 1 / (1 + e^−x) with [`exp`].
#[inline(always)]
pub fn sigmoid<const FMA: bool>(x: f32) -> f32 {
    1.0 / (1.0 + exp::<FMA>(-x))
}

/// tanh x = 2·σ(2x) − 1 with [`exp`] (as [`crate::cpu::tanh`]).
#[inline(always)]
pub fn tanh<const FMA: bool>(x: f32) -> f32 {
    2.0 / (1.0 + exp::<FMA>(-2.0 * x)) - 1.0
}

/// The GRU maths of one hidden unit (spec §6): from its input projection gi = [r, z, n] (b_ih
/// included), recurrent projection gh (b_hh included) and state h, the gates r, z, n and the new
/// state (1 − z)·n + z·h, written n + z·(h − n). The one home of these formulas in the kernels.
#[inline(always)]
fn gru_gates<const FMA: bool>(gi: [f32; 3], gh: [f32; 3], h: f32) -> (f32, f32, f32, f32) {
    let r = sigmoid::<FMA>(gi[0] + gh[0]);
    let z = sigmoid::<FMA>(gi[1] + gh[1]);
    let n = tanh::<FMA>(gi[2] + r * gh[2]);
    (r, z, n, n + z * (h - n))
}

/// One GRU update per row (spec §6 GRU maths): for each of the `rows` rows, `gi` (3H, input
/// projection incl. b_ih), `gh` (3H, recurrent projection incl. b_hh) and the state `h` (H),
/// updated in place. Rows of `gi` are `gi_stride` apart, rows of `gh` 3H and of `h` H.
pub fn gru_update(gi: &[f32], gi_stride: usize, gh: &[f32], h: &mut [f32], hidden: usize) {
    gru_update_with(Isa::detect(), gi, gi_stride, gh, h, hidden);
}

/// [`gru_update`] compiled for `isa`, which must be [`supported`](Isa::supported).
fn gru_update_with(
    isa: Isa,
    gi: &[f32],
    gi_stride: usize,
    gh: &[f32],
    h: &mut [f32],
    hidden: usize,
) {
    let rows = h.len() / hidden.max(1);
    assert!(gh.len() >= rows * 3 * hidden, "gru_update: gh too short");
    assert!(
        rows == 0 || (rows - 1) * gi_stride + 3 * hidden <= gi.len(),
        "gru_update: gi too short"
    );
    on_isa!(
        isa,
        gru_update_avx512,
        gru_update_avx2,
        gru_update_impl::<false, 8>,
        (gi, gi_stride, gh, h, hidden)
    );
}

/// Hidden units a pass of [`gru_update`]'s loop computes: fixed-size blocks, whose independent
/// `exp` and division chains the compiler interleaves (about a quarter faster than a loop over
/// the units on the Zen 5 machine of docs/performance.md: 24 units = three AVX2 vectors, 16 one
/// AVX-512 vector; scalar builds 8).
const GATE_BLOCK_AVX2: usize = 24;
const GATE_BLOCK_AVX512: usize = 16;

#[inline(always)]
fn gru_update_impl<const FMA: bool, const B: usize>(
    gi: &[f32],
    gi_stride: usize,
    gh: &[f32],
    h: &mut [f32],
    hd: usize,
) {
    for (row, hrow) in h.chunks_exact_mut(hd).enumerate() {
        let gi = &gi[row * gi_stride..row * gi_stride + 3 * hd];
        let gh = &gh[row * 3 * hd..(row + 1) * 3 * hd];
        if hd < B {
            for j in 0..hd {
                hrow[j] = gru_gates::<FMA>(
                    [gi[j], gi[hd + j], gi[2 * hd + j]],
                    [gh[j], gh[hd + j], gh[2 * hd + j]],
                    hrow[j],
                )
                .3;
            }
            continue;
        }
        // The row's last units as the block that ends at the row's end, computed before the
        // blocks before it overwrite the states it reads; every unit from its own inputs, so a
        // unit computed twice has the same value both times.
        let whole = hd / B * B;
        let tail = if whole < hd {
            Some(gru_block::<FMA, B>(gi, gh, hrow, hd, hd - B))
        } else {
            None
        };
        for j in (0..whole).step_by(B) {
            let out = gru_block::<FMA, B>(gi, gh, hrow, hd, j);
            hrow[j..j + B].copy_from_slice(&out);
        }
        if let Some(tail) = tail {
            hrow[whole..].copy_from_slice(&tail[B - (hd - whole)..]);
        }
    }
}

/// The new states of units j..j + B of a row of [`gru_update`] ([`gru_gates`]): `gi`, `gh` the
/// row's 3·hd projections, `h` its hd states.
#[inline(always)]
fn gru_block<const FMA: bool, const B: usize>(
    gi: &[f32],
    gh: &[f32],
    h: &[f32],
    hd: usize,
    j: usize,
) -> [f32; B] {
    let (r, z, n) = (
        block::<B>(gi, j),
        block::<B>(gi, hd + j),
        block::<B>(gi, 2 * hd + j),
    );
    let (hr, hz, hn) = (
        block::<B>(gh, j),
        block::<B>(gh, hd + j),
        block::<B>(gh, 2 * hd + j),
    );
    let state = block::<B>(h, j);
    let mut out = [0f32; B];
    for (l, o) in out.iter_mut().enumerate() {
        *o = gru_gates::<FMA>([r[l], z[l], n[l]], [hr[l], hz[l], hn[l]], state[l]).3;
    }
    out
}

/// The B values of `v` from `at`.
#[inline(always)]
fn block<const B: usize>(v: &[f32], at: usize) -> &[f32; B] {
    v[at..at + B].try_into().expect("B values")
}

/// The GRU update of training (spec §6 GRU maths) for `rows` rows: as [`gru_update`], and each
/// row's gates r, z, n and W_hn h + b_hn are written to `gates` (4H per row) for the backward.
/// `gi` rows are 3H apart.
pub fn gru_train_update(gi: &[f32], gh: &[f32], h: &mut [f32], gates: &mut [f32], hidden: usize) {
    let rows = h.len() / hidden.max(1);
    assert!(
        gi.len() >= rows * 3 * hidden
            && gh.len() >= rows * 3 * hidden
            && gates.len() >= rows * 4 * hidden,
        "gru_train_update: buffers too short"
    );
    on_isa!(
        Isa::detect(),
        gru_train_update_avx512,
        gru_train_update_avx2,
        gru_train_update_impl::<false>,
        (gi, gh, h, gates, hidden)
    );
}

/// The backward of [`gru_train_update`] for `rows` rows: from the saved `gates` (4H per row), the
/// states the step started from `h_prev` (H per row), the gradient reaching the step's output
/// (`dh` + `d_out`), write dgi = [da_r, da_z, da_n] and dgh = [da_r, da_z, da_n·r] (3H per row)
/// and leave in `dh` the part of dh_prev that does not go through W_hh (dh·z).
pub fn gru_train_backward(
    gates: &[f32],
    h_prev: &[f32],
    d_out: &[f32],
    dh: &mut [f32],
    dgi: &mut [f32],
    dgh: &mut [f32],
    hidden: usize,
) {
    let rows = dh.len() / hidden.max(1);
    assert!(
        gates.len() >= rows * 4 * hidden
            && h_prev.len() >= rows * hidden
            && d_out.len() >= rows * hidden
            && dgi.len() >= rows * 3 * hidden
            && dgh.len() >= rows * 3 * hidden,
        "gru_train_backward: buffers too short"
    );
    on_isa!(
        Isa::detect(),
        gru_train_backward_avx512,
        gru_train_backward_avx2,
        gru_train_backward_impl,
        (gates, h_prev, d_out, dh, dgi, dgh, hidden)
    );
}

#[inline(always)]
fn gru_train_backward_impl(
    gates: &[f32],
    h_prev: &[f32],
    d_out: &[f32],
    dh: &mut [f32],
    dgi: &mut [f32],
    dgh: &mut [f32],
    hd: usize,
) {
    for (row, dh_row) in dh.chunks_exact_mut(hd).enumerate() {
        let g = &gates[row * 4 * hd..(row + 1) * 4 * hd];
        let (g_r, rest) = g.split_at(hd);
        let (g_z, rest) = rest.split_at(hd);
        let (g_n, g_ghn) = rest.split_at(hd);
        let hp = &h_prev[row * hd..(row + 1) * hd];
        let ds = &d_out[row * hd..(row + 1) * hd];
        let gi = &mut dgi[row * 3 * hd..(row + 1) * 3 * hd];
        let (gi_r, rest) = gi.split_at_mut(hd);
        let (gi_z, gi_n) = rest.split_at_mut(hd);
        let gh = &mut dgh[row * 3 * hd..(row + 1) * 3 * hd];
        let (gh_r, rest) = gh.split_at_mut(hd);
        let (gh_z, gh_n) = rest.split_at_mut(hd);
        for j in 0..hd {
            let (r, z, n, ghn) = (g_r[j], g_z[j], g_n[j], g_ghn[j]);
            let d = dh_row[j] + ds[j];
            let da_n = d * (1.0 - z) * (1.0 - n * n);
            let da_z = d * (hp[j] - n) * z * (1.0 - z);
            let da_r = da_n * ghn * r * (1.0 - r);
            gi_r[j] = da_r;
            gi_z[j] = da_z;
            gi_n[j] = da_n;
            gh_r[j] = da_r;
            gh_z[j] = da_z;
            gh_n[j] = da_n * r;
            dh_row[j] = d * z;
        }
    }
}

/// The decoder's attention in training (spec §6.1) for `rows` rows: each row's `t_len` keys
/// (t_len × H, row after row in `keys`) are scored against its state `h` (H), the softmax of the
/// scores is written to `weights` (t_len per row, kept for the backward) and the weighted sum of
/// the keys to `context` (H per row, rows `ldc` apart).
pub fn attention_train_forward(
    keys: &[f32],
    h: &[f32],
    weights: &mut [f32],
    context: &mut [f32],
    ldc: usize,
    t_len: usize,
    hidden: usize,
) {
    let rows = h.len() / hidden.max(1);
    assert!(
        keys.len() >= rows * t_len * hidden
            && weights.len() >= rows * t_len
            && ldc >= hidden
            && (rows == 0 || (rows - 1) * ldc + hidden <= context.len()),
        "attention_train_forward: buffers too short"
    );
    on_isa!(
        Isa::detect(),
        attention_train_forward_avx512,
        attention_train_forward_avx2,
        attention_train_forward_impl::<false>,
        (keys, h, weights, context, ldc, t_len, hidden)
    );
}

/// The backward of [`attention_train_forward`]: from the gradient of each row's context `dc`
/// (H per row, rows `ldd` apart), add the gradient of its state to `dh` (H per row) and of its
/// keys to `dkeys` (t_len × H per row). With a = softmax(s), s_t = K_t·h and c = Σ a_t K_t:
/// ds_t = a_t (K_t·dc − Σ_u a_u K_u·dc), dh += Σ ds_t K_t, dK_t += a_t dc + ds_t h.
#[allow(clippy::too_many_arguments)]
pub fn attention_train_backward(
    keys: &[f32],
    h: &[f32],
    weights: &[f32],
    dc: &[f32],
    ldd: usize,
    dh: &mut [f32],
    dkeys: &mut [f32],
    t_len: usize,
    hidden: usize,
) {
    let rows = h.len() / hidden.max(1);
    assert!(
        keys.len() >= rows * t_len * hidden
            && dkeys.len() >= rows * t_len * hidden
            && weights.len() >= rows * t_len
            && dh.len() >= rows * hidden
            && ldd >= hidden
            && (rows == 0 || (rows - 1) * ldd + hidden <= dc.len()),
        "attention_train_backward: buffers too short"
    );
    on_isa!(
        Isa::detect(),
        attention_train_backward_avx512,
        attention_train_backward_avx2,
        attention_train_backward_impl::<false>,
        (keys, h, weights, dc, ldd, dh, dkeys, t_len, hidden)
    );
}

/// Dot product. `FMA` selects the AVX2 + FMA version, which callers ask for only where the CPU
/// has both (inside a build for AVX2 or AVX-512, or after detecting them); otherwise eight
/// independent accumulators. Summation order differs from BLAS only by rounding.
#[inline(always)]
pub(crate) fn dot<const FMA: bool>(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if FMA {
        // SAFETY: `FMA` is true only where the CPU has AVX2 and FMA (the contract above).
        return unsafe { x86::dot_avx2_fma(a, b) };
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

/// The decoder's attention for one state (spec §6.1), the one home of its formulas: the keys
/// (T × H, row-major, H = `h.len()`) scored by `h`, their softmax written to `weights` (T values)
/// and the weighted sum of the keys to `out` (H). No keys give a zero context (the original fails
/// there, spec §3.3). `FMA` as for [`dot`].
#[inline(always)]
pub(crate) fn attend<const FMA: bool>(
    keys: &[f32],
    h: &[f32],
    weights: &mut [f32],
    out: &mut [f32],
) {
    let hd = h.len();
    out.fill(0.0);
    if keys.is_empty() || hd == 0 {
        return;
    }
    for (s, k) in weights.iter_mut().zip(keys.chunks_exact(hd)) {
        *s = dot::<FMA>(k, h);
    }
    let max = weights.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for s in weights.iter_mut() {
        *s = (*s - max).exp();
        sum += *s;
    }
    for (s, k) in weights.iter_mut().zip(keys.chunks_exact(hd)) {
        *s /= sum;
        for (o, v) in out.iter_mut().zip(k) {
            *o += *s * v;
        }
    }
}

#[inline(always)]
fn attention_train_forward_impl<const FMA: bool>(
    keys: &[f32],
    h: &[f32],
    weights: &mut [f32],
    context: &mut [f32],
    ldc: usize,
    t_len: usize,
    hd: usize,
) {
    for (row, h_row) in h.chunks_exact(hd).enumerate() {
        attend::<FMA>(
            &keys[row * t_len * hd..(row + 1) * t_len * hd],
            h_row,
            &mut weights[row * t_len..(row + 1) * t_len],
            &mut context[row * ldc..row * ldc + hd],
        );
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn attention_train_backward_impl<const FMA: bool>(
    keys: &[f32],
    h: &[f32],
    weights: &[f32],
    dc: &[f32],
    ldd: usize,
    dh: &mut [f32],
    dkeys: &mut [f32],
    t_len: usize,
    hd: usize,
) {
    let mut da = vec![0f32; t_len];
    for (row, h_row) in h.chunks_exact(hd).enumerate() {
        let k_row = &keys[row * t_len * hd..(row + 1) * t_len * hd];
        let dk_row = &mut dkeys[row * t_len * hd..(row + 1) * t_len * hd];
        let a = &weights[row * t_len..(row + 1) * t_len];
        let dc_row = &dc[row * ldd..row * ldd + hd];
        let dh_row = &mut dh[row * hd..(row + 1) * hd];
        let mut mean = 0f32;
        for ((d, k), at) in da.iter_mut().zip(k_row.chunks_exact(hd)).zip(a) {
            *d = dot::<FMA>(k, dc_row);
            mean += at * *d;
        }
        for (((d, k), dk), at) in da
            .iter()
            .zip(k_row.chunks_exact(hd))
            .zip(dk_row.chunks_exact_mut(hd))
            .zip(a)
        {
            let ds = at * (d - mean);
            for j in 0..hd {
                dh_row[j] += ds * k[j];
                dk[j] += at * dc_row[j] + ds * h_row[j];
            }
        }
    }
}

#[inline(always)]
fn gru_train_update_impl<const FMA: bool>(
    gi: &[f32],
    gh: &[f32],
    h: &mut [f32],
    gates: &mut [f32],
    hd: usize,
) {
    for (row, hrow) in h.chunks_exact_mut(hd).enumerate() {
        let gi = &gi[row * 3 * hd..(row + 1) * 3 * hd];
        let gh = &gh[row * 3 * hd..(row + 1) * 3 * hd];
        let g = &mut gates[row * 4 * hd..(row + 1) * 4 * hd];
        let (gi_r, rest) = gi.split_at(hd);
        let (gi_z, gi_n) = rest.split_at(hd);
        let (gh_r, rest) = gh.split_at(hd);
        let (gh_z, gh_n) = rest.split_at(hd);
        let (g_r, rest) = g.split_at_mut(hd);
        let (g_z, rest) = rest.split_at_mut(hd);
        let (g_n, g_ghn) = rest.split_at_mut(hd);
        for j in 0..hd {
            let (r, z, n, h) = gru_gates::<FMA>(
                [gi_r[j], gi_z[j], gi_n[j]],
                [gh_r[j], gh_z[j], gh_n[j]],
                hrow[j],
            );
            hrow[j] = h;
            g_r[j] = r;
            g_z[j] = z;
            g_n[j] = n;
            g_ghn[j] = gh_n[j];
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{
        Epilogue, GATE_BLOCK_AVX2, GATE_BLOCK_AVX512, PackedLinear, affine_relu_impl,
        attention_train_backward_impl, attention_train_forward_impl, gru_train_backward_impl,
        gru_train_update_impl, gru_update_impl,
    };

    /// The driver of a packed product, one body for every instruction set: panel `$panel` of
    /// `$p` (`$nr` columns, the last possibly fewer) over the `$m` rows of `$a`, in blocks of `$mr`
    /// rows through `$micro::<$mr>`, then the rows left in one call (`$micro::<R>`, R one of
    /// `$rest`). Expands to unsafe calls: the caller checked `m` rows of `lda` ≥ k inputs and
    /// `ldc` ≥ n outputs.
    macro_rules! gemm_panel {
        ($micro:ident, $nr:expr, $mr:expr, [$($rest:literal)*],
         $p:expr, $panel:expr, $a:expr, $m:expr, $lda:expr, $out:expr, $ldc:expr, $epi:expr) => {{
            let (p, panel, k) = ($p, $panel, $p.k);
            let cols = $nr.min(p.n - panel * $nr);
            let w = p.data.as_ptr().add(panel * k * $nr);
            let bias = p.bias.as_ptr().add(panel * $nr);
            let (ap, o) = ($a.as_ptr(), $out.as_mut_ptr().add(panel * $nr));
            let mut r = 0;
            while r + $mr <= $m {
                $micro::<{ $mr }>(
                    ap.add(r * $lda),
                    $lda,
                    w,
                    k,
                    bias,
                    o.add(r * $ldc),
                    $ldc,
                    cols,
                    $epi,
                );
                r += $mr;
            }
            let (ar, or) = (ap.add(r * $lda), o.add(r * $ldc));
            match $m - r {
                $($rest => $micro::<$rest>(ar, $lda, w, k, bias, or, $ldc, cols, $epi),)*
                _ => {}
            }
        }};
    }

    /// The microkernel of a packed product, one body for every instruction set: `$name::<MR>`
    /// computes MR rows × `$vecs`·`$lanes` columns of a panel. Per input index, `$vecs`
    /// `$lanes`-wide weight loads serve MR broadcast rows (`$vecs`·MR accumulators), `$unroll`
    /// input indices a pass, the rest one at a time (each accumulator sums in the order of the
    /// inputs either way); then the bias, the epilogue, and the store of the first `cols`
    /// columns.
    macro_rules! micro_kernel {
        ($name:ident, $features:literal, $lanes:literal, $vecs:literal, $unroll:literal,
         ($zero:ident, $load:ident, $set1:ident, $fmadd:ident, $add:ident, $epi:ident,
         $store:ident)) => {
            #[inline]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments, clippy::int_plus_one)]
            unsafe fn $name<const MR: usize>(
                a: *const f32,
                lda: usize,
                w: *const f32,
                k: usize,
                bias: *const f32,
                out: *mut f32,
                ldc: usize,
                cols: usize,
                epi: Epilogue,
            ) {
                const V: usize = $vecs;
                const NR: usize = V * $lanes;
                let mut acc = [[$zero(); V]; MR];
                // SAFETY: the caller guarantees MR rows of k inputs at `a` (stride lda), a k × NR
                // panel at `w`, NR biases, and MR output rows of `cols` values at `out` (stride
                // ldc).
                unsafe {
                    let mut kk = 0;
                    while kk + $unroll <= k {
                        let mut b = [[$zero(); V]; $unroll];
                        for (u, b_u) in b.iter_mut().enumerate() {
                            let wp = w.add((kk + u) * NR);
                            for (v, b_uv) in b_u.iter_mut().enumerate() {
                                *b_uv = $load(wp.add(v * $lanes));
                            }
                        }
                        for (r, acc_r) in acc.iter_mut().enumerate() {
                            let ar = a.add(r * lda + kk);
                            for (u, b_u) in b.iter().enumerate() {
                                let av = $set1(*ar.add(u));
                                for (acc_rv, b_uv) in acc_r.iter_mut().zip(b_u) {
                                    *acc_rv = $fmadd(av, *b_uv, *acc_rv);
                                }
                            }
                        }
                        kk += $unroll;
                    }
                    // at most `$unroll` − 1 input indices left
                    if $unroll > 1 && kk < k {
                        let wp = w.add(kk * NR);
                        let mut b = [$zero(); V];
                        for (v, b_v) in b.iter_mut().enumerate() {
                            *b_v = $load(wp.add(v * $lanes));
                        }
                        for (r, acc_r) in acc.iter_mut().enumerate() {
                            let av = $set1(*a.add(r * lda + kk));
                            for (acc_rv, b_v) in acc_r.iter_mut().zip(&b) {
                                *acc_rv = $fmadd(av, *b_v, *acc_rv);
                            }
                        }
                    }
                    let mut b = [$zero(); V];
                    for (v, b_v) in b.iter_mut().enumerate() {
                        *b_v = $load(bias.add(v * $lanes));
                    }
                    for (r, acc_r) in acc.iter().enumerate() {
                        let o = out.add(r * ldc);
                        for (v, (acc_rv, b_v)) in acc_r.iter().zip(&b).enumerate() {
                            $store(
                                o.add(v * $lanes),
                                $epi($add(*acc_rv, *b_v), epi),
                                cols.saturating_sub(v * $lanes),
                            );
                        }
                    }
                }
            }
        };
    }

    /// G panels of a packed product for one input vector, one body for every instruction set:
    /// `$name::<G>`, panels of `$vecs`·`$lanes` columns, with `$sets` accumulator sets that take
    /// the input indices in turn (each set's sums in the order of its indices), summed at the
    /// end; the bias, the epilogue, and the store of the first `cols` columns.
    macro_rules! gemv_group {
        ($name:ident, $features:literal, $lanes:literal, $vecs:literal, $sets:literal,
         ($zero:ident, $load:ident, $set1:ident, $fmadd:ident, $add:ident, $epi:ident,
         $store:ident)) => {
            #[inline]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments, clippy::int_plus_one)]
            unsafe fn $name<const G: usize>(
                w: *const f32,
                panel_len: usize,
                x: *const f32,
                k: usize,
                bias: *const f32,
                out: *mut f32,
                cols: usize,
                epi: Epilogue,
            ) {
                const V: usize = $vecs;
                const NR: usize = V * $lanes;
                let mut acc = [[[$zero(); V]; $sets]; G];
                // SAFETY: the caller guarantees G panels of k × NR at `w` (panel_len apart), k
                // inputs at `x`, NR·G biases and `cols` outputs at `out`.
                unsafe {
                    let mut kk = 0;
                    while kk + $sets <= k {
                        let mut xv = [$zero(); $sets];
                        for (s, v) in xv.iter_mut().enumerate() {
                            *v = $set1(*x.add(kk + s));
                        }
                        for (g, acc_g) in acc.iter_mut().enumerate() {
                            let wp = w.add(g * panel_len + kk * NR);
                            for (s, acc_s) in acc_g.iter_mut().enumerate() {
                                let ws = wp.add(s * NR);
                                for (v, acc_sv) in acc_s.iter_mut().enumerate() {
                                    *acc_sv = $fmadd(xv[s], $load(ws.add(v * $lanes)), *acc_sv);
                                }
                            }
                        }
                        kk += $sets;
                    }
                    // at most `$sets` − 1 input indices left, for the first set
                    if $sets > 1 && kk < k {
                        let x0 = $set1(*x.add(kk));
                        for (g, acc_g) in acc.iter_mut().enumerate() {
                            let wp = w.add(g * panel_len + kk * NR);
                            for (v, acc_v) in acc_g[0].iter_mut().enumerate() {
                                *acc_v = $fmadd(x0, $load(wp.add(v * $lanes)), *acc_v);
                            }
                        }
                    }
                    for (g, acc_g) in acc.iter().enumerate() {
                        let b = bias.add(g * NR);
                        for v in 0..V {
                            let mut sum = acc_g[0][v];
                            for acc_s in &acc_g[1..] {
                                sum = $add(sum, acc_s[v]);
                            }
                            let sum = $add(sum, $load(b.add(v * $lanes)));
                            $store(
                                out.add(g * NR + v * $lanes),
                                $epi(sum, epi),
                                cols.saturating_sub(g * NR + v * $lanes),
                            );
                        }
                    }
                }
            }
        };
    }

    /// The kernel bodies of one instruction set: each `$micro` (`micro_kernel!`, `$vecs` vectors
    /// a row, `$unroll` input indices a pass) and each `$group` (`gemv_group!`, `$gvecs` vectors
    /// a panel, `$sets` accumulator sets), from its target features, lanes and vector operations
    /// `$ops` (zero, load, set1, fmadd, add, the epilogue, the store of the first columns).
    macro_rules! isa_kernels {
        ([$($micro:ident $vecs:literal $unroll:literal),+],
         [$($group:ident $gvecs:literal $sets:literal),+], $features:literal,
         $lanes:literal, $ops:tt) => {
            $(micro_kernel!($micro, $features, $lanes, $vecs, $unroll, $ops);)+
            $(gemv_group!($group, $features, $lanes, $gvecs, $sets, $ops);)+
        };
    }

    // AVX-512: MR rows × 32 columns with two input indices a pass; G panels of one vector with
    // two accumulator sets over even and odd input indices (4·G independent FMA chains hide the
    // FMA latency).
    isa_kernels!(
        [micro512 2 2],
        [gemv_group512 2 2],
        "avx512f,avx2,fma",
        16,
        (
            _mm512_setzero_ps,
            _mm512_loadu_ps,
            _mm512_set1_ps,
            _mm512_fmadd_ps,
            _mm512_add_ps,
            epi512,
            store512
        )
    );

    // AVX2: MR rows × 16 columns (12 accumulators of the 16 registers) with one input index a
    // pass, and for a narrow last panel of 8 columns `micro256_narrow`, twice the rows × one
    // vector (12 accumulators again); G panels of one vector with one accumulator set (2·G
    // chains), and `gemv_narrow256` for the narrow panel. Also AVX-512's narrow last panel for one
    // vector (16 columns laid out as an AVX2 panel), `gemv_narrow512`: AVX2 lanes with the
    // AVX-512 build's two sets over even and odd input indices, so that its columns sum as those
    // of the full AVX-512 panels do.
    isa_kernels!(
        [micro256 2 1, micro256_narrow 1 1],
        [gemv_group256 2 1, gemv_narrow256 1 1, gemv_narrow512 2 2],
        "avx2,fma",
        8,
        (
            _mm256_setzero_ps,
            _mm256_loadu_ps,
            _mm256_set1_ps,
            _mm256_fmadd_ps,
            _mm256_add_ps,
            epi256,
            store256
        )
    );

    /// The driver of a packed product with one input vector, one body for every instruction
    /// set: panels `0..$panels` of `$p` (`$nr` columns each) in groups of up to `$g` through
    /// `$group::<G>` (G one of `$g $rest`, then 1). Expands to unsafe calls: the caller checked
    /// k inputs and n outputs.
    macro_rules! gemv_panels {
        ($group:ident, $nr:expr, $g:literal, [$($rest:literal)*],
         $p:expr, $panels:expr, $x:expr, $out:expr, $epi:expr) => {{
            let (p, panels) = ($p, $panels);
            let (k, panel_len) = (p.k, p.k * $nr);
            let mut panel = 0;
            while panel < panels {
                let g = (panels - panel).min($g);
                let cols = p.n - panel * $nr;
                let w = p.data.as_ptr().add(panel * panel_len);
                let b = p.bias.as_ptr().add(panel * $nr);
                let o = $out.as_mut_ptr().add(panel * $nr);
                let xp = $x.as_ptr();
                match g {
                    $g => $group::<$g>(w, panel_len, xp, k, b, o, cols, $epi),
                    $($rest => $group::<$rest>(w, panel_len, xp, k, b, o, cols, $epi),)*
                    _ => $group::<1>(w, panel_len, xp, k, b, o, cols, $epi),
                }
                panel += g;
            }
        }};
    }

    /// AVX2 + FMA dot product over min(a.len(), b.len()) values.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot_avx2_fma(a: &[f32], b: &[f32]) -> f32 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc0 = _mm256_setzero_ps();
        let mut acc1 = _mm256_setzero_ps();
        let mut i = 0;
        // SAFETY: every load reads 8 values at i..i+8 ≤ n, inside both slices.
        unsafe {
            while i + 16 <= n {
                acc0 =
                    _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc0);
                acc1 = _mm256_fmadd_ps(
                    _mm256_loadu_ps(pa.add(i + 8)),
                    _mm256_loadu_ps(pb.add(i + 8)),
                    acc1,
                );
                i += 16;
            }
            if i + 8 <= n {
                acc0 =
                    _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc0);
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

    /// The AVX-512 and AVX2 builds of a portable kernel body: `$name_avx512` and `$name_avx2`, the
    /// same loop compiled with those target features (the compiler vectorises it for each), or
    /// two instances of one generic body (`$body512`, `$body2`).
    macro_rules! isa_builds {
        ($avx512:ident, $avx2:ident, $body:expr, ($($arg:ident: $ty:ty),*)) => {
            isa_builds!($avx512, $avx2, $body, $body, ($($arg: $ty),*));
        };
        ($avx512:ident, $avx2:ident, $body512:expr, $body2:expr, ($($arg:ident: $ty:ty),*)) => {
            #[target_feature(enable = "avx512f,avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            pub(super) unsafe fn $avx512($($arg: $ty),*) {
                $body512($($arg),*)
            }

            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            pub(super) unsafe fn $avx2($($arg: $ty),*) {
                $body2($($arg),*)
            }
        };
    }

    isa_builds!(
        gru_train_backward_avx512,
        gru_train_backward_avx2,
        gru_train_backward_impl,
        (
            gates: &[f32],
            h_prev: &[f32],
            d_out: &[f32],
            dh: &mut [f32],
            dgi: &mut [f32],
            dgh: &mut [f32],
            hidden: usize
        )
    );

    isa_builds!(
        attention_train_forward_avx512,
        attention_train_forward_avx2,
        attention_train_forward_impl::<true>,
        (
            keys: &[f32],
            h: &[f32],
            weights: &mut [f32],
            context: &mut [f32],
            ldc: usize,
            t_len: usize,
            hidden: usize
        )
    );

    isa_builds!(
        attention_train_backward_avx512,
        attention_train_backward_avx2,
        attention_train_backward_impl::<true>,
        (
            keys: &[f32],
            h: &[f32],
            weights: &[f32],
            dc: &[f32],
            ldd: usize,
            dh: &mut [f32],
            dkeys: &mut [f32],
            t_len: usize,
            hidden: usize
        )
    );

    isa_builds!(
        gru_update_avx512,
        gru_update_avx2,
        gru_update_impl::<true, GATE_BLOCK_AVX512>,
        gru_update_impl::<true, GATE_BLOCK_AVX2>,
        (gi: &[f32], gi_stride: usize, gh: &[f32], h: &mut [f32], hidden: usize)
    );

    isa_builds!(
        gru_train_update_avx512,
        gru_train_update_avx2,
        gru_train_update_impl::<true>,
        (gi: &[f32], gh: &[f32], h: &mut [f32], gates: &mut [f32], hidden: usize)
    );

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn affine_relu_fma(x: &[f32], alpha: f32, beta: f32, out: &mut [f32]) {
        affine_relu_impl::<true>(x, alpha, beta, out);
    }

    /// The epilogue on 16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn epi512(v: __m512, epi: Epilogue) -> __m512 {
        match epi {
            Epilogue::Bias => v,
            Epilogue::BiasRelu => _mm512_max_ps(v, _mm512_setzero_ps()),
            Epilogue::BiasAffineRelu { alpha, beta } => _mm512_max_ps(
                _mm512_fmadd_ps(v, _mm512_set1_ps(alpha), _mm512_set1_ps(beta)),
                _mm512_setzero_ps(),
            ),
        }
    }

    /// Store the first `cols` (≤ 16) lanes of `v` at `p`.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn store512(p: *mut f32, v: __m512, cols: usize) {
        // SAFETY: the caller guarantees `cols` writable values at `p`.
        unsafe {
            if cols >= 16 {
                _mm512_storeu_ps(p, v);
            } else if cols > 0 {
                _mm512_mask_storeu_ps(p, ((1u32 << cols) - 1) as u16, v);
            }
        }
    }

    pub(super) const NR512: usize = 32;
    const MR512: usize = 8;

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn gemm_avx512(
        p: &PackedLinear,
        a: &[f32],
        m: usize,
        lda: usize,
        out: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        for panel in 0..p.full {
            // SAFETY: the panel, bias and row offsets stay inside the packed data, `a` and `out`
            // (the caller checked m rows of lda ≥ k inputs and ldc ≥ n outputs).
            unsafe {
                gemm_panel!(
                    micro512, NR512, MR512, [1 2 3 4 5 6 7],
                    p, panel, a, m, lda, out, ldc, epi
                )
            }
        }
        if p.narrow {
            // SAFETY: as above, for the 16-wide panel after the full ones. It is laid out as an
            // AVX2 panel (k × 16), so the AVX2 micro-kernel computes it (AVX-512 CPUs have AVX2
            // and FMA).
            unsafe {
                gemm_panel!(
                    micro256, NR512, MR256, [1 2 3 4 5],
                    p, p.full, a, m, lda, out, ldc, epi
                )
            }
        }
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn gemv_avx512(p: &PackedLinear, x: &[f32], out: &mut [f32], epi: Epilogue) {
        let (k, panel_len) = (p.k, p.k * NR512);
        // SAFETY: the panels exist; the caller checked k inputs and n outputs.
        unsafe { gemv_panels!(gemv_group512, NR512, 4, [3 2], p, p.full, x, out, epi) }
        if p.narrow {
            // SAFETY: the 16-wide panel after the full ones, laid out as an AVX2 panel: k × 16
            // weights, 16 biases, `n − 32·full` outputs; x holds k inputs.
            unsafe {
                gemv_narrow512::<1>(
                    p.data.as_ptr().add(p.full * panel_len),
                    panel_len,
                    x.as_ptr(),
                    k,
                    p.bias.as_ptr().add(p.full * NR512),
                    out.as_mut_ptr().add(p.full * NR512),
                    p.n - p.full * NR512,
                    epi,
                )
            }
        }
    }

    /// The epilogue on 8 lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn epi256(v: __m256, epi: Epilogue) -> __m256 {
        match epi {
            Epilogue::Bias => v,
            Epilogue::BiasRelu => _mm256_max_ps(v, _mm256_setzero_ps()),
            Epilogue::BiasAffineRelu { alpha, beta } => _mm256_max_ps(
                _mm256_fmadd_ps(v, _mm256_set1_ps(alpha), _mm256_set1_ps(beta)),
                _mm256_setzero_ps(),
            ),
        }
    }

    /// Store the first `cols` (≤ 8) lanes of `v` at `p`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn store256(p: *mut f32, v: __m256, cols: usize) {
        // SAFETY: the caller guarantees `cols` writable values at `p`.
        unsafe {
            if cols >= 8 {
                _mm256_storeu_ps(p, v);
            } else if cols > 0 {
                let mut lanes = [0f32; 8];
                _mm256_storeu_ps(lanes.as_mut_ptr(), v);
                std::ptr::copy_nonoverlapping(lanes.as_ptr(), p, cols);
            }
        }
    }

    const NR256: usize = 16;
    const MR256: usize = 6;

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(
        p: &PackedLinear,
        a: &[f32],
        m: usize,
        lda: usize,
        out: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        for panel in 0..p.full {
            // SAFETY: as in `gemm_avx512`.
            unsafe {
                gemm_panel!(
                    micro256, NR256, MR256, [1 2 3 4 5],
                    p, panel, a, m, lda, out, ldc, epi
                )
            }
        }
        if p.narrow {
            // SAFETY: as in `gemm_avx512`, for the 8-wide panel after the full ones (at panel
            // index 2·full in units of its own width, its bias at 16·full).
            unsafe {
                gemm_panel!(
                    micro256_narrow, NR256 / 2, 2 * MR256, [1 2 3 4 5 6 7 8 9 10 11],
                    p, 2 * p.full, a, m, lda, out, ldc, epi
                )
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemv_avx2(p: &PackedLinear, x: &[f32], out: &mut [f32], epi: Epilogue) {
        // SAFETY: as in `gemv_avx512`.
        unsafe { gemv_panels!(gemv_group256, NR256, 6, [5 4 3 2], p, p.full, x, out, epi) }
        if p.narrow {
            let (k, at) = (p.k, p.full * NR256);
            // SAFETY: the 8-wide panel after the full ones: k × 8 weights, 8 biases, `n − 16·full`
            // outputs; x holds k inputs.
            unsafe {
                gemv_narrow256::<1>(
                    p.data.as_ptr().add(at * k),
                    k * NR256 / 2,
                    x.as_ptr(),
                    k,
                    p.bias.as_ptr().add(at),
                    out.as_mut_ptr().add(at),
                    p.n - at,
                    epi,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Epilogue, Isa, PackedLinear, affine_relu, exp, gru_update_with};

    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut r = rng::SplitMix64::new(seed);
        (0..n).map(|_| r.next_f32() - 0.5).collect()
    }

    /// Every instruction set, every remainder of rows and columns, all epilogues, strided rows:
    /// the packed product equals the f64 product to f32 rounding.
    #[test]
    fn packed_products_match_a_plain_f64_product() {
        let isas = [Isa::Avx512, Isa::Avx2Fma, Isa::Portable];
        let epis = [
            Epilogue::Bias,
            Epilogue::BiasRelu,
            Epilogue::BiasAffineRelu {
                alpha: 0.7,
                beta: -0.1,
            },
        ];
        let mut tested = 0;
        for isa in isas.into_iter().filter(|i| i.supported()) {
            for (m, k, n) in [
                (1, 26, 150),
                (1, 300, 45),
                (1, 7, 3),
                (2, 150, 450),
                (9, 26, 78),
                (13, 150, 150),
                (64, 350, 33),
                (17, 1, 17),
                // several row blocks of the drivers, the last one short
                (205, 600, 37),
                (500, 20, 19),
            ] {
                for epi in epis {
                    let (lda, ldc) = (k + 3, n + 5);
                    let a = values(m * lda, 1);
                    let w = values(n * k, 2);
                    let b = values(n, 3);
                    let packed = PackedLinear::with_isa(isa, &w, n, k, Some(&b));
                    let want = |i: usize, j: usize| {
                        let dot: f64 = (0..k)
                            .map(|c| f64::from(a[i * lda + c]) * f64::from(w[j * k + c]))
                            .sum::<f64>()
                            + f64::from(b[j]);
                        match epi {
                            Epilogue::Bias => dot,
                            Epilogue::BiasRelu => dot.max(0.0),
                            Epilogue::BiasAffineRelu { alpha, beta } => {
                                (dot * f64::from(alpha) + f64::from(beta)).max(0.0)
                            }
                        }
                    };
                    let mut out = vec![f32::NAN; m * ldc];
                    packed.gemm(&a, m, lda, &mut out, ldc, epi);
                    for i in 0..m {
                        for j in 0..n {
                            let (got, want) = (f64::from(out[i * ldc + j]), want(i, j));
                            assert!(
                                (got - want).abs() < 1e-5,
                                "{isa:?} {m}×{k}×{n} {epi:?} [{i},{j}]: {got} vs {want}"
                            );
                        }
                        // the padding between rows is not written
                        assert!(out[i * ldc + n..(i + 1) * ldc].iter().all(|v| v.is_nan()));
                    }
                    // the one-vector product of the first row, nothing written past n
                    let mut one = vec![f32::NAN; n + 5];
                    packed.gemv(&a[..k], &mut one, epi);
                    for (j, &got) in one[..n].iter().enumerate() {
                        let (got, want) = (f64::from(got), want(0, j));
                        assert!(
                            (got - want).abs() < 1e-5,
                            "{isa:?} gemv {k}×{n} {epi:?} [{j}]: {got} vs {want}"
                        );
                    }
                    assert!(one[n..].iter().all(|v| v.is_nan()));
                    tested += 1;
                }
            }
        }
        assert!(tested >= 24);
    }

    /// The AVX-512 products are the bits of the AVX2 ones, a narrow last panel included (shapes
    /// with 1, 16, 17 and 31 columns past the last full 32-wide panel).
    #[test]
    fn avx512_products_are_the_bits_of_avx2() {
        if !Isa::Avx512.supported() {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        }
        for (m, k, n) in [
            (7, 150, 450),
            (13, 26, 33),
            (9, 61, 48),
            (20, 5, 63),
            (1, 300, 17),
        ] {
            let epi = Epilogue::BiasAffineRelu {
                alpha: 0.9,
                beta: 0.05,
            };
            let (a, w, b) = (values(m * k, 7), values(n * k, 8), values(n, 9));
            let run = |isa| {
                let mut out = vec![0f32; m * n];
                PackedLinear::with_isa(isa, &w, n, k, Some(&b)).gemm(&a, m, k, &mut out, n, epi);
                out
            };
            let (avx512, avx2) = (run(Isa::Avx512), run(Isa::Avx2Fma));
            let same = avx512
                .iter()
                .zip(&avx2)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{m}×{k}×{n}");
        }
    }

    /// Whatever the panel (full or narrow) and the tile (any count of rows) a column is computed
    /// in, the AVX2 product is the in-order sum from zero with one fused multiply-add per input,
    /// then the bias and the (fused) epilogue: bit for bit, for many rows and for one (`gemv`).
    #[test]
    fn avx2_products_are_the_in_order_fused_sums() {
        if !Isa::Avx2Fma.supported() {
            eprintln!("skipped: this CPU has no AVX2 + FMA");
            return;
        }
        let (alpha, beta) = (0.9f32, 0.05f32);
        let epi = Epilogue::BiasAffineRelu { alpha, beta };
        let mut checked = 0;
        for (k, n) in [
            (150, 450),
            (150, 150),
            (26, 3),
            (7, 8),
            (5, 9),
            (33, 24),
            (9, 45),
        ] {
            let (w, b) = (values(n * k, 11), values(n, 12));
            let p = PackedLinear::with_isa(Isa::Avx2Fma, &w, n, k, Some(&b));
            for m in 1..=14 {
                let a = values(m * k, 13 + m as u64);
                let expected: Vec<f32> = (0..m * n)
                    .map(|i| {
                        let (row, col) = (i / n, i % n);
                        let sum = (0..k).fold(0f32, |acc, kk| {
                            a[row * k + kk].mul_add(w[col * k + kk], acc)
                        });
                        // the vector epilogue's affine is one fused multiply-add too
                        (sum + b[col]).mul_add(alpha, beta).max(0.0)
                    })
                    .collect();
                let mut out = vec![0f32; m * n];
                p.gemm(&a, m, k, &mut out, n, epi);
                let same = |got: &[f32], want: &[f32]| {
                    got.iter()
                        .zip(want)
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                };
                assert!(same(&out, &expected), "gemm {m}×{k}×{n}");
                let mut one = vec![0f32; n];
                p.gemv(&a[..k], &mut one, epi);
                assert!(same(&one, &expected[..n]), "gemv {k}×{n}");
                checked += 1;
            }
        }
        assert_eq!(checked, 7 * 14);
    }

    /// Packing from the transposed weight gives the same panels as packing the weight.
    #[test]
    fn packing_from_the_transposed_weight_equals_packing_the_weight() {
        for isa in [Isa::Avx512, Isa::Avx2Fma, Isa::Portable] {
            for (n, k) in [(1, 1), (450, 150), (150, 512), (17, 33), (40, 7), (16, 3)] {
                let w = values(n * k, 4);
                let mut w_t = vec![0f32; n * k];
                for r in 0..n {
                    for c in 0..k {
                        w_t[c * n + r] = w[r * k + c];
                    }
                }
                let a = PackedLinear::with_isa(isa, &w, n, k, None);
                let b = PackedLinear::from_transposed_with_isa(isa, &w_t, n, k);
                assert_eq!((a.full, a.narrow), (b.full, b.narrow), "{isa:?} {n}×{k}");
                assert_eq!(a.data, b.data, "{isa:?} {n}×{k}");
            }
        }
    }

    #[test]
    fn affine_relu_scales_shifts_and_clips() {
        let x: Vec<f32> = (0..37).map(|i| i as f32 / 4.0 - 4.0).collect();
        let mut out = vec![f32::NAN; 37];
        affine_relu(&x, 0.5, 1.0, &mut out);
        for (o, v) in out.iter().zip(&x) {
            assert_eq!(*o, (v * 0.5 + 1.0).max(0.0), "{v}");
        }
    }

    #[test]
    fn exp_is_within_two_ulp_of_f64_exp() {
        for fma in [false, true] {
            let e = |x: f32| if fma { exp::<true>(x) } else { exp::<false>(x) };
            let mut worst = 0f64;
            let mut x = -87.0f32;
            while x < 88.0 {
                let want = f64::from(x).exp();
                let rel = ((f64::from(e(x)) - want) / want).abs();
                worst = worst.max(rel);
                x += 0.001_37;
            }
            assert!(worst < 2.5e-7, "fma {fma}: relative error {worst:e}");
            // clamped, finite, no panic outside the range
            assert!(e(-1000.0) >= 0.0 && e(-1000.0) < 1e-37);
            assert!(e(1000.0).is_finite());
        }
    }

    /// The vector builds of the GRU update, in blocks of units with the row's last block
    /// overlapping, give every unit the bits of `gru_gates` on that unit alone: hidden sizes
    /// below, at and between the block sizes, strided input projections.
    #[test]
    fn the_blocked_gru_update_is_the_per_unit_gates_bit_for_bit() {
        for hd in [5, 16, 24, 26, 40, 100, 150] {
            let (rows, stride) = (4, 6 * hd);
            let gi: Vec<f32> = values(rows * stride, 21).iter().map(|v| v * 8.0).collect();
            let gh: Vec<f32> = values(rows * 3 * hd, 22).iter().map(|v| v * 8.0).collect();
            let h0 = values(rows * hd, 23);
            let want: Vec<f32> = (0..rows * hd)
                .map(|i| {
                    let (row, j) = (i / hd, i % hd);
                    let g = |o: usize| gi[row * stride + o * hd + j];
                    let q = |o: usize| gh[row * 3 * hd + o * hd + j];
                    super::gru_gates::<true>([g(0), g(1), g(2)], [q(0), q(1), q(2)], h0[i]).3
                })
                .collect();
            for isa in [Isa::Avx512, Isa::Avx2Fma]
                .into_iter()
                .filter(|i| i.supported())
            {
                let mut h = h0.clone();
                gru_update_with(isa, &gi, stride, &gh, &mut h, hd);
                let same = h.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{isa:?}, hidden {hd}");
            }
        }
    }

    #[test]
    fn the_gru_update_follows_the_pytorch_equations() {
        // hidden sizes of the models: 26 and 100 end in a partial vector
        for hd in [26, 100, 150] {
            let rows = 3;
            let stride = 6 * hd;
            let gi: Vec<f32> = values(rows * stride, 4).iter().map(|v| v * 8.0).collect();
            let gh: Vec<f32> = values(rows * 3 * hd, 5).iter().map(|v| v * 8.0).collect();
            let h0 = values(rows * hd, 6);
            let isas = [Isa::Avx512, Isa::Avx2Fma, Isa::Portable];
            let results: Vec<Vec<f32>> = isas
                .into_iter()
                .filter(|i| i.supported())
                .map(|isa| {
                    let mut h = h0.clone();
                    gru_update_with(isa, &gi, stride, &gh, &mut h, hd);
                    h
                })
                .collect();
            let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
            for row in 0..rows {
                for j in 0..hd {
                    let g = |o: usize| f64::from(gi[row * stride + o * hd + j]);
                    let q = |o: usize| f64::from(gh[row * 3 * hd + o * hd + j]);
                    let r = sig(g(0) + q(0));
                    let z = sig(g(1) + q(1));
                    let n = (g(2) + r * q(2)).tanh();
                    let want = (1.0 - z) * n + z * f64::from(h0[row * hd + j]);
                    for got in results.iter().map(|h| h[row * hd + j]) {
                        let got = f64::from(got);
                        assert!(
                            (got - want).abs() < 1e-6,
                            "{hd}: [{row},{j}] {got} vs {want}"
                        );
                    }
                }
            }
        }
    }
}
