//! Stitching independently labelled 2D slices into 3D grains (the paper's SAM reconstruction
//! turns one mask map per z-slice into a 3D mask map; see `shared/design/reconstruction.md`).
//!
//! Algorithm, all decisions from slice-pair contingency tables (one pass over the pixels of
//! each pair):
//! 1. **Linking** of neighbouring slices z, z+1: candidate links are section pairs that share
//!    pixels; they are accepted greedily by decreasing IoU (ties by section index) with a
//!    one-to-one constraint (each section at most one predecessor and one successor) when
//!    their weight (IoU or overlap fraction of the smaller section) reaches `min_overlap`.
//!    One-to-one is what keeps a mask that bridges two grains in one slice from fusing them
//!    (Cellpose's stitch3D links each mask to its best match; micro-sam resolves conflicts
//!    with a multicut; greedy one-to-one is the simplest rule with the same guarantee per pair).
//! 2. **Bridge cuts**: a chain p -> m -> s whose ends p (z-1) and s (z+1) share less than
//!    half of the smaller one's pixels cannot be one grain (a grain moves far less than its own
//!    width in one slice), so m is detached from both and gap closing links p's and s's grains
//!    around it. This stops two grains from being chained through one bridging slice even when
//!    each pairwise link was one-to-one.
//! 3. **Gap closing**: a track ending at z is linked to a track starting at z + 1 + g
//!    (1 <= g <= `max_gap` missing slices) by the same greedy one-to-one rule on the table of
//!    slices z, z + 1 + g, smaller gaps first. With `fill_gaps` the missing sections are drawn
//!    as the intersection of the two end sections, on unlabelled pixels only.
//! 4. **Valley cut**: a track whose section area falls below `valley_ratio` of its largest
//!    area on both sides is two grains met cap to cap (a convex grain's area rises and falls
//!    once along z; the overlap rule accepts a small cap inside the next grain's section), so
//!    it is cut at the link beside the valley with the smaller IoU.
//! 5. **Piece attachment** (optional): a track starting at z whose first section lies mostly
//!    (>= `attach_fraction` of its area) inside one section of z-1 is a second branch of a
//!    non-convex grain (Y-shaped in z) and joins that grain; mirrored for track ends. The same
//!    geometry occurs where a grain rests under another's overhang, so a piece joins only if
//!    its volume is at most `attach_max_volume_ratio` of the grain's (a lobe is a small part
//!    of its grain; a neighbour is not), and only if its section at the junction is at least
//!    `attach_cap_ratio` of its own largest section (a lobe meets its grain at full width, a
//!    separate convex grain under an overhang with its narrowing cap). A track joins at most
//!    one grain, through the junction sharing the most pixels (a one-slice piece lies inside
//!    sections of both neighbouring slices; joining both fused two grains). On the
//!    independent phantom of bench/segment the unlimited rule merged 91 of 848 grains.
//! 6. **Minimum z-extent**: tracks spanning fewer than `min_z` slices are dropped (spurious
//!    single-slice masks); a track reaching the first or last slice needs only `min_z_ends`
//!    (default 1), because the scan's ends cut grains to any thickness.
//! 7. Optional [`refine::refine_watershed`]: 3D seeded watershed of the distance map of the
//!    solid with the cores of the stitched grains as markers.
//!
//! Output grains are numbered 1..=n in order of their first section (z, then input label value).

#[path = "../amg/mod.rs"]
pub mod amg;
pub mod link;
pub mod refine;
pub mod slices;

pub use link::{stitch, LinkWeight, StitchOptions, StitchReport};
pub use refine::{refine_watershed, RefineOptions};
pub use slices::label_slice_components;

#[cfg(test)]
mod tests;
