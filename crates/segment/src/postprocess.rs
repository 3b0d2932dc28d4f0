//! Post-processing of a grain label volume: border grains, minimum volume, and spam's
//! quality-control coefficients with automatic merge / re-split.
//!
//! spam (Andò et al., `spam.label`): the under-segmentation coefficient of a grain is its
//! convex volume over its volume (1 for a convex grain, well above 1 for two grains glued
//! together); the over-segmentation coefficient is `A_max * r_eq / V`, with `A_max` the largest
//! contact area with one neighbour and `r_eq` the equivalent-sphere radius (about 1.2 for the
//! two halves of a sphere cut through its centre, near 0 for grains touching at a point).

use crate::edt::distance_transform_edt;
use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, relative_spacing, Connectivity, Shape};
use crate::label::{label_sizes, relabel_sequential};
use crate::markers::{h_maxima, label_markers};
use crate::watershed::{watershed_in_place, WatershedOptions};
use rayon::prelude::*;
use std::collections::HashMap;

/// Sets to 0 every label that has a voxel on a face of the volume (grains cut by the field
/// of view, whose shape and size are wrong). Returns how many labels were removed.
pub fn remove_border_labels(labels: &mut [u32], shape: Shape) -> Result<usize> {
    check_shape(labels.len(), shape)?;
    let [nz, ny, nx] = shape;
    let max = labels.par_iter().cloned().max().unwrap_or(0) as usize;
    let mut touch = vec![false; max + 1];
    for z in 0..nz {
        for y in 0..ny {
            let row = &labels[(z * ny + y) * nx..(z * ny + y + 1) * nx];
            if z == 0 || z + 1 == nz || y == 0 || y + 1 == ny {
                row.iter().for_each(|&l| touch[l as usize] = true);
            } else {
                touch[row[0] as usize] = true;
                touch[row[nx - 1] as usize] = true;
            }
        }
    }
    touch[0] = false;
    let removed = touch.iter().filter(|&&t| t).count();
    labels.par_iter_mut().for_each(|l| {
        if touch[*l as usize] {
            *l = 0;
        }
    });
    Ok(removed)
}

/// Sets to 0 every label with fewer than `min_voxels` voxels. Returns how many were removed.
pub fn remove_small_labels(labels: &mut [u32], min_voxels: u64) -> usize {
    if min_voxels <= 1 {
        return 0;
    }
    let sizes = label_sizes(labels);
    let removed = sizes
        .iter()
        .skip(1)
        .filter(|&&s| s > 0 && s < min_voxels)
        .count();
    labels.par_iter_mut().for_each(|l| {
        if *l != 0 && sizes[*l as usize] < min_voxels {
            *l = 0;
        }
    });
    removed
}

/// Inclusive bounding box `[z0, z1, y0, y1, x0, x1]` of every label (index = label; `None`
/// for absent labels and for 0).
pub fn bounding_boxes(labels: &[u32], shape: Shape) -> Result<Vec<Option<[usize; 6]>>> {
    check_shape(labels.len(), shape)?;
    let [_, ny, nx] = shape;
    let max = labels.par_iter().cloned().max().unwrap_or(0) as usize;
    let merge = |mut a: Vec<Option<[usize; 6]>>, b: Vec<Option<[usize; 6]>>| {
        for (x, y) in a.iter_mut().zip(b) {
            if let Some(q) = y {
                *x = Some(match *x {
                    None => q,
                    Some(p) => [
                        p[0].min(q[0]),
                        p[1].max(q[1]),
                        p[2].min(q[2]),
                        p[3].max(q[3]),
                        p[4].min(q[4]),
                        p[5].max(q[5]),
                    ],
                });
            }
        }
        a
    };
    let boxes = labels
        .par_chunks(ny * nx)
        .enumerate()
        .fold(
            || vec![None; max + 1],
            |mut acc: Vec<Option<[usize; 6]>>, (z, plane)| {
                for y in 0..ny {
                    for x in 0..nx {
                        let l = plane[y * nx + x] as usize;
                        if l == 0 {
                            continue;
                        }
                        acc[l] = Some(match acc[l] {
                            None => [z, z, y, y, x, x],
                            Some(p) => [
                                p[0].min(z),
                                p[1].max(z),
                                p[2].min(y),
                                p[3].max(y),
                                p[4].min(x),
                                p[5].max(x),
                            ],
                        });
                    }
                }
                acc
            },
        )
        .reduce(|| vec![None; max + 1], merge);
    Ok(boxes)
}

