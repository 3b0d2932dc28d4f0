//! What the CPU can run, as values the type system checks (one detection for every crate).
//!
//! Invariant: a function that runs AVX2 (or AVX2 + FMA) instructions is safe to call only
//! with the matching token, and the only way to make one is its `detect`, which asks the CPU.
//! A `bool` parameter ("pass true only when AVX2 is available") made such functions unsound:
//! safe code could pass `true` on a CPU without AVX2 and execute illegal instructions.

/// Proof that this CPU executes AVX2 (private field: made only by [`Avx2::detect`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx2(());

impl Avx2 {
    /// The token where the CPU has AVX2 (x86-64 with the feature), else `None`.
    pub fn detect() -> Option<Avx2> {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx2").then_some(Avx2(()))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            None
        }
    }
}

/// Proof that this CPU executes AVX2 and FMA (made only by [`Avx2Fma::detect`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx2Fma(());

impl Avx2Fma {
    /// The token where the CPU has AVX2 and FMA, else `None`.
    pub fn detect() -> Option<Avx2Fma> {
        #[cfg(target_arch = "x86_64")]
        {
            (std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"))
            .then_some(Avx2Fma(()))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            None
        }
    }

    /// AVX2 + FMA implies AVX2.
    pub fn avx2(self) -> Avx2 {
        Avx2(())
    }
}
