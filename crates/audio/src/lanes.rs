//! The MFCC of several frames at once, one frame per SIMD lane: pre-emphasis, the 1024-point
//! real FFT, the power spectrum, the frame energy, the mel filterbank, the logs and the DCT.
//! This is the kernel on CPUs with AVX-512 (8 frames per batch); without it, the per-frame
//! kernel in [`crate::mfcc`] (rustfft) runs.
//!
//! Why lanes: a 512-point complex FFT spread *across* the lanes of one vector (rustfft's way)
//! spends much of its time shuffling values between lanes, and the filterbank's short runs fill
//! vectors badly. With frame `l` of a batch in lane `l` ("vertical" layout), every step is plain
//! lane-wise arithmetic: the only shuffles left are the transposes that bring the frames in.
//! For 10 minutes of 44.1 kHz audio that took the extraction from ≈ 115 ms to 71–89 ms.
//!
//! Every operation is lane-wise and fixed, so a frame's result does not depend on its lane or on
//! the other frames of its batch: the streaming extractor, which computes smaller batches, gives
//! the same bits as the batch one, and so does the 4-lane AVX2 build that the tests use to check
//! the algorithm on CPUs without AVX-512. The logs and the DCT are the same operations as the
//! per-frame code's, so the kernels differ only by the FFT's rounding (≈ 1e-13, tested).
//!
//! The FFT is a decimation-in-frequency radix-8 FFT (512 = 8³) done depth-first, so after the
//! first pass each 64-point block stays in the L1 cache; its output is in base-8 digit-reversed
//! order, which the split into the real spectrum reads through a table.

use std::f64::consts::{FRAC_1_SQRT_2, PI};

use crate::mfcc::{HALF, MfccExtractor, NFFT, NUM_BINS, NUM_COEFFS, nonzero, pre_emphasis};

/// The power spectrum is computed as `4·NFFT·|rfft|²/NFFT` (no scaling in the split); this
/// power of two brings the sums back, exactly.
const POWER_SCALE: f64 = 0.25 / NFFT as f64;

/// `L` f64 lanes of a vector register. Every method is `unsafe`: the CPU must support the
/// instruction set of the implementation (checked at run time before the kernel is chosen).
pub(crate) trait Lanes: Copy {
    /// Number of lanes.
    const L: usize;
    /// Read `L` values from `p`.
    unsafe fn load(p: *const f64) -> Self;
    /// Write the `L` values to `p`.
    unsafe fn store(self, p: *mut f64);
    /// Every lane `x`.
    unsafe fn splat(x: f64) -> Self;
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    /// `self·b + c`, rounded once.
    unsafe fn mul_add(self, b: Self, c: Self) -> Self;
    /// `self·b − c`, rounded once.
    unsafe fn mul_sub(self, b: Self, c: Self) -> Self;
    unsafe fn div(self, b: Self) -> Self;
    /// Bitwise and of the 64-bit patterns.
    unsafe fn and(self, b: Self) -> Self;
    /// Bitwise or of the 64-bit patterns.
    unsafe fn or(self, b: Self) -> Self;
    /// The 64-bit patterns added as integers (wrapping).
    unsafe fn add_bits(self, b: Self) -> Self;
    /// The 64-bit patterns shifted right (logical) by `N`.
    unsafe fn shr<const N: u32>(self) -> Self;
    /// The 64-bit patterns shifted left by `N`.
    unsafe fn shl<const N: u32>(self) -> Self;
    /// `v` in the lanes that equal zero (either sign), `self` elsewhere.
    unsafe fn zero_to(self, v: Self) -> Self;
    /// Whether any lane is not a positive normal number (subnormal, zero, negative, infinite
    /// or NaN).
    unsafe fn any_not_normal(self) -> bool;
    /// Transpose an `L × L` block: reads `L` values from each row pointer `rows[l]`, writes `L`
    /// vectors to `out` so that `out[j·L + l] = rows[l][j]`.
    unsafe fn transpose(rows: &[*const f64], out: *mut f64);
}

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// The bit patterns of the lanes as 64-bit integers.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn bits(x: __m512d) -> __m512i {
    // SAFETY: the caller guarantees AVX-512F (a cast generates no instruction).
    unsafe { _mm512_castpd_si512(x) }
}

/// 8 lanes, AVX-512F.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct Avx512(std::arch::x86_64::__m512d);

