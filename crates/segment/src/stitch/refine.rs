//! 3D seeded-watershed refinement of stitched labels.

use crate::edt::distance_transform_edt;
use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, check_spacing, relative_spacing, Connectivity, Shape};
use crate::watershed::{watershed_in_place, WatershedOptions};
use rayon::prelude::*;

/// Parameters of [`refine_watershed`].
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct RefineOptions {
    /// A voxel of grain g is a marker when its distance to the pore is at least this fraction
    /// of g's largest distance: the grain's core, away from the slice-to-slice jitter of its
    /// boundary.
    pub core_fraction: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self { core_fraction: 0.5 }
    }
}

/// Re-draws the boundaries of stitched grains in 3D: Euclidean distance map of the solid
/// (`solid[i]` true), markers = the core of every stitched grain (see [`RefineOptions`]),
/// 26-connected watershed of -distance masked to the solid (the classical spam pipeline, with
/// the stitched labels as markers instead of h-maxima). Boundaries between grains move to the
/// distance-map saddles, solid voxels left unlabelled by stitching (dropped objects touching a
/// grain, jittered rims) join the nearest grain, and isolated unlabelled solid stays 0.
/// Labels keep their numbers; a grain whose core is empty keeps its own voxels as markers.
pub fn refine_watershed(
    labels: &[u32],
    solid: &[bool],
    shape: Shape,
    spacing_m: [f64; 3],
    o: &RefineOptions,
) -> Result<Vec<u32>> {
    check_shape(labels.len(), shape)?;
    check_shape(solid.len(), shape)?;
    check_spacing(spacing_m)?;
    if !(o.core_fraction.is_finite() && (0.0..=1.0).contains(&o.core_fraction)) {
        return Err(SegmentError::InvalidParameter {
            name: "core_fraction",
            reason: format!("{} must be in [0, 1]", o.core_fraction),
        });
    }
    let mask: Vec<bool> = solid
        .par_iter()
        .zip(labels)
        .map(|(&s, &l)| s || l != 0)
        .collect();
    let dist = distance_transform_edt(&mask, shape, spacing_m)?;
    let nl = labels.par_iter().cloned().max().unwrap_or(0) as usize;
    let mut dmax = vec![0f32; nl + 1];
    for (&l, &d) in labels.iter().zip(&dist) {
        if d > dmax[l as usize] {
            dmax[l as usize] = d;
        }
    }
    let f = o.core_fraction as f32;
    let mut markers: Vec<u32> = labels
        .par_iter()
        .zip(&dist)
        .map(|(&l, &d)| {
            if l != 0 && d >= f * dmax[l as usize] {
                l
            } else {
                0
            }
        })
        .collect();
    let neg: Vec<f32> = dist.par_iter().map(|&d| -d).collect();
    drop(dist);
    let (rel, _) = relative_spacing(spacing_m);
    watershed_in_place(
        &neg,
        &mut markers,
        Some(&mask),
        shape,
        WatershedOptions {
            connectivity: Connectivity::TwentySix,
            compactness: 0.0,
            rel_spacing: rel,
        },
    )?;
    Ok(markers)
}