/// Contact areas between touching grains, counted as shared voxel faces (6-neighbour pairs
/// with different non-zero labels) times the face area in m^2. Returns `((a, b), area_m2)`
/// with `a < b`, sorted. (spam counts the neighbour's voxels inside a one-voxel dilation;
/// faces are the closer estimate of an area and honour anisotropic spacing.)
pub fn contact_areas(
    labels: &[u32],
    shape: Shape,
    spacing: [f64; 3],
) -> Result<Vec<((u32, u32), f64)>> {
    check_shape(labels.len(), shape)?;
    let [nz, ny, nx] = shape;
    let plane = ny * nx;
    let counts = (0..nz)
        .into_par_iter()
        .fold(HashMap::<(u32, u32), [u64; 3]>::new, |mut m, z| {
            let mut add = |a: u32, b: u32, axis: usize| {
                if a != 0 && b != 0 && a != b {
                    m.entry((a.min(b), a.max(b))).or_default()[axis] += 1;
                }
            };
            for y in 0..ny {
                for x in 0..nx {
                    let i = z * plane + y * nx + x;
                    let a = labels[i];
                    if a == 0 {
                        continue;
                    }
                    if x + 1 < nx {
                        add(a, labels[i + 1], 2);
                    }
                    if y + 1 < ny {
                        add(a, labels[i + nx], 1);
                    }
                    if z + 1 < nz {
                        add(a, labels[i + plane], 0);
                    }
                }
            }
            m
        })
        .reduce(HashMap::new, |mut a, b| {
            for (k, v) in b {
                let e = a.entry(k).or_default();
                for ax in 0..3 {
                    e[ax] += v[ax];
                }
            }
            a
        });
    // Face normal to axis k has the area of the other two spacings.
    let fa = [
        spacing[1] * spacing[2],
        spacing[0] * spacing[2],
        spacing[0] * spacing[1],
    ];
    let mut out: Vec<((u32, u32), f64)> = counts
        .into_iter()
        .map(|(k, c)| {
            (
                k,
                c[0] as f64 * fa[0] + c[1] as f64 * fa[1] + c[2] as f64 * fa[2],
            )
        })
        .collect();
    out.sort_by_key(|a| a.0);
    Ok(out)
}

/// spam's over-segmentation coefficient of every label (index = label): `(coefficient,
/// neighbour sharing the largest contact)`; `(0, 0)` for labels without a neighbour.
pub fn over_segmentation(
    labels: &[u32],
    shape: Shape,
    spacing: [f64; 3],
) -> Result<Vec<(f64, u32)>> {
    let contacts = contact_areas(labels, shape, spacing)?;
    let sizes = label_sizes(labels);
    let vvox = spacing[0] * spacing[1] * spacing[2];
    let mut best: Vec<(f64, u32)> = vec![(0.0, 0); sizes.len()];
    for &((a, b), area) in &contacts {
        // Ties keep the smaller neighbour label (contacts are sorted), deterministic.
        if area > best[a as usize].0 {
            best[a as usize] = (area, b);
        }
        if area > best[b as usize].0 {
            best[b as usize] = (area, a);
        }
    }
    Ok(best
        .iter()
        .enumerate()
        .map(|(l, &(area, nb))| {
            if l == 0 || sizes[l] == 0 || nb == 0 {
                return (0.0, 0);
            }
            let v = sizes[l] as f64 * vvox;
            let r_eq = (3.0 * v / (4.0 * std::f64::consts::PI)).cbrt();
            (area * r_eq / v, nb)
        })
        .collect())
}

