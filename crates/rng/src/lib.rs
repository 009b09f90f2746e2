//! The project's one seeded random generator: SplitMix64 (Steele, Lea & Flood 2014). Its whole
//! state is one `u64` (saved with a training checkpoint), it is trivially seedable, passes
//! BigCrush, and gives the same sequence on every platform, so a seed fixes a training run, a
//! `synth` motion and an FGD autoencoder alike.
//!
//! ```
//! let mut r = rng::SplitMix64::new(7);
//! let u = r.next_f64();
//! assert!((0.0..1.0).contains(&u));
//! ```

/// SplitMix64.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitMix64 {
    /// The generator state (the seed before the first draw).
    pub state: u64,
}

impl SplitMix64 {
    /// A generator whose whole output is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// The generator `draws` draws ahead of this one, at once: the state only ever advances by a
    /// constant, so draw k of the result is draw `draws + k` of this generator (what lets a long
    /// sequence be drawn in parallel pieces that together equal drawing it in order).
    pub fn ahead(&self, draws: u64) -> Self {
        SplitMix64 {
            state: self
                .state
                .wrapping_add(draws.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 24 random bits (every value an exact f32).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.next_f64() < p
    }

    /// +1 or −1 with equal probability.
    pub fn sign(&mut self) -> f64 {
        if self.chance(0.5) { 1.0 } else { -1.0 }
    }

    /// An independent generator for one sub-stream, seeded from this one.
    pub fn fork(&mut self) -> SplitMix64 {
        SplitMix64::new(self.next_u64())
    }

    /// Fisher–Yates shuffle (index `j` drawn as `next_u64 mod (i + 1)`).
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_splitmix64_reference_sequence() {
        // The published test vector for seed 1234567 (the reference C implementation).
        let mut r = SplitMix64::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
        assert_eq!(r.next_u64(), 9817491932198370423);
    }

    #[test]
    fn ahead_skips_exactly_that_many_draws() {
        let mut r = SplitMix64::new(99);
        let start = r;
        let seq: Vec<u64> = (0..40).map(|_| r.next_u64()).collect();
        for skip in [0usize, 1, 17, 39] {
            assert_eq!(start.ahead(skip as u64).next_u64(), seq[skip]);
        }
        assert_eq!(start.ahead(40), r);
    }

    #[test]
    fn floats_are_the_top_bits_and_stay_in_the_half_open_interval() {
        let mut a = SplitMix64::new(7);
        let mut b = a;
        for _ in 0..10_000 {
            let bits = b.next_u64();
            let u = a.next_f64();
            assert_eq!(u, (bits >> 11) as f64 / 9_007_199_254_740_992.0);
            assert!((0.0..1.0).contains(&u));
        }
        let mut c = SplitMix64::new(7);
        let mut d = c;
        assert_eq!(c.next_f32(), (d.next_u64() >> 40) as f32 / 16_777_216.0);
    }

    #[test]
    fn shuffle_is_a_permutation_fixed_by_the_seed() {
        let mut v: Vec<u32> = (0..50).collect();
        SplitMix64::new(3).shuffle(&mut v);
        let mut w: Vec<u32> = (0..50).collect();
        SplitMix64::new(3).shuffle(&mut w);
        assert_eq!(v, w);
        assert_ne!(v, (0..50).collect::<Vec<_>>());
        v.sort_unstable();
        assert_eq!(v, (0..50).collect::<Vec<_>>());
    }
}
