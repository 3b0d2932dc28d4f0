//! `grainbreak-segment`: the classical 3D grain segmentation (no model weights needed) and the
//! scoring used to judge every segmenter.
//!
//! Pipeline (spam / scikit-image semantics, see `shared/design/reconstruction.md`):
//! percentile normalisation -> median / Gaussian / bilateral denoising -> surface threshold
//! (default), Otsu, multi-Otsu or manual threshold -> fill holes -> remove small objects ->
//! optional opening -> exact EDT -> peak_local_max (default) or h-maxima markers ->
//! marker-controlled watershed of -EDT masked to the solid -> saddle merge with its ratio read
//! from the volume ([`saddle`]) -> post-processing (border grains, minimum volume,
//! over/under-segmentation QC).
//!
//! Every step is a plain function on a C-order slice plus `shape = [nz, ny, nx]` and
//! `spacing = [dz, dy, dx]` in metres, scikit-image style; [`pipeline::segment`] chains them.

#![warn(missing_docs)]

pub mod binary;
pub mod chunked;
pub mod edt;
pub mod error;
pub mod features;
pub mod forest;
pub mod grey;
pub mod grid;
pub mod label;
pub mod markers;
pub mod maxfilter;
pub mod median;
pub mod normalize;
pub mod pipeline;
pub mod pixel_classifier;
pub mod postprocess;
pub mod saddle;
pub mod score;

pub mod smooth;
pub mod stitch;
pub mod threshold;
pub mod watershed;

pub use error::{Result, SegmentError};
pub use grid::{Connectivity, Shape};