/// Voxels of a label whose centres lie in the convex hull of the label's voxel centres, over
/// its voxel count: spam's under-segmentation coefficient. Exactly 1 for digitally convex
/// grains. The hull (parry3d's quickhull) is built from the boundary voxels only, and the
/// voxels inside it are counted row by row from the hull's facet planes, so the cost per grain
/// is (facets x rows of its bounding box), not (facets x voxels).
pub fn under_segmentation(labels: &[u32], shape: Shape) -> Result<Vec<f64>> {
    let boxes = bounding_boxes(labels, shape)?;
    let sizes = label_sizes(labels);
    Ok((0..boxes.len())
        .into_par_iter()
        .map(|l| match boxes[l] {
            Some(b) if l > 0 => convex_voxels(labels, shape, l as u32, b) as f64 / sizes[l] as f64,
            _ => 0.0,
        })
        .collect())
}

fn convex_voxels(labels: &[u32], shape: Shape, l: u32, b: [usize; 6]) -> u64 {
    use parry3d_f64::math::Vector3;
    let [_, ny, nx] = shape;
    let at = |z: usize, y: usize, x: usize| labels[(z * ny + y) * nx + x];
    let mut pts = Vec::new();
    let mut count = 0u64;
    for z in b[0]..=b[1] {
        for y in b[2]..=b[3] {
            for x in b[4]..=b[5] {
                if at(z, y, x) != l {
                    continue;
                }
                count += 1;
                let surf = z == b[0]
                    || z == b[1]
                    || y == b[2]
                    || y == b[3]
                    || x == b[4]
                    || x == b[5]
                    || at(z - 1, y, x) != l
                    || at(z + 1, y, x) != l
                    || at(z, y - 1, x) != l
                    || at(z, y + 1, x) != l
                    || at(z, y, x - 1) != l
                    || at(z, y, x + 1) != l;
                if surf {
                    pts.push(Vector3::new(z as f64, y as f64, x as f64));
                }
            }
        }
    }
    // Flat (coplanar) or tiny grains have no 3D hull: their convex volume is their own count.
    let hull = if pts.len() >= 4 {
        parry3d_f64::transformation::try_convex_hull(&pts).ok()
    } else {
        None
    };
    let Some((verts, faces)) = hull else {
        return count;
    };
    if faces.len() < 4 {
        return count;
    }
    let centroid = verts
        .iter()
        .fold(Vector3::new(0.0, 0.0, 0.0), |a, v| a + *v)
        / verts.len() as f64;
    // Outward planes n . p <= d, with a tolerance so lattice points on facets count as inside.
    let planes: Vec<([f64; 3], f64)> = faces
        .iter()
        .filter_map(|f| {
            let (a, b2, c) = (
                verts[f[0] as usize],
                verts[f[1] as usize],
                verts[f[2] as usize],
            );
            let mut nrm = (b2 - a).cross(c - a);
            let len = nrm.length();
            if len < 1e-12 {
                return None;
            }
            nrm /= len;
            let mut d = nrm.dot(a);
            if nrm.dot(centroid) > d {
                nrm = -nrm;
                d = -d;
            }
            Some(([nrm.x, nrm.y, nrm.z], d + 1e-7))
        })
        .collect();
    let mut inside = 0u64;
    for z in b[0]..=b[1] {
        for y in b[2]..=b[3] {
            let (mut lo, mut hi) = (b[4] as f64, b[5] as f64);
            for (n, d) in &planes {
                let rest = d - n[0] * z as f64 - n[1] * y as f64;
                if n[2].abs() < 1e-12 {
                    if rest < 0.0 {
                        hi = lo - 1.0;
                        break;
                    }
                } else if n[2] > 0.0 {
                    hi = hi.min(rest / n[2]);
                } else {
                    lo = lo.max(rest / n[2]);
                }
            }
            if hi >= lo {
                let (a, c) = (lo.ceil(), hi.floor());
                if c >= a {
                    inside += (c - a) as u64 + 1;
                }
            }
        }
    }
    inside.max(count)
}

