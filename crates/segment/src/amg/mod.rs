//! Post-processing of the Segment Anything automatic mask generator (the reference
//! `SamAutomaticMaskGenerator`), as pure functions on logits and masks so that it is tested
//! without a network: point grid and preprocessing geometry ([`geometry`]), stability score,
//! boxes, box NMS, small-region clean-up ([`masks`]), the generation loop behind a
//! [`generator::MaskPredictor`] ([`generator`]) and the per-slice label policy ([`policy`]).
//! Reference: Kirillov et al., "Segment Anything", ICCV 2023, and `segment_anything/utils/amg.py`.
//!
//! Declared from `stitch/mod.rs` (one module line in the crate root is all this helper may add):
//! the path is `grainbreak_segment::stitch::amg`.

pub mod generator;
pub mod geometry;
pub mod masks;
pub mod policy;

#[cfg(test)]
mod tests;
