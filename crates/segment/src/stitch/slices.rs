//! Per-slice section bookkeeping: dense section ids, areas, and the slice-pair contingency
//! tables that every linking decision of the stitcher is made from.

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, Shape};
use rayon::prelude::*;
use std::collections::HashMap;

/// The 2D objects ("sections") of every z-slice, renumbered densely per slice.
///
/// Input labels of one slice are arbitrary u32 values (0 = background); section `k` of slice
/// `z` is the k-th distinct non-zero value in increasing order, so the numbering depends only on
/// the input, never on thread scheduling.
pub struct Sections {
    /// Per voxel: 1-based local section id within its slice, 0 for background.
    pub local: Vec<u32>,
    /// `offset[z]` = global index of section 0 of slice z; `offset[nz]` = total sections.
    pub offset: Vec<usize>,
    /// Pixel count of every section (global index).
    pub area: Vec<u64>,
    /// Input label value of every section (global index).
    pub value: Vec<u32>,
}

impl Sections {
    /// Number of sections in slice `z`.
    pub fn count(&self, z: usize) -> usize {
        self.offset[z + 1] - self.offset[z]
    }
    /// Global index of local (1-based) id `k` in slice `z`.
    pub fn global(&self, z: usize, k: u32) -> usize {
        self.offset[z] + k as usize - 1
    }
    /// Slice of a global section index.
    pub fn slice_of(&self, g: usize) -> usize {
        self.offset.partition_point(|&o| o <= g) - 1
    }
}

/// Builds [`Sections`] from a stack of independently labelled slices. One pass per slice,
/// slices in parallel.
pub fn sections(labels: &[u32], shape: Shape) -> Result<Sections> {
    check_shape(labels.len(), shape)?;
    let plane = shape[1] * shape[2];
    let per: Vec<(Vec<u32>, Vec<u32>, Vec<u64>)> = labels
        .par_chunks(plane)
        .map(|sl| {
            let mut vals: Vec<u32> = sl.iter().cloned().filter(|&v| v != 0).collect();
            vals.sort_unstable();
            vals.dedup();
            let map: HashMap<u32, u32> = vals
                .iter()
                .enumerate()
                .map(|(i, &v)| (v, i as u32 + 1))
                .collect();
            let mut area = vec![0u64; vals.len()];
            let loc: Vec<u32> = sl
                .iter()
                .map(|&v| {
                    if v == 0 {
                        0
                    } else {
                        let k = map[&v];
                        area[k as usize - 1] += 1;
                        k
                    }
                })
                .collect();
            (loc, vals, area)
        })
        .collect();
    let mut offset = Vec::with_capacity(shape[0] + 1);
    let (mut local, mut area, mut value) =
        (Vec::with_capacity(labels.len()), Vec::new(), Vec::new());
    offset.push(0);
    for (loc, vals, a) in per {
        local.extend_from_slice(&loc);
        value.extend_from_slice(&vals);
        area.extend_from_slice(&a);
        offset.push(area.len());
    }
    if area.len() > u32::MAX as usize {
        return Err(SegmentError::LabelOverflow {
            max: u32::MAX as u64,
        });
    }
    Ok(Sections {
        local,
        offset,
        area,
        value,
    })
}

/// One non-zero entry of a slice-pair contingency table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Overlap {
    /// Global section index in the lower slice.
    pub a: usize,
    /// Global section index in the upper slice.
    pub b: usize,
    /// Pixels where both sections are present.
    pub pixels: u64,
}

/// Contingency table between slices `z1` and `z2`: every pair of sections sharing at least one
/// (y, x) pixel, with the shared pixel count, computed in one pass over the two slices and
/// returned sorted by (a, b) for determinism.
pub fn pair_table(s: &Sections, shape: Shape, z1: usize, z2: usize) -> Vec<Overlap> {
    let plane = shape[1] * shape[2];
    let l1 = &s.local[z1 * plane..(z1 + 1) * plane];
    let l2 = &s.local[z2 * plane..(z2 + 1) * plane];
    let mut m: HashMap<(u32, u32), u64> = HashMap::new();
    for (&a, &b) in l1.iter().zip(l2) {
        if a != 0 && b != 0 {
            *m.entry((a, b)).or_insert(0) += 1;
        }
    }
    let mut v: Vec<Overlap> = m
        .into_iter()
        .map(|((a, b), c)| Overlap {
            a: s.global(z1, a),
            b: s.global(z2, b),
            pixels: c,
        })
        .collect();
    v.sort_unstable_by_key(|o| (o.a, o.b));
    v
}

/// Intersection over union of two sections from their areas and shared pixels.
pub fn iou(area_a: u64, area_b: u64, shared: u64) -> f64 {
    let u = area_a + area_b - shared;
    if u == 0 {
        0.0
    } else {
        shared as f64 / u as f64
    }
}

/// Overlap fraction of the smaller section: shared / min(area_a, area_b). 1 when one section
/// lies inside the other's footprint, as a grain's small polar section inside the next one.
pub fn overlap_fraction(area_a: u64, area_b: u64, shared: u64) -> f64 {
    let m = area_a.min(area_b);
    if m == 0 {
        0.0
    } else {
        shared as f64 / m as f64
    }
}

/// Labels the 2D connected components of equal non-zero values in every z-slice separately
/// (4- or 8-connectivity in the slice plane), numbering them 1..=n per slice in raster order of
/// their first pixel. This is how a stack of per-slice segmentations looks when each slice was
/// labelled on its own, and it splits a mask that painting left in several pieces.
pub fn label_slice_components(labels: &[u32], shape: Shape, eight: bool) -> Result<Vec<u32>> {
    check_shape(labels.len(), shape)?;
    let (ny, nx) = (shape[1], shape[2]);
    let plane = ny * nx;
    let mut out = vec![0u32; labels.len()];
    out.par_chunks_mut(plane)
        .zip(labels.par_chunks(plane))
        .for_each(|(o, l)| {
            let mut next = 0u32;
            let mut stack: Vec<usize> = Vec::new();
            for start in 0..plane {
                if l[start] == 0 || o[start] != 0 {
                    continue;
                }
                next += 1;
                let v = l[start];
                o[start] = next;
                stack.push(start);
                while let Some(i) = stack.pop() {
                    let (y, x) = ((i / nx) as isize, (i % nx) as isize);
                    for dy in -1isize..=1 {
                        for dx in -1isize..=1 {
                            if (dy == 0 && dx == 0) || (!eight && dy != 0 && dx != 0) {
                                continue;
                            }
                            let (yy, xx) = (y + dy, x + dx);
                            if yy < 0 || xx < 0 || yy >= ny as isize || xx >= nx as isize {
                                continue;
                            }
                            let j = yy as usize * nx + xx as usize;
                            if l[j] == v && o[j] == 0 {
                                o[j] = next;
                                stack.push(j);
                            }
                        }
                    }
                }
            }
        });
    Ok(out)
}