/// Merges every grain whose over-segmentation coefficient exceeds `threshold` with the
/// neighbour it shares the largest contact with (spam `fixOversegmentation`): flagged grains
/// are visited in increasing label order and each grain takes part in at most one merge per
/// call. Relabels sequentially; returns the number of merges.
pub fn merge_over_segmented(
    labels: &mut [u32],
    shape: Shape,
    spacing: [f64; 3],
    threshold: f64,
) -> Result<usize> {
    if !(threshold.is_finite() && threshold > 0.0) {
        return Err(SegmentError::InvalidParameter {
            name: "merge threshold",
            reason: format!("{threshold} must be > 0"),
        });
    }
    let coef = over_segmentation(labels, shape, spacing)?;
    let mut map: Vec<u32> = (0..coef.len() as u32).collect();
    let mut done = vec![false; coef.len()];
    let mut merges = 0;
    for a in 1..coef.len() {
        let (c, b) = coef[a];
        if c > threshold && !done[a] && !done[b as usize] {
            done[a] = true;
            done[b as usize] = true;
            map[b as usize] = a as u32;
            merges += 1;
        }
    }
    if merges > 0 {
        labels.par_iter_mut().for_each(|l| *l = map[*l as usize]);
        relabel_sequential(labels);
    }
    Ok(merges)
}

/// Re-splits every grain whose under-segmentation coefficient exceeds `threshold` (spam
/// `fixUndersegmentation`, with the grain's own distance map instead of a stricter grey
/// threshold): inside the grain's bounding box, h-maxima markers with the smaller `h`
/// (voxels of the finest spacing) and a watershed of the grain's negated EDT. The split is kept
/// only if it gives >= 2 pieces of >= `min_voxels` voxels each, all with a lower coefficient
/// than the original grain. New pieces get fresh labels; relabels sequentially at the end.
/// Returns the number of grains split.
pub fn resplit_under_segmented(
    labels: &mut [u32],
    shape: Shape,
    spacing: [f64; 3],
    threshold: f64,
    h: f64,
    min_voxels: u64,
) -> Result<usize> {
    if !(threshold.is_finite() && threshold >= 1.0) {
        return Err(SegmentError::InvalidParameter {
            name: "re-split threshold",
            reason: format!("{threshold} must be >= 1"),
        });
    }
    let coef = under_segmentation(labels, shape)?;
    let boxes = bounding_boxes(labels, shape)?;
    let (rel, _) = relative_spacing(spacing);
    let [_, ny, nx] = shape;
    let mut next = labels.par_iter().cloned().max().unwrap_or(0) as u64 + 1;
    let mut splits = 0;
    for l in 1..coef.len() {
        if coef[l] <= threshold {
            continue;
        }
        let Some(b) = boxes[l] else { continue };
        let sub = [b[1] - b[0] + 1, b[3] - b[2] + 1, b[5] - b[4] + 1];
        let idx = |z: usize, y: usize, x: usize| ((b[0] + z) * ny + b[2] + y) * nx + b[4] + x;
        let mut mask = vec![false; sub[0] * sub[1] * sub[2]];
        for z in 0..sub[0] {
            for y in 0..sub[1] {
                for x in 0..sub[2] {
                    mask[(z * sub[1] + y) * sub[2] + x] = labels[idx(z, y, x)] == l as u32;
                }
            }
        }
        if mask.iter().all(|&m| m) {
            continue; // a full box is convex
        }
        let dist = distance_transform_edt(&mask, sub, rel)?;
        let mk = h_maxima(&dist, Some(&mask), sub, h, Connectivity::TwentySix)?;
        let (mut lab, nm) = label_markers(&mk, sub, Connectivity::TwentySix)?;
        if nm < 2 {
            continue;
        }
        let neg: Vec<f32> = dist.iter().map(|d| -d).collect();
        watershed_in_place(
            &neg,
            &mut lab,
            Some(&mask),
            sub,
            WatershedOptions {
                rel_spacing: rel,
                ..Default::default()
            },
        )?;
        let sizes = label_sizes(&lab);
        if sizes.iter().skip(1).any(|&s| s < min_voxels.max(1)) {
            continue;
        }
        let piece_coef = under_segmentation(&lab, sub)?;
        if piece_coef.iter().skip(1).any(|&c| c >= coef[l]) {
            continue;
        }
        if next + nm as u64 >= u32::MAX as u64 {
            return Err(SegmentError::LabelOverflow {
                max: u32::MAX as u64 - 1,
            });
        }
        for z in 0..sub[0] {
            for y in 0..sub[1] {
                for x in 0..sub[2] {
                    let k = lab[(z * sub[1] + y) * sub[2] + x];
                    if k != 0 {
                        labels[idx(z, y, x)] = (next + k as u64 - 1) as u32;
                    }
                }
            }
        }
        next += nm as u64;
        splits += 1;
    }
    if splits > 0 {
        relabel_sequential(labels);
    }
    Ok(splits)
}

