//! `grainbreak-sam`: the paper's reconstruction (section 2.3): the Segment Anything Model run on
//! every z-slice of a CT volume with a 32 x 32 grid of point prompts, the 2D masks turned into
//! per-slice label maps and stitched along z into 3D grains.
//!
//! - [`checkpoint`]: loading official checkpoints (`.pth` and `.safetensors`) by path, with the
//!   variant (ViT-B / ViT-L / ViT-H / MobileSAM) detected from tensor names and shapes.
//! - [`model`]: the network (candle-transformers' `segment_anything::Sam` for the image
//!   encoder) and the reference image preprocessing (longest side 1024, PIL bilinear).
//! - [`tinyvit`]: MobileSAM's TinyViT encoder on the CPU in fused parallel passes (the same
//!   network and weights as candle-transformers' TinyViT, several times faster).
//! - [`decoder`]: grainbreak's prompt encoder + mask decoder on the same weights, batched
//!   without repeating the image embedding per prompt, with the transposed convolutions of the
//!   upscaling written as matrix products (see the module docs for the equivalence).
//! - [`predictor`]: [`predictor::CandlePredictor`], the real model behind
//!   `grainbreak_segment::stitch::amg::generator::MaskPredictor`.
//! - [`volume`]: [`volume::segment_volume_sam`], the per-slice AMG -> label policy -> z-stitch
//!   -> optional 3D refinement driver.
//! - [`random`] and [`pth`]: random-weight checkpoints in the official tensor layout
//!   (tests and benchmarks; no real weights can be downloaded on the build machines).
//!
//! Reference: Kirillov et al., "Segment Anything", ICCV 2023; Zhang et al., "Faster Segment
//! Anything: Towards Lightweight SAM for Mobile Applications" (MobileSAM), 2023.

#![warn(missing_docs)]

pub mod checkpoint;
// `kernels` first: its `dispatch!` macro is used by `cpu`, `tinyvit` and `vit`.
#[macro_use]
mod kernels;
mod consts;
mod cpu;
pub mod decoder;
pub mod error;
pub mod model;
pub mod options;
pub mod oracle;
pub mod predictor;
pub mod pth;
pub mod random;
pub mod seeds;
pub mod tinyvit;
pub mod vit;
pub mod volume;

pub use checkpoint::{Checkpoint, ModelSpec, Variant};
pub use error::{Result, SamError};
pub use model::{DeviceChoice, SamModel};
pub use options::SamOptions;
pub use predictor::CandlePredictor;
pub use volume::{
    segment_volume, segment_volume_sam, OracleModel, PromptMode, SamSummary, SamVolumeOptions,
    SliceModel, SliceStats,
};
