//! Engine choices of the SAM run that the CLI passes down (`segment --method sam
//! --sam-candle-encoder / --sam-portable-kernels / --sam-profile`); the library reads no
//! environment variables, so a run is described by its arguments alone.

/// How the network is computed, not what it computes: every choice gives the same masks up
/// to float rounding (the encoder choice and the kernel choice change the order of the
/// arithmetic, the profile only prints).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SamOptions {
    /// candle-transformers' image encoder even on the CPU, where grainbreak's TinyViT / ViT
    /// passes are the default (A/B timing and agreement checks).
    pub candle_encoder: bool,
    /// The portable loops of the decoder's upscaling tail instead of its AVX2 + FMA
    /// intrinsics on CPUs that have them (A/B tests of the intrinsics).
    pub portable_kernels: bool,
    /// Stage times of the decoder printed to stderr, per batch.
    pub profile: bool,
}
