//! Which instruction set the hand-vectorised code of gesturegen runs (the model's kernels, the MFCC
//! filterbank): the best this CPU has, or a lower one named by the environment variable
//! `GESTUREGEN_ISA` (`avx512`, `avx2`, `portable`), to test the other code paths on a machine that
//! has them all. The one place that variable is read.
//!
//! ```
//! let isa = isa::Isa::detect();
//! assert!(isa.supported());
//! ```

/// Instruction sets the kernels are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// 512-bit vectors (x86-64 AVX-512F): 32-column panels, 8-row micro-tiles.
    Avx512,
    /// 256-bit vectors with fused multiply-add (x86-64 AVX2 + FMA): 16-column panels, 6-row tiles.
    Avx2Fma,
    /// Portable loops (auto-vectorised for the baseline target).
    Portable,
}

impl Isa {
    /// The instruction set the kernels use: the best of this CPU, or a lower one named by the
    /// environment variable `GESTUREGEN_ISA` (`avx512`, `avx2`, `portable`) — for testing the
    /// other code paths on a machine that has them all; a value this CPU can't run, or an unknown
    /// one, leaves the best. Read once per process.
    pub fn detect() -> Isa {
        static CHOSEN: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let wanted = match std::env::var("GESTUREGEN_ISA").as_deref() {
                Ok("avx512") => Some(Isa::Avx512),
                Ok("avx2") => Some(Isa::Avx2Fma),
                Ok("portable") => Some(Isa::Portable),
                _ => None,
            };
            wanted
                .filter(|isa| isa.supported())
                .unwrap_or_else(Isa::best)
        })
    }

    /// The best instruction set of this CPU.
    pub fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2Fma;
            }
        }
        Isa::Portable
    }

    /// Whether this CPU can run code for `self`.
    pub fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}
