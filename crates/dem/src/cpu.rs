//! What the CPU can run, as values the type system checks.
//!
//! Invariant: a function that runs AVX2 instructions is safe to call only with an [`Avx2`]
//! token, and the only way to make one is [`Avx2::detect`], which asks the CPU. A `bool`
//! parameter ("pass true only when AVX2 is available") made those functions unsound: safe
//! code could pass `true` on a CPU without AVX2 and execute illegal instructions.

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
