//! Pass 3: the in-memory post-processing decided on the tables alone.

use super::labels::Tables;
use crate::error::{Result, SegmentError};
use crate::grid::Shape;
use crate::pipeline::{SegmentParams, SegmentSummary};
use crate::saddle::SaddleGraph;
use std::collections::HashMap;

/// The saddle merge or spam's over-segmentation merge, border and small-grain removal and
/// sequential numbering, as `pipeline::mask_to_labels` does them on the whole label volume,
/// on the tables alone.
pub(super) fn decide(
    t: &Tables,
    _shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    summary: &mut SegmentSummary,
) -> Result<(HashMap<u64, u32>, u32)> {
    let mut names: Vec<u64> = t
        .sizes
        .iter()
        .filter(|(_, &s)| s > 0)
        .map(|(&k, _)| k)
        .collect();
    names.sort_unstable();
    summary.n_markers = names.len() as u32;
    if names.len() as u64 >= u32::MAX as u64 {
        return Err(SegmentError::LabelOverflow {
            max: u32::MAX as u64 - 1,
        });
    }
    // Label l (1-based) = names[l - 1], the in-memory numbering.
    let id: HashMap<u64, u32> = names
        .iter()
        .enumerate()
        .map(|(i, &k)| (k, i as u32 + 1))
        .collect();
    let n = names.len();
    let mut size = vec![0u64; n + 1];
    for (k, &s) in &t.sizes {
        if let Some(&l) = id.get(k) {
            size[l as usize] = s;
        }
    }
    let mut border = vec![false; n + 1];
    for k in &t.border {
        if let Some(&l) = id.get(k) {
            border[l as usize] = true;
        }
    }
    // group[l]: the label l ends up in.
    let mut group: Vec<u32> = (0..=n as u32).collect();
    if let Some(m) = params.merge_saddle {
        let mut max_dist = vec![0f32; n + 1];
        for (k, &d) in &t.max_dist {
            if let Some(&l) = id.get(k) {
                max_dist[l as usize] = d;
            }
        }
        let mut saddles: Vec<((u32, u32), f32)> = t
            .saddles
            .iter()
            .filter_map(|((a, b), &s)| {
                let (la, lb) = (*id.get(a)?, *id.get(b)?);
                Some(((la.min(lb), la.max(lb)), s))
            })
            .collect();
        saddles.sort_unstable_by_key(|p| p.0);
        let (map, choice) = SaddleGraph { max_dist, saddles }.merge_choosing(m.given())?;
        group = map;
        summary.merged += choice.merged;
        summary.saddle = Some(choice);
    }
    if let Some(thr) = params.merge_over {
        if !(thr.is_finite() && thr > 0.0) {
            return Err(SegmentError::InvalidParameter {
                name: "merge threshold",
                reason: format!("{thr} must be > 0"),
            });
        }
        let fa = [
            spacing[1] * spacing[2],
            spacing[0] * spacing[2],
            spacing[0] * spacing[1],
        ];
        let mut pairs: Vec<((u32, u32), f64)> = t
            .contacts
            .iter()
            .filter_map(|((a, b), c)| {
                let (la, lb) = (*id.get(a)?, *id.get(b)?);
                let area = c[0] as f64 * fa[0] + c[1] as f64 * fa[1] + c[2] as f64 * fa[2];
                Some(((la.min(lb), la.max(lb)), area))
            })
            .collect();
        pairs.sort_by_key(|p| p.0);
        let mut best: Vec<(f64, u32)> = vec![(0.0, 0); n + 1];
        for &((a, b), area) in &pairs {
            if area > best[a as usize].0 {
                best[a as usize] = (area, b);
            }
            if area > best[b as usize].0 {
                best[b as usize] = (area, a);
            }
        }
        let vvox = spacing[0] * spacing[1] * spacing[2];
        let mut done = vec![false; n + 1];
        for a in 1..=n {
            let (area, b) = best[a];
            if b == 0 || size[a] == 0 {
                continue;
            }
            let v = size[a] as f64 * vvox;
            let r_eq = (3.0 * v / (4.0 * std::f64::consts::PI)).cbrt();
            let coef = area * r_eq / v;
            if coef > thr && !done[a] && !done[b as usize] {
                done[a] = true;
                done[b as usize] = true;
                group[b as usize] = a as u32;
                summary.merged += 1;
            }
        }
    }
    // Grains after the merge: sizes and border contact of their parts.
    let mut gsize = vec![0u64; n + 1];
    let mut gborder = vec![false; n + 1];
    for l in 1..=n {
        let g = group[l] as usize;
        gsize[g] += size[l];
        gborder[g] |= border[l];
    }
    let mut keep = vec![false; n + 1];
    for g in 1..=n {
        if gsize[g] == 0 || group[g] as usize != g {
            continue;
        }
        if params.remove_border && gborder[g] {
            summary.border_grains_removed += 1;
            continue;
        }
        if params.min_grain_voxels > 1 && gsize[g] < params.min_grain_voxels {
            summary.small_grains_removed += 1;
            continue;
        }
        keep[g] = true;
    }
    let mut final_id = vec![0u32; n + 1];
    let mut next = 0u32;
    for g in 1..=n {
        if keep[g] {
            next += 1;
            final_id[g] = next;
        }
    }
    let out = names
        .iter()
        .enumerate()
        .map(|(i, &k)| (k, final_id[group[i + 1] as usize]))
        .collect();
    Ok((out, next))
}