/// Merge neighbouring grains whose shared boundary is not a neck: with `dist` the distance map
/// of the solid, two regions a, b touching across faces (6-neighbours) are merged when the
/// highest distance on their boundary (the saddle, min of the two voxels' distances) reaches
/// `ratio` times the smaller of their maxima. Two grains in contact meet at a neck (the saddle
/// is well below both centres); one grain cut in two by a spurious marker is cut through its
/// body (the saddle is near the smaller piece's maximum). The relative test does not depend on
/// the grain size in voxels, unlike an absolute h. Pairs are merged by decreasing ratio with
/// the maxima of merged groups updated, so a chain of pieces merges step by step. Labels are
/// renumbered 1..n. Returns the number of merges. [`crate::saddle`] has the graph, the
/// ratio chosen from the data and the merge itself.
pub fn merge_by_saddle(
    labels: &mut [u32],
    dist: &[f32],
    shape: Shape,
    ratio: f64,
) -> Result<usize> {
    Ok(crate::saddle::merge_saddle_auto(labels, dist, shape, Some(ratio))?.merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(shape: Shape, c: [f64; 3], r: f64, lab: u32, out: &mut [u32]) {
        let [nz, ny, nx] = shape;
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let d2 = (z as f64 - c[0]).powi(2)
                        + (y as f64 - c[1]).powi(2)
                        + (x as f64 - c[2]).powi(2);
                    if d2 <= r * r {
                        out[(z * ny + y) * nx + x] = lab;
                    }
                }
            }
        }
    }

    /// Two balls of radius 8 whose centres are `gap` apart, split at the mid-plane x = 20
    /// into labels 1 and 2, with the distance map of their union.
    fn two_balls(gap: f64) -> (Vec<u32>, Vec<f32>, Shape) {
        let shape = [24, 24, 40];
        let mut l = vec![0u32; 24 * 24 * 40];
        ball(shape, [12.0, 12.0, 20.0 - gap / 2.0], 8.0, 1, &mut l);
        ball(shape, [12.0, 12.0, 20.0 + gap / 2.0], 8.0, 1, &mut l);
        let mask: Vec<bool> = l.iter().map(|&v| v != 0).collect();
        let d = distance_transform_edt(&mask, shape, [1.0; 3]).unwrap();
        for (i, v) in l.iter_mut().enumerate() {
            if *v != 0 && i % 40 >= 20 {
                *v = 2;
            }
        }
        (l, d, shape)
    }

    #[test]
    fn saddle_merge_joins_a_cut_grain_and_keeps_a_neck() {
        // Centres 4 apart: one thick body cut through (saddle 7.75 of max 8, ratio ~0.97).
        let (mut l, d, shape) = two_balls(4.0);
        assert_eq!(merge_by_saddle(&mut l, &d, shape, 0.8).unwrap(), 1);
        assert_eq!(l.iter().copied().max(), Some(1));
        // Centres 14 apart: two balls meeting at a neck of radius sqrt(64 - 49) = 3.9
        // (saddle ~3.4 of max 8, ratio ~0.45): two grains stay.
        let (mut l, d, shape) = two_balls(14.0);
        assert_eq!(merge_by_saddle(&mut l, &d, shape, 0.8).unwrap(), 0);
        assert_eq!(l.iter().copied().max(), Some(2));
        // The same neck merges when the ratio asked is below its own.
        assert_eq!(merge_by_saddle(&mut l, &d, shape, 0.3).unwrap(), 1);
        assert!(merge_by_saddle(&mut l, &d, shape, 1.5).is_err());
    }

    #[test]
    fn border_and_small_labels_are_removed() {
        let mut l = vec![0u32; 5 * 5 * 5];
        l[0] = 1; // corner: border
        l[2 * 25 + 2 * 5 + 2] = 2; // centre, 1 voxel
        l[2 * 25 + 2 * 5 + 1] = 3;
        l[2 * 25 + 5 + 1] = 3;
        assert_eq!(remove_border_labels(&mut l, [5, 5, 5]).unwrap(), 1);
        assert_eq!(l[0], 0);
        assert_eq!(remove_small_labels(&mut l, 2), 1);
        assert_eq!(l.iter().filter(|&&v| v == 3).count(), 2);
        assert_eq!(l.iter().filter(|&&v| v == 2).count(), 0);
    }

    #[test]
    fn contact_area_of_two_boxes_honours_spacing() {
        // Label 1 at x < 3, label 2 at x >= 3 in a 2x4x6 block: 8 shared x-faces.
        let shape = [2, 4, 6];
        let l: Vec<u32> = (0..48).map(|i| if i % 6 < 3 { 1 } else { 2 }).collect();
        let c = contact_areas(&l, shape, [2.0, 3.0, 5.0]).unwrap();
        assert_eq!(c, vec![((1, 2), 8.0 * 6.0)]);
    }

    #[test]
    fn halves_of_a_sphere_are_over_segmented_and_a_pair_of_spheres_is_under_segmented() {
        let shape = [25, 25, 45];
        let n = 25 * 25 * 45;
        // Sphere r = 10 cut in half at x = 12: coefficient close to the analytic 1.19.
        let mut l = vec![0u32; n];
        ball(shape, [12.0, 12.0, 12.0], 10.0, 1, &mut l);
        for (i, v) in l.iter_mut().enumerate() {
            if *v == 1 && i % 45 > 12 {
                *v = 2;
            }
        }
        let o = over_segmentation(&l, shape, [1.0; 3]).unwrap();
        assert!(o[1].0 > 1.0 && o[1].0 < 1.4, "{:?}", o[1]);
        assert_eq!(o[1].1, 2);
        assert_eq!(
            merge_over_segmented(&mut l, shape, [1.0; 3], 0.8).unwrap(),
            1
        );
        assert_eq!(l.iter().cloned().max().unwrap(), 1);
        // One sphere is (nearly) convex; two overlapping spheres under one label are not.
        let u = under_segmentation(&l, shape).unwrap();
        assert!((u[1] - 1.0).abs() < 0.02, "{}", u[1]);
        let mut two = vec![0u32; n];
        ball(shape, [12.0, 12.0, 11.0], 9.0, 1, &mut two);
        ball(shape, [12.0, 12.0, 31.0], 9.0, 1, &mut two);
        for x in 19..24 {
            two[(12 * 25 + 12) * 45 + x] = 1; // thin bridge keeps them one label
            two[(12 * 25 + 13) * 45 + x] = 1;
        }
        let u = under_segmentation(&two, shape).unwrap();
        assert!(u[1] > 1.2, "{}", u[1]);
        assert_eq!(
            resplit_under_segmented(&mut two, shape, [1.0; 3], 1.1, 0.5, 50).unwrap(),
            1
        );
        assert_eq!(two.iter().cloned().max().unwrap(), 2);
        assert_ne!(two[(12 * 25 + 12) * 45 + 11], two[(12 * 25 + 12) * 45 + 31]);
    }
}
