//! Sizes shared by the mask decoder's tensor path ([`crate::decoder`]) and its CPU path
//! ([`crate::cpu`]): fixed by SAM's architecture, the same for every variant.

/// Transformer width of the prompt side (all SAM variants).
pub const EMBED: usize = 256;
/// Side of the image-embedding grid.
pub const GRID: usize = 64;
/// Image tokens of the embedding grid.
pub(crate) const TOKENS: usize = GRID * GRID;
/// Attention heads of every decoder attention.
pub(crate) const HEADS: usize = 8;
/// Mask tokens of the decoder (the single-mask output and the three multimask outputs).
pub(crate) const N_MASK_TOKENS: usize = 4;
/// Tokens per prompt: output tokens (IoU + 4 masks) + point + padding point.
pub(crate) const N_TOK: usize = 1 + N_MASK_TOKENS + 2;
/// Head x token columns of the cross-attention score matrices.
pub(crate) const HT: usize = HEADS * N_TOK;
/// Channels per head of the decoder's downsampled (128-wide) cross attentions.
pub(crate) const HD: usize = 16;
/// Side of the square encoder input.
pub const IMG: usize = 1024;
