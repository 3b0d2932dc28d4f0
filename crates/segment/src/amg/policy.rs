//! From SAM's overlapping masks to one label map per slice (the paper does not say how; this
//! policy is grainbreak's, documented in `shared/design/reconstruction.md`).

use super::generator::MaskRecord;
use crate::error::{Result, SegmentError};
use crate::stitch::label_slice_components;

/// Parameters of [`masks_to_labels`].
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct LabelPolicy {
    /// Drop masks whose mean grey value (same scale as the `grey` slice) is below this: on CT,
    /// SAM also segments pore regions, which are darker than grains. `None` keeps all masks.
    pub pore_grey: Option<f32>,
    /// Drop masks covering more than this fraction of the slice (the whole-sample or
    /// background mask SAM returns for points in the pore space).
    pub max_area_fraction: f64,
    /// Minimum pixels of a final connected piece.
    pub min_area: u64,
}

impl Default for LabelPolicy {
    fn default() -> Self {
        Self {
            pore_grey: None,
            max_area_fraction: 0.5,
            min_area: 10,
        }
    }
}

/// Why masks were dropped, and what is left.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct PolicyStats {
    /// Masks given to the policy.
    pub masks_in: u64,
    /// Dropped as pore: mean grey below `pore_grey`.
    pub dropped_pore: u64,
    /// Dropped for covering more than `max_area_fraction` of the slice.
    pub dropped_too_large: u64,
    /// Masks painted over completely by smaller masks.
    pub hidden: u64,
    /// Connected pieces smaller than `min_area` removed.
    pub pieces_too_small: u64,
    /// Labels in the slice's label map.
    pub labels_out: u64,
}

/// Label map (`h` x `w`, 0 = unlabelled, 1..=n) from overlapping masks: drop pore masks (mean
/// grey below `pore_grey`) and oversized masks, paint the rest by decreasing area so that a
/// small mask nested in a large one (a grain inside a grain-cluster mask) wins, ties by input
/// order; split every painted label into its 8-connected pieces; drop pieces below
/// `min_area`; number the rest 1..=n in raster order of their first pixel.
pub fn masks_to_labels(
    masks: &[MaskRecord],
    h: usize,
    w: usize,
    grey: Option<&[f32]>,
    p: &LabelPolicy,
) -> Result<(Vec<u32>, PolicyStats)> {
    let n = h * w;
    if let Some(g) = grey {
        if g.len() != n {
            return Err(SegmentError::InvalidParameter {
                name: "grey",
                reason: format!("{} values for a {h} x {w} slice", g.len()),
            });
        }
    }
    if !(p.max_area_fraction.is_finite() && p.max_area_fraction > 0.0 && p.max_area_fraction <= 1.0)
    {
        return Err(SegmentError::InvalidParameter {
            name: "max_area_fraction",
            reason: format!("{} must be in (0, 1]", p.max_area_fraction),
        });
    }
    let mut st = PolicyStats {
        masks_in: masks.len() as u64,
        ..Default::default()
    };
    let mut order: Vec<usize> = Vec::new();
    for (i, m) in masks.iter().enumerate() {
        if m.mask.len() != n {
            return Err(SegmentError::InvalidParameter {
                name: "mask",
                reason: format!("mask {i} has {} pixels, slice {h} x {w}", m.mask.len()),
            });
        }
        let area = m.mask.iter().filter(|&&v| v).count();
        if area as f64 > p.max_area_fraction * n as f64 {
            st.dropped_too_large += 1;
            continue;
        }
        if let (Some(t), Some(g)) = (p.pore_grey, grey) {
            let s: f64 = m
                .mask
                .iter()
                .zip(g)
                .filter(|(&v, _)| v)
                .map(|(_, &x)| x as f64)
                .sum();
            if area == 0 || s / (area as f64) < t as f64 {
                st.dropped_pore += 1;
                continue;
            }
        }
        order.push(i);
    }
    let area = |i: usize| masks[i].mask.iter().filter(|&&v| v).count();
    order.sort_by_key(|&i| std::cmp::Reverse(area(i)));
    let mut paint = vec![0u32; n];
    for &i in &order {
        for (px, &v) in paint.iter_mut().zip(&masks[i].mask) {
            if v {
                *px = i as u32 + 1;
            }
        }
    }
    let mut seen = vec![false; masks.len() + 1];
    paint.iter().for_each(|&l| seen[l as usize] = true);
    st.hidden = order.iter().filter(|&&i| !seen[i + 1]).count() as u64;
    let mut lab = label_slice_components(&paint, [1, h, w], true)?;
    let nl = lab.iter().cloned().max().unwrap_or(0) as usize;
    let mut size = vec![0u64; nl + 1];
    lab.iter().for_each(|&l| size[l as usize] += 1);
    let mut map = vec![0u32; nl + 1];
    let mut k = 0;
    for l in 1..=nl {
        if size[l] >= p.min_area {
            k += 1;
            map[l] = k;
        } else {
            st.pieces_too_small += 1;
        }
    }
    lab.iter_mut().for_each(|l| *l = map[*l as usize]);
    st.labels_out = k as u64;
    Ok((lab, st))
}