#[cfg(target_arch = "x86_64")]
impl Lanes for Avx512 {
    const L: usize = 8;
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self {
        // SAFETY (here and below): the caller guarantees AVX-512F and valid pointers.
        unsafe { Avx512(std::arch::x86_64::_mm512_loadu_pd(p)) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        unsafe { std::arch::x86_64::_mm512_storeu_pd(p, self.0) }
    }
    #[inline(always)]
    unsafe fn splat(x: f64) -> Self {
        unsafe { Avx512(std::arch::x86_64::_mm512_set1_pd(x)) }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        unsafe { Avx512(std::arch::x86_64::_mm512_add_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        unsafe { Avx512(std::arch::x86_64::_mm512_sub_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        unsafe { Avx512(std::arch::x86_64::_mm512_mul_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        unsafe { Avx512(std::arch::x86_64::_mm512_fmadd_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    unsafe fn mul_sub(self, b: Self, c: Self) -> Self {
        unsafe { Avx512(std::arch::x86_64::_mm512_fmsub_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        unsafe { Avx512(_mm512_div_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn and(self, b: Self) -> Self {
        unsafe {
            Avx512(_mm512_castsi512_pd(_mm512_and_epi64(
                bits(self.0),
                bits(b.0),
            )))
        }
    }
    #[inline(always)]
    unsafe fn or(self, b: Self) -> Self {
        unsafe {
            Avx512(_mm512_castsi512_pd(_mm512_or_epi64(
                bits(self.0),
                bits(b.0),
            )))
        }
    }
    #[inline(always)]
    unsafe fn add_bits(self, b: Self) -> Self {
        unsafe {
            Avx512(_mm512_castsi512_pd(_mm512_add_epi64(
                bits(self.0),
                bits(b.0),
            )))
        }
    }
    #[inline(always)]
    unsafe fn shr<const N: u32>(self) -> Self {
        unsafe { Avx512(_mm512_castsi512_pd(_mm512_srli_epi64::<N>(bits(self.0)))) }
    }
    #[inline(always)]
    unsafe fn shl<const N: u32>(self) -> Self {
        unsafe { Avx512(_mm512_castsi512_pd(_mm512_slli_epi64::<N>(bits(self.0)))) }
    }
    #[inline(always)]
    unsafe fn zero_to(self, v: Self) -> Self {
        unsafe {
            let zero = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(self.0, _mm512_setzero_pd());
            Avx512(_mm512_mask_blend_pd(zero, self.0, v.0))
        }
    }
    #[inline(always)]
    unsafe fn any_not_normal(self) -> bool {
        unsafe {
            let low = _mm512_cmp_pd_mask::<_CMP_NGE_UQ>(self.0, _mm512_set1_pd(f64::MIN_POSITIVE));
            let high = _mm512_cmp_pd_mask::<_CMP_NLE_UQ>(self.0, _mm512_set1_pd(f64::MAX));
            low | high != 0
        }
    }
    #[inline(always)]
    unsafe fn transpose(rows: &[*const f64], out: *mut f64) {
        use std::arch::x86_64::*;
        unsafe {
            let r = |l: usize| _mm512_loadu_pd(rows[l]);
            let (r0, r1, r2, r3) = (r(0), r(1), r(2), r(3));
            let (r4, r5, r6, r7) = (r(4), r(5), r(6), r(7));
            // Pairs of rows interleaved: t0 = columns 0,2,4,6 of rows 0,1; t1 = columns 1,3,5,7.
            let (t0, t1) = (_mm512_unpacklo_pd(r0, r1), _mm512_unpackhi_pd(r0, r1));
            let (t2, t3) = (_mm512_unpacklo_pd(r2, r3), _mm512_unpackhi_pd(r2, r3));
            let (t4, t5) = (_mm512_unpacklo_pd(r4, r5), _mm512_unpackhi_pd(r4, r5));
            let (t6, t7) = (_mm512_unpacklo_pd(r6, r7), _mm512_unpackhi_pd(r6, r7));
            // 128-bit blocks of four rows: u0 = columns 0,4 of rows 0–3, u1 = 2,6, u2 = 1,5,
            // u3 = 3,7; v0..v3 the same for rows 4–7.
            let (u0, u1) = (
                _mm512_shuffle_f64x2::<0x88>(t0, t2),
                _mm512_shuffle_f64x2::<0xdd>(t0, t2),
            );
            let (u2, u3) = (
                _mm512_shuffle_f64x2::<0x88>(t1, t3),
                _mm512_shuffle_f64x2::<0xdd>(t1, t3),
            );
            let (v0, v1) = (
                _mm512_shuffle_f64x2::<0x88>(t4, t6),
                _mm512_shuffle_f64x2::<0xdd>(t4, t6),
            );
            let (v2, v3) = (
                _mm512_shuffle_f64x2::<0x88>(t5, t7),
                _mm512_shuffle_f64x2::<0xdd>(t5, t7),
            );
            let cols = [
                _mm512_shuffle_f64x2::<0x88>(u0, v0),
                _mm512_shuffle_f64x2::<0x88>(u2, v2),
                _mm512_shuffle_f64x2::<0x88>(u1, v1),
                _mm512_shuffle_f64x2::<0x88>(u3, v3),
                _mm512_shuffle_f64x2::<0xdd>(u0, v0),
                _mm512_shuffle_f64x2::<0xdd>(u2, v2),
                _mm512_shuffle_f64x2::<0xdd>(u1, v1),
                _mm512_shuffle_f64x2::<0xdd>(u3, v3),
            ];
            for (j, col) in cols.into_iter().enumerate() {
                _mm512_storeu_pd(out.add(8 * j), col);
            }
        }
    }
}

/// 4 lanes, AVX2 + FMA: only for the tests, which check the lanes algorithm on CPUs without
/// AVX-512 (on those, the per-frame rustfft kernel is faster).
#[cfg(all(test, target_arch = "x86_64"))]
#[derive(Clone, Copy)]
pub(crate) struct Avx2(std::arch::x86_64::__m256d);

#[cfg(all(test, target_arch = "x86_64"))]
impl Lanes for Avx2 {
    const L: usize = 4;
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self {
        // SAFETY (here and below): the caller guarantees AVX2 + FMA and valid pointers.
        unsafe { Avx2(std::arch::x86_64::_mm256_loadu_pd(p)) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        unsafe { std::arch::x86_64::_mm256_storeu_pd(p, self.0) }
    }
    #[inline(always)]
    unsafe fn splat(x: f64) -> Self {
        unsafe { Avx2(std::arch::x86_64::_mm256_set1_pd(x)) }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        unsafe { Avx2(std::arch::x86_64::_mm256_add_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        unsafe { Avx2(std::arch::x86_64::_mm256_sub_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        unsafe { Avx2(std::arch::x86_64::_mm256_mul_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        unsafe { Avx2(std::arch::x86_64::_mm256_fmadd_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    unsafe fn mul_sub(self, b: Self, c: Self) -> Self {
        unsafe { Avx2(std::arch::x86_64::_mm256_fmsub_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        unsafe { Avx2(_mm256_div_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn and(self, b: Self) -> Self {
        unsafe { Avx2(_mm256_and_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn or(self, b: Self) -> Self {
        unsafe { Avx2(_mm256_or_pd(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn add_bits(self, b: Self) -> Self {
        unsafe {
            let sum = _mm256_add_epi64(_mm256_castpd_si256(self.0), _mm256_castpd_si256(b.0));
            Avx2(_mm256_castsi256_pd(sum))
        }
    }
    #[inline(always)]
    unsafe fn shr<const N: u32>(self) -> Self {
        unsafe {
            let x = _mm256_srl_epi64(_mm256_castpd_si256(self.0), _mm_cvtsi64_si128(N.into()));
            Avx2(_mm256_castsi256_pd(x))
        }
    }
    #[inline(always)]
    unsafe fn shl<const N: u32>(self) -> Self {
        unsafe {
            let x = _mm256_sll_epi64(_mm256_castpd_si256(self.0), _mm_cvtsi64_si128(N.into()));
            Avx2(_mm256_castsi256_pd(x))
        }
    }
    #[inline(always)]
    unsafe fn zero_to(self, v: Self) -> Self {
        unsafe {
            let zero = _mm256_cmp_pd::<_CMP_EQ_OQ>(self.0, _mm256_setzero_pd());
            Avx2(_mm256_blendv_pd(self.0, v.0, zero))
        }
    }
    #[inline(always)]
    unsafe fn any_not_normal(self) -> bool {
        unsafe {
            let low = _mm256_cmp_pd::<_CMP_NGE_UQ>(self.0, _mm256_set1_pd(f64::MIN_POSITIVE));
            let high = _mm256_cmp_pd::<_CMP_NLE_UQ>(self.0, _mm256_set1_pd(f64::MAX));
            _mm256_movemask_pd(_mm256_or_pd(low, high)) != 0
        }
    }
    #[inline(always)]
    unsafe fn transpose(rows: &[*const f64], out: *mut f64) {
        use std::arch::x86_64::*;
        unsafe {
            let r = |l: usize| _mm256_loadu_pd(rows[l]);
            let (r0, r1, r2, r3) = (r(0), r(1), r(2), r(3));
            let t0 = _mm256_unpacklo_pd(r0, r1);
            let t1 = _mm256_unpackhi_pd(r0, r1);
            let t2 = _mm256_unpacklo_pd(r2, r3);
            let t3 = _mm256_unpackhi_pd(r2, r3);
            _mm256_storeu_pd(out, _mm256_permute2f128_pd::<0x20>(t0, t2));
            _mm256_storeu_pd(out.add(4), _mm256_permute2f128_pd::<0x20>(t1, t3));
            _mm256_storeu_pd(out.add(8), _mm256_permute2f128_pd::<0x31>(t0, t2));
            _mm256_storeu_pd(out.add(12), _mm256_permute2f128_pd::<0x31>(t1, t3));
        }
    }
}

/// Most lanes of any implementation (the size of per-lane scratch).
pub(crate) const MAX_LANES: usize = 8;

/// The lanes kernel's own tables (the rest it reads from the [`MfccExtractor`]).
#[derive(Clone)]
pub(crate) struct Plan {
    /// First-pass twiddles `W_512^{p·j}` for j in 0..64, p in 1..8, as (re, im) at `7j + p − 1`.
    tw512: Vec<(f64, f64)>,
    /// Second-pass twiddles `W_64^{p·j}` for j in 0..8, p in 1..8.
    tw64: Vec<(f64, f64)>,
    /// The split's steps, per pair of 64-point blocks of [`SPLIT_BLOCKS`].
    split: [Vec<SplitStep>; 5],
}

/// Working memory of the lanes kernel (allocated once per extraction; ≈ 140 KB at 44.1 kHz
/// for 8 lanes).
pub(crate) struct LaneScratch {
    /// The pre-emphasised samples a batch reads: `(lanes − 1)·step + NFFT`.
    emphasised: Vec<f64>,
    /// The FFT buffer: `NFFT` lane vectors (complex value m: re at vector 2m, im at 2m + 1).
    fft: Vec<f64>,
    /// The power spectrum, `NUM_BINS` lane vectors, then 3 zero vectors that the filters' runs,
    /// padded to whole chunks of 4, read (times a zero weight).
    power: Vec<f64>,
    /// The inputs of a group of first-pass butterflies: 8 transposed blocks of `L × L`.
    inputs: Vec<f64>,
    /// The filter energies and the frame energy, lane vectors.
    energies: Vec<f64>,
    /// Their logarithms.
    logs: Vec<f64>,
    /// The cepstral coefficients, lane vectors.
    cepstra: Vec<f64>,
}

impl LaneScratch {
    /// Working memory for batches of `lanes` frames of hop `frame_step` (none for 1 lane: the
    /// per-frame kernels).
    pub(crate) fn new(lanes: usize, frame_step: usize) -> Self {
        let lanes = if lanes > 1 { lanes } else { 0 };
        LaneScratch {
            emphasised: vec![0.0; lanes.saturating_sub(1) * frame_step + NFFT.min(lanes * NFFT)],
            fft: vec![0.0; NFFT * lanes],
            power: vec![0.0; (NUM_BINS + 3) * lanes],
            inputs: vec![0.0; 8 * lanes * lanes],
            energies: vec![0.0; (NUM_COEFFS + 1) * lanes],
            logs: vec![0.0; (NUM_COEFFS + 1) * lanes],
            cepstra: vec![0.0; NUM_COEFFS * lanes],
        }
    }
}

/// One batch: frames `first..first + count` of a signal whose samples `[data_start, ..)` are in
/// `data` (with the one before each frame), `total` samples long so far.
pub(crate) struct Batch<'a> {
    pub(crate) data: &'a [f64],
    pub(crate) data_start: usize,
    pub(crate) total: usize,
    pub(crate) first: usize,
    pub(crate) count: usize,
}

impl Plan {
    pub(crate) fn new() -> Self {
        let twiddle = |n: usize, k: usize| {
            let a = 2.0 * PI * k as f64 / n as f64;
            (a.cos(), -a.sin())
        };
        Plan {
            tw512: (0..64)
                .flat_map(|j| (1..8).map(move |p| twiddle(512, p * j)))
                .collect(),
            tw64: (0..8)
                .flat_map(|j| (1..8).map(move |p| twiddle(64, p * j)))
                .collect(),
            split: SPLIT_BLOCKS.map(|(r, partner)| {
                // Bins k ≡ r (mod 8) below NFFT/4, then those ≡ partner: k = 0 and NFFT/4 are
                // done apart.
                let first = |r: usize| if r == 0 { 8 } else { r };
                let ks = (first(r)..HALF / 2).step_by(8);
                let partner_ks = (first(partner)..HALF / 2).step_by(8);
                let partner_ks = partner_ks.filter(|_| partner != r);
                ks.chain(partner_ks)
                    .map(|k| {
                        let a = 2.0 * PI * k as f64 / NFFT as f64;
                        SplitStep {
                            k,
                            low: position(k),
                            high: position(HALF - k),
                            cos: a.cos(),
                            sin: a.sin(),
                        }
                    })
                    .collect()
            }),
        }
    }
}

/// Where the FFT leaves `Z[k]`: the base-8 digit reversal of k (see the module docs).
const fn position(k: usize) -> usize {
    64 * (k % 8) + 8 * ((k / 8) % 8) + k / 64
}

/// The pairs of 64-point FFT blocks whose bins the split pairs up: block r holds the bins
/// k ≡ r (mod 8), whose partners HALF − k are in block (8 − r) mod 8.
const SPLIT_BLOCKS: [(usize, usize); 5] = [(0, 0), (4, 4), (1, 7), (2, 6), (3, 5)];

/// One step of the split: bins `k` and `HALF − k`, the FFT positions of `Z[k]` and
/// `Z[HALF − k]`, and the twiddle `cos(2πk/NFFT)`, `sin(2πk/NFFT)`. The twiddle is the value of
/// the per-frame kernel's table, kept here too: reading it from that table in the loop cost
/// ≈ 15 ms per 10 minutes of audio (measured).
#[derive(Clone)]
struct SplitStep {
    k: usize,
    low: usize,
    high: usize,
    cos: f64,
    sin: f64,
}

/// A complex value per lane.
#[derive(Clone, Copy)]
struct C<V> {
    re: V,
    im: V,
}

#[inline(always)]
unsafe fn cadd<V: Lanes>(a: C<V>, b: C<V>) -> C<V> {
    // SAFETY: the caller guarantees the instruction set of V.
    unsafe {
        C {
            re: a.re.add(b.re),
            im: a.im.add(b.im),
        }
    }
}

#[inline(always)]
unsafe fn csub<V: Lanes>(a: C<V>, b: C<V>) -> C<V> {
    // SAFETY: as in `cadd`.
    unsafe {
        C {
            re: a.re.sub(b.re),
            im: a.im.sub(b.im),
        }
    }
}

/// `a − i·b` and `a + i·b`.
#[inline(always)]
unsafe fn sub_add_i<V: Lanes>(a: C<V>, b: C<V>) -> (C<V>, C<V>) {
    // SAFETY: as in `cadd`.
    unsafe {
        (
            C {
                re: a.re.add(b.im),
                im: a.im.sub(b.re),
            },
            C {
                re: a.re.sub(b.im),
                im: a.im.add(b.re),
            },
        )
    }
}

/// `a · (wr + i·wi)`.
#[inline(always)]
unsafe fn cmul<V: Lanes>(a: C<V>, (wr, wi): (f64, f64)) -> C<V> {
    // SAFETY: as in `cadd`.
    unsafe {
        let (wr, wi) = (V::splat(wr), V::splat(wi));
        C {
            re: a.re.mul_sub(wr, a.im.mul(wi)),
            im: a.re.mul_add(wi, a.im.mul(wr)),
        }
    }
}

#[inline(always)]
unsafe fn load_c<V: Lanes>(buf: *const f64, m: usize) -> C<V> {
    // SAFETY: the caller guarantees that complex value m lies in `buf`.
    unsafe {
        C {
            re: V::load(buf.add(2 * m * V::L)),
            im: V::load(buf.add((2 * m + 1) * V::L)),
        }
    }
}

#[inline(always)]
unsafe fn store_c<V: Lanes>(buf: *mut f64, m: usize, z: C<V>) {
    // SAFETY: as in `load_c`.
    unsafe {
        z.re.store(buf.add(2 * m * V::L));
        z.im.store(buf.add((2 * m + 1) * V::L));
    }
}

/// The 8-point DFT `y_p = Σ_q x_q·e^{−2πi·pq/8}`: a radix-2 step, then two 4-point DFTs.
#[inline(always)]
unsafe fn dft8<V: Lanes>(x: [C<V>; 8]) -> [C<V>; 8] {
    // SAFETY: as in `cadd`.
    unsafe {
        let h = V::splat(FRAC_1_SQRT_2);
        let b = [
            cadd(x[0], x[4]),
            cadd(x[1], x[5]),
            cadd(x[2], x[6]),
            cadd(x[3], x[7]),
        ];
        let d = [
            csub(x[0], x[4]),
            csub(x[1], x[5]),
            csub(x[2], x[6]),
            csub(x[3], x[7]),
        ];
        // Even outputs: the 4-point DFT of b.
        let (v0, v1) = (cadd(b[0], b[2]), cadd(b[1], b[3]));
        let (v2, w) = (csub(b[0], b[2]), csub(b[1], b[3]));
        let (y2, y6) = sub_add_i(v2, w);
        // Odd outputs: the 4-point DFT of c_q = d_q·e^{−iπq/4}; c2 = −i·d2 and −c3 are folded in.
        let c1 = C {
            re: d[1].re.add(d[1].im).mul(h),
            im: d[1].im.sub(d[1].re).mul(h),
        };
        let minus_c3 = C {
            re: d[3].re.sub(d[3].im).mul(h),
            im: d[3].re.add(d[3].im).mul(h),
        };
        let (o0, o2) = sub_add_i(d[0], d[2]);
        let (o1, ow) = (csub(c1, minus_c3), cadd(c1, minus_c3));
        let (y3, y7) = sub_add_i(o2, ow);
        [
            cadd(v0, v1),
            cadd(o0, o1),
            y2,
            y3,
            csub(v0, v1),
            csub(o0, o1),
            y6,
            y7,
        ]
    }
}

/// One radix-8 decimation-in-frequency butterfly of a pass over a block of `8·s` values at
/// `base`: inputs `j + q·s`, outputs `j + p·s` times the twiddles `tw[p − 1]`, if any.
#[inline(always)]
unsafe fn butterfly<V: Lanes>(
    buf: *mut f64,
    base: usize,
    j: usize,
    s: usize,
    tw: Option<&[(f64, f64)]>,
) {
    // SAFETY: the caller keeps `base + 8·s` within the buffer and guarantees V's instructions.
    unsafe {
        let at = |q: usize| base + j + q * s;
        let x = [
            load_c::<V>(buf, at(0)),
            load_c::<V>(buf, at(1)),
            load_c::<V>(buf, at(2)),
            load_c::<V>(buf, at(3)),
            load_c::<V>(buf, at(4)),
            load_c::<V>(buf, at(5)),
            load_c::<V>(buf, at(6)),
            load_c::<V>(buf, at(7)),
        ];
        butterfly_store(buf, base, j, s, tw, dft8(x));
    }
}

/// The output half of [`butterfly`]: `y_p` times the twiddle `tw[p − 1]`, if any, to `j + p·s`.
#[inline(always)]
unsafe fn butterfly_store<V: Lanes>(
    buf: *mut f64,
    base: usize,
    j: usize,
    s: usize,
    tw: Option<&[(f64, f64)]>,
    y: [C<V>; 8],
) {
    // SAFETY: as in `butterfly`.
    unsafe {
        store_c(buf, base + j, y[0]);
        for p in 1..8 {
            let z = match tw {
                Some(tw) => cmul(y[p], tw[p - 1]),
                None => y[p],
            };
            store_c(buf, base + j + p * s, z);
        }
    }
}

/// The lanes kernel: the MFCC of `batch.count ≤ V::L` frames.
///
/// # Safety
/// The CPU supports V's instruction set; `batch.data` holds the samples of the batch's frames
/// (and the one before each) up to `batch.total`.
#[inline(always)]
pub(crate) unsafe fn mfcc<V: Lanes>(
    m: &MfccExtractor,
    batch: &Batch<'_>,
    scratch: &mut LaneScratch,
    out: &mut [[f64; NUM_COEFFS]],
) {
    // SAFETY: passed on from the caller.
    unsafe {
        energies::<V>(m, batch, scratch);
        cepstra::<V>(m, scratch);
    }
    for (l, o) in out[..batch.count].iter_mut().enumerate() {
        // appendEnergy: c0 is the log of the frame energy.
        o[0] = scratch.logs[NUM_COEFFS * V::L + l];
        for (k, c) in o.iter_mut().enumerate().skip(1) {
            *c = scratch.cepstra[k * V::L + l];
        }
    }
}

/// The logs of the energies (exact zeros become eps) and the DCT with the lifter: the same
/// operations in the same order as [`crate::mfcc::MfccExtractor::cepstrum`], lane-wise, so the
/// same bits for the same energies.
#[inline(always)]
unsafe fn cepstra<V: Lanes>(m: &MfccExtractor, scratch: &mut LaneScratch) {
    let lanes = V::L;
    let values = (NUM_COEFFS + 1) * lanes;
    assert!(scratch.energies.len() >= values && scratch.logs.len() >= values);
    assert!(scratch.cepstra.len() >= NUM_COEFFS * lanes);
    let (en, logs) = (scratch.energies.as_ptr(), scratch.logs.as_mut_ptr());
    // SAFETY: the pointers stay inside `energies` and `logs`, checked here to hold V::L lanes;
    // the caller guarantees the instruction set.
    unsafe {
        let eps = V::splat(f64::EPSILON);
        for v in 0..NUM_COEFFS + 1 {
            let x = V::load(en.add(v * lanes)).zero_to(eps);
            ln(x).store(logs.add(v * lanes));
            if x.any_not_normal() {
                // Rare: `ln` covers the positive normal numbers; the rest go to libm.
                let from = v * lanes;
                let values = &scratch.energies[from..from + lanes];
                for (y, &x) in scratch.logs[from..from + lanes].iter_mut().zip(values) {
                    let x = nonzero(x);
                    if !(f64::MIN_POSITIVE..=f64::MAX).contains(&x) {
                        *y = x.ln();
                    }
                }
            }
        }
    }
    let (logs, ceps) = (scratch.logs.as_ptr(), scratch.cepstra.as_mut_ptr());
    // SAFETY: as above.
    unsafe {
        for k in 1..NUM_COEFFS {
            let mut c = V::splat(0.0);
            for (n, row) in m.dct.iter().enumerate() {
                c = c.add(V::splat(row[k]).mul(V::load(logs.add(n * lanes))));
            }
            c.store(ceps.add(k * lanes));
        }
    }
}

/// fdlibm's `log` lane-wise: the same operations as [`crate::mfcc`]'s `ln_all`, for positive
/// normal numbers (other lanes give garbage, which the caller replaces).
#[inline(always)]
unsafe fn ln<V: Lanes>(x: V) -> V {
    use crate::mfcc::fdlibm::*;
    // SAFETY: the caller guarantees the instruction set.
    unsafe {
        let c = V::splat;
        let b = |bits: u64| V::splat(f64::from_bits(bits));
        let hx = x.add_bits(b(SQRT2_SHIFT));
        let k = b(TWO52)
            .or(hx.shr::<52>())
            .sub(c(f64::from_bits(TWO52) + 1023.0));
        let m = hx
            .shr::<32>()
            .and(b(0x000f_ffff))
            .add_bits(b(HALF_SQRT2_HIGH))
            .shl::<32>()
            .or(x.and(b(0xffff_ffff)));
        let f = m.sub(c(1.0));
        let hfsq = c(0.5).mul(f).mul(f);
        let s = f.div(c(2.0).add(f));
        let z = s.mul(s);
        let w = z.mul(z);
        let t1 = w.mul(c(LG2).add(w.mul(c(LG4).add(w.mul(c(LG6))))));
        let t2 = z.mul(c(LG1).add(w.mul(c(LG3).add(w.mul(c(LG5).add(w.mul(c(LG7))))))));
        let r = t2.add(t1);
        s.mul(hfsq.add(r))
            .add(k.mul(c(LN2_LO)))
            .sub(hfsq)
            .add(f)
            .add(k.mul(c(LN2_HI)))
    }
}

/// The filterbank and frame energies of the batch's frames, into `scratch.energies`.
#[inline(always)]
unsafe fn energies<V: Lanes>(m: &MfccExtractor, batch: &Batch<'_>, scratch: &mut LaneScratch) {
    let plan = &m.plan;
    let lanes = V::L;
    let step = m.frame_step;
    let used_len = m.used_len;
    // Read once: the loops below store through raw pointers, after which the compiler reloads
    // whatever it reaches through `m` (≈ 3 ms per 10 minutes when the loops read `m.…`).
    let (filters, weights) = (&m.filters, &m.weights[..]);
    // Whole transpose blocks of samples; the values past `used_len` are zeroed afterwards.
    let padded = used_len.div_ceil(lanes) * lanes;
    let span = (lanes - 1) * step + padded;
    let start = batch.first * step;
    // The pointer arithmetic below relies on buffers sized for at least V::L lanes.
    assert!(
        scratch.fft.len() >= NFFT * lanes
            && scratch.inputs.len() >= 8 * lanes * lanes
            && scratch.power.len() >= (NUM_BINS + 3) * lanes
            && scratch.energies.len() >= (NUM_COEFFS + 1) * lanes,
        "lanes scratch sized for fewer than {lanes} lanes"
    );
    emphasise(batch, start, &mut scratch.emphasised[..span]);

    let buf = scratch.fft.as_mut_ptr();
    let e = scratch.emphasised.as_ptr();
    // SAFETY: every pointer below stays inside the scratch buffers, sized for V::L lanes (checked
    // above; `emphasised` by the slice to `span`); the caller guarantees the instruction set.
    unsafe {
        // FFT pass 1 (512 points, stride 64), fed straight from the transposes: for each group
        // of L/2 butterflies, their 8 inputs each come from one L × L transpose (L samples =
        // L/2 complex values of every frame), kept in the small `inputs` block (in L1) instead
        // of a round trip through the 64 KB FFT buffer. Samples past `used_len` are zeros.
        let ahead = (start + span)
            .saturating_sub(batch.data_start)
            .min(batch.data.len());
        let mut prefetch =
            Prefetcher::new(&batch.data[ahead..(ahead + lanes * step).min(batch.data.len())]);
        let groups = 2 * 64 / lanes;
        let zero = V::splat(0.0);
        let inputs = scratch.inputs.as_mut_ptr();
        let mut rows = [e; MAX_LANES];
        for group in 0..groups {
            for q in 0..8 {
                let n0 = 128 * q + group * lanes;
                let out = inputs.add(q * lanes * lanes);
                if n0 < used_len {
                    for (l, row) in rows[..lanes].iter_mut().enumerate() {
                        *row = e.add(l * step + n0);
                    }
                    V::transpose(&rows[..lanes], out);
                }
                for v in used_len.saturating_sub(n0).min(lanes)..lanes {
                    zero.store(out.add(v * lanes));
                }
            }
            for c in 0..lanes / 2 {
                let j = group * lanes / 2 + c;
                // Complex value c of transpose block q: vectors 2c (re) and 2c + 1 (im).
                let block = |q: usize| inputs.add(q * lanes * lanes + 2 * c * lanes);
                let x = [
                    load_c::<V>(block(0), 0),
                    load_c::<V>(block(1), 0),
                    load_c::<V>(block(2), 0),
                    load_c::<V>(block(3), 0),
                    load_c::<V>(block(4), 0),
                    load_c::<V>(block(5), 0),
                    load_c::<V>(block(6), 0),
                    load_c::<V>(block(7), 0),
                ];
                butterfly_store(buf, 0, j, 64, Some(&plan.tw512[7 * j..7 * j + 7]), dft8(x));
            }
        }

        // Passes 2 and 3 per 64-point block, then the split into the real spectrum's power
        // (4·NFFT times |rfft|²/NFFT, see POWER_SCALE), by blocks: block r holds the bins
        // k ≡ r (mod 8), whose partners HALF − k are in block (8 − r) mod 8, so each pair of
        // blocks is split while it is still in the L1 cache. The frame energy (the sum of the
        // power spectrum) is added up on the way, in two accumulators for the low and high bins.
        let pow = scratch.power.as_mut_ptr();
        let four = V::splat(4.0);
        let (mut low_sum, mut high_sum) = (zero, zero);
        for (&(r, partner), steps) in SPLIT_BLOCKS.iter().zip(&plan.split) {
            let blocks = [r, partner];
            for &block in &blocks[..if r == partner { 1 } else { 2 }] {
                let base = 64 * block;
                for j in 0..8 {
                    prefetch.next();
                    butterfly::<V>(buf, base, j, 8, Some(&plan.tw64[7 * j..7 * j + 7]));
                }
                for j in 0..8 {
                    prefetch.next();
                    butterfly::<V>(buf, base + 8 * j, 0, 1, None);
                }
            }
            if r == 0 {
                let z0 = load_c::<V>(buf, position(0));
                let (dc, nyquist) = (z0.re.add(z0.im), z0.re.sub(z0.im));
                let dc = dc.mul(dc).mul(four);
                let nyquist = nyquist.mul(nyquist).mul(four);
                dc.store(pow);
                nyquist.store(pow.add(HALF * lanes));
                let mid = load_c::<V>(buf, position(HALF / 2));
                let mid = mid.re.mul_add(mid.re, mid.im.mul(mid.im)).mul(four);
                mid.store(pow.add(HALF / 2 * lanes));
                (low_sum, high_sum) = (dc, nyquist.add(mid));
            }
            for step in steps {
                let k = step.k;
                prefetch.next();
                let a = load_c::<V>(buf, step.low);
                let b = load_c::<V>(buf, step.high);
                let (e_re, e_im) = (a.re.add(b.re), a.im.sub(b.im));
                let (o_re, o_im) = (a.im.add(b.im), b.re.sub(a.re));
                let (c, sn) = (V::splat(step.cos), V::splat(step.sin));
                let t_re = c.mul_add(o_re, sn.mul(o_im));
                let t_im = c.mul_sub(o_im, sn.mul(o_re));
                let (x_re, x_im) = (e_re.add(t_re), e_im.add(t_im));
                let (y_re, y_im) = (e_re.sub(t_re), e_im.sub(t_im));
                let low = x_re.mul_add(x_re, x_im.mul(x_im));
                let high = y_re.mul_add(y_re, y_im.mul(y_im));
                low.store(pow.add(k * lanes));
                high.store(pow.add((HALF - k) * lanes));
                low_sum = low_sum.add(low);
                high_sum = high_sum.add(high);
            }
        }

        // Filterbank and frame energy, scaled back to |rfft|²/NFFT (a power of two: exact).
        // The extractor's filter runs, padded to chunks of 4 with zero weights; four
        // accumulators per filter, so that the additions do not wait on each other.
        let en = scratch.energies.as_mut_ptr();
        let scale = V::splat(POWER_SCALE);
        for (f, &(bin, from, to)) in filters.iter().enumerate() {
            let mut acc = [zero; 4];
            let p = pow.add(bin * lanes);
            for (i, w) in weights[from..to].iter().enumerate() {
                let p = p.add(4 * i * lanes);
                acc[0] = V::splat(w[0]).mul_add(V::load(p), acc[0]);
                acc[1] = V::splat(w[1]).mul_add(V::load(p.add(lanes)), acc[1]);
                acc[2] = V::splat(w[2]).mul_add(V::load(p.add(2 * lanes)), acc[2]);
                acc[3] = V::splat(w[3]).mul_add(V::load(p.add(3 * lanes)), acc[3]);
            }
            let sum = acc[0].add(acc[2]).add(acc[1].add(acc[3]));
            sum.mul(scale).store(en.add(f * lanes));
        }
        prefetch.rest();
        low_sum
            .add(high_sum)
            .mul(scale)
            .store(en.add(NUM_COEFFS * lanes));
    }
}

/// The pre-emphasised signal `y[t] = x[t] − 0.97·x[t − 1]` (`y[0] = x[0]`) for `t` in
/// `start..start + out.len()`, zero from `batch.total` on (sigproc.framesig pads after the
/// pre-emphasis). Each sample is emphasised once here, though overlapping frames read it twice.
#[inline(always)]
fn emphasise(batch: &Batch<'_>, start: usize, out: &mut [f64]) {
    let end = (start + out.len()).min(batch.total).max(start);
    let (valid, padding) = out.split_at_mut(end - start);
    padding.fill(0.0);
    if valid.is_empty() {
        return;
    }
    let rel = |t: usize| t - batch.data_start;
    let (valid, first) = if start == 0 {
        // spec §1.3: the first sample of the signal has no predecessor and stays as it is.
        valid[0] = batch.data[rel(0)];
        (&mut valid[1..], 1)
    } else {
        (valid, start)
    };
    let cur = &batch.data[rel(first)..rel(end)];
    let prev = &batch.data[rel(first) - 1..rel(end) - 1];
    pre_emphasis(cur, prev, valid);
}

/// Asks the CPU to fetch the samples the next batch will read first, spread evenly over this
/// batch's work.
///
/// The batches walk the signal (211 MB for 10 minutes at 44.1 kHz) in order; one core streams
/// it from memory at only ≈ 9.5 GB/s (≈ 22 ms for the 211 MB), limited by how many cache misses
/// it can have in flight. Left to the hardware prefetcher, or requested in bursts, the batch
/// waited for most of that time; a line every few dozen cycles keeps the requests in flight
/// while the FFT computes, so the memory time hides behind it. The lines go to L2 (`T1`): the
/// FFT buffer fills L1.
struct Prefetcher<'a> {
    lines: std::slice::ChunksExact<'a, f64>,
    /// Lines per call of `next`: all lines over the ≈ 380 calls of a batch.
    per_call: usize,
}

impl<'a> Prefetcher<'a> {
    /// Calls of `next` in a batch: 128 butterflies of passes 2 and 3, 255 split steps.
    const CALLS: usize = 128 + 255;

    fn new(ahead: &'a [f64]) -> Self {
        Prefetcher {
            lines: ahead.chunks_exact(8),
            per_call: ahead.len().div_ceil(8).div_ceil(Self::CALLS).max(1),
        }
    }

    #[inline(always)]
    fn next(&mut self) {
        for _ in 0..self.per_call {
            match self.lines.next() {
                Some(line) => prefetch_line(line),
                None => return,
            }
        }
    }

    /// Whatever is left.
    fn rest(&mut self) {
        for line in self.lines.by_ref() {
            prefetch_line(line);
        }
    }
}

#[inline(always)]
fn prefetch_line(line: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is only a hint: it never faults and changes no memory (and the address
    // lies inside `line`). SSE is part of the x86_64 baseline.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T1 }>(line.as_ptr().cast())
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = line;
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::mfcc::{LOGS, ln_all};

    /// `ln` in `V`'s lanes of `xs`, through memory.
    ///
    /// # Safety
    /// The CPU supports V's instruction set.
    unsafe fn ln_lanes<V: Lanes>(xs: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; xs.len()];
        for (x, y) in xs.chunks_exact(V::L).zip(out.chunks_exact_mut(V::L)) {
            // SAFETY: the chunks hold V::L values; the caller guarantees the instructions.
            unsafe { ln(V::load(x.as_ptr())).store(y.as_mut_ptr()) };
        }
        out
    }

    #[test]
    fn lane_ln_gives_the_bits_of_the_scalar_one() {
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let xs: Vec<f64> = (0..LOGS * 2000)
            .map(|i| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                match i % 3 {
                    // Any positive normal number, numbers near 1, and filterbank-like energies.
                    0 => f64::from_bits((rng >> 12) | ((1 + rng % 2045) << 52)),
                    1 => 1.0 + ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-3,
                    _ => (rng >> 11) as f64 * 1e-3,
                }
            })
            .collect();
        let want: Vec<f64> = xs
            .chunks_exact(LOGS)
            .flat_map(|c| ln_all(c.try_into().unwrap()))
            .collect();
        let mut checked = 0;
        if is_x86_feature_detected!("avx512f") {
            // SAFETY: checked just above.
            assert_eq!(unsafe { ln_lanes::<Avx512>(&xs) }, want);
            checked += 1;
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: checked just above.
            assert_eq!(unsafe { ln_lanes::<Avx2>(&xs) }, want);
            checked += 1;
        }
        if checked == 0 {
            eprintln!("no AVX2 or AVX-512 on this CPU: lane ln not checked");
        }
    }
}
