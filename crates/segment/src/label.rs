//! Connected-component labelling of a binary volume.
//!
//! Algorithm: two-pass raster scan with union–find (Rosenfeld & Pfaltz 1966; Wu, Otoo &
//! Suzuki 2009 for the union–find variant), parallelised over slabs of z-planes: each slab is
//! labelled on its own, the slabs are then stitched along their boundary planes, and final
//! labels are handed out in raster order of each component's first voxel. That order does not
//! depend on how the volume was cut into slabs, so the result is identical for any number of
//! threads and equal to `scipy.ndimage.label` with the same structuring element.

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, Connectivity, Shape, SyncPtr};
use grainbreak_volume::union_find::{find, union};
use rayon::prelude::*;

/// Labels the connected components of `mask` (true = object) with `conn` connectivity.
/// Returns the label volume (0 = background, objects numbered 1..=n in raster order of their
/// first voxel) and n. Memory: 4 bytes/voxel for the output plus one u32 per provisional label.
pub fn label(mask: &[bool], shape: Shape, conn: Connectivity) -> Result<(Vec<u32>, u32)> {
    let n = check_shape(mask.len(), shape)?;
    let [nz, ny, nx] = shape;
    let plane = ny * nx;
    let back = conn.backward_offsets();
    let threads = rayon::current_num_threads().max(1);
    let nslab = (threads * 4).min(nz).max(1);
    let zb: Vec<usize> = (0..=nslab).map(|k| k * nz / nslab).collect();
    let mut out = vec![0u32; n];

    // Pass 1 per slab: provisional labels local to the slab (1-based), local union-find.
    let mut slabs: Vec<&mut [u32]> = Vec::with_capacity(nslab);
    {
        let mut rest: &mut [u32] = &mut out;
        for k in 0..nslab {
            let (a, b) = rest.split_at_mut((zb[k + 1] - zb[k]) * plane);
            slabs.push(a);
            rest = b;
        }
    }
    let locals: Vec<Result<Vec<u32>>> = slabs
        .into_par_iter()
        .enumerate()
        .map(|(k, lab)| {
            let z0 = zb[k];
            let mut parent: Vec<u32> = vec![0];
            for lz in 0..(zb[k + 1] - z0) {
                for y in 0..ny {
                    for x in 0..nx {
                        let li = lz * plane + y * nx + x;
                        if !mask[z0 * plane + li] {
                            continue;
                        }
                        let mut cur = 0u32;
                        for o in &back {
                            let (zz, yy, xx) =
                                (lz as isize + o[0], y as isize + o[1], x as isize + o[2]);
                            if zz < 0 || yy < 0 || xx < 0 || yy >= ny as isize || xx >= nx as isize
                            {
                                continue;
                            }
                            let nl = lab[zz as usize * plane + yy as usize * nx + xx as usize];
                            if nl == 0 {
                                continue;
                            }
                            if cur == 0 {
                                cur = nl;
                            } else if nl != cur {
                                union(&mut parent, cur, nl);
                            }
                        }
                        if cur == 0 {
                            if parent.len() >= u32::MAX as usize {
                                return Err(SegmentError::LabelOverflow {
                                    max: u32::MAX as u64 - 1,
                                });
                            }
                            cur = parent.len() as u32;
                            parent.push(cur);
                        }
                        lab[li] = cur;
                    }
                }
            }
            Ok(parent)
        })
        .collect();
    let mut locals: Vec<Vec<u32>> = locals.into_iter().collect::<Result<_>>()?;

    // Global provisional ids: slab k's local id l becomes offset[k] + l.
    let mut offset = vec![0u64; nslab + 1];
    for k in 0..nslab {
        offset[k + 1] = offset[k] + (locals[k].len() as u64 - 1);
    }
    let total = offset[nslab];
    if total >= u32::MAX as u64 {
        return Err(SegmentError::LabelOverflow {
            max: u32::MAX as u64 - 1,
        });
    }
    let mut parent: Vec<u32> = Vec::with_capacity(total as usize + 1);
    parent.push(0);
    for (k, loc) in locals.iter_mut().enumerate() {
        for l in 1..loc.len() {
            let r = find(loc, l as u32);
            parent.push(offset[k] as u32 + r);
        }
    }
    drop(locals);
    // Shift slab-local labels to global provisional ids (parallel, disjoint slabs).
    let ptr = SyncPtr(out.as_mut_ptr());
    (0..nslab).into_par_iter().for_each(|k| {
        let off = offset[k] as u32;
        if off == 0 {
            return;
        }
        let p = ptr.get();
        for i in zb[k] * plane..zb[k + 1] * plane {
            // SAFETY: slab k owns indices [zb[k]*plane, zb[k+1]*plane), disjoint across k.
            unsafe {
                if *p.add(i) != 0 {
                    *p.add(i) += off;
                }
            }
        }
    });
    // Stitch slab boundaries: first plane of slab k against the planes before it.
    for k in 1..nslab {
        let z = zb[k];
        for y in 0..ny {
            for x in 0..nx {
                let i = z * plane + y * nx + x;
                let a = out[i];
                if a == 0 {
                    continue;
                }
                for o in back.iter().filter(|o| o[0] == -1) {
                    let (yy, xx) = (y as isize + o[1], x as isize + o[2]);
                    if yy < 0 || xx < 0 || yy >= ny as isize || xx >= nx as isize {
                        continue;
                    }
                    let b = out[(z - 1) * plane + yy as usize * nx + xx as usize];
                    if b != 0 {
                        union(&mut parent, a, b);
                    }
                }
            }
        }
    }
    // Final numbering: roots in increasing provisional id = raster order of first voxels.
    let mut final_id = vec![0u32; parent.len()];
    let mut next = 0u32;
    for id in 1..parent.len() {
        let r = find(&mut parent, id as u32);
        if r == id as u32 {
            next += 1;
            final_id[id] = next;
        } else {
            final_id[id] = final_id[r as usize];
        }
    }
    out.par_iter_mut().for_each(|v| {
        if *v != 0 {
            *v = final_id[*v as usize];
        }
    });
    Ok((out, next))
}

/// Voxel count of every label 0..=max_label (index = label).
pub fn label_sizes(labels: &[u32]) -> Vec<u64> {
    let max = labels.par_iter().cloned().max().unwrap_or(0) as usize;
    labels
        .par_chunks(1 << 20)
        .fold(
            || vec![0u64; max + 1],
            |mut acc, ch| {
                for &l in ch {
                    acc[l as usize] += 1;
                }
                acc
            },
        )
        .reduce(
            || vec![0u64; max + 1],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        )
}

/// Renumbers the non-zero labels to 1..=n keeping their relative order (like
/// `skimage.segmentation.relabel_sequential`); returns n.
pub fn relabel_sequential(labels: &mut [u32]) -> u32 {
    let sizes = label_sizes(labels);
    let mut map = vec![0u32; sizes.len()];
    let mut n = 0u32;
    for (l, &s) in sizes.iter().enumerate().skip(1) {
        if s > 0 {
            n += 1;
            map[l] = n;
        }
    }
    labels.par_iter_mut().for_each(|v| *v = map[*v as usize]);
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Reference labelling by breadth-first search, numbered in raster order.
    fn bfs_label(mask: &[bool], shape: Shape, conn: Connectivity) -> Vec<u32> {
        let nb = crate::grid::Neighbours::new(shape, conn);
        let mut out = vec![0u32; mask.len()];
        let mut next = 0;
        for s in 0..mask.len() {
            if !mask[s] || out[s] != 0 {
                continue;
            }
            next += 1;
            out[s] = next;
            let mut q = std::collections::VecDeque::from([s]);
            while let Some(i) = q.pop_front() {
                let (z, y, x) = crate::grid::unravel(i, shape);
                nb.for_each(i, z, y, x, |j| {
                    if mask[j] && out[j] == 0 {
                        out[j] = next;
                        q.push_back(j);
                    }
                });
            }
        }
        out
    }

    #[test]
    fn matches_bfs_for_all_connectivities() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for trial in 0..30 {
            let shape = [
                rng.random_range(1..20),
                rng.random_range(1..12),
                rng.random_range(1..12),
            ];
            let n: usize = shape.iter().product();
            let p = rng.random_range(0.2..0.7);
            let mask: Vec<bool> = (0..n).map(|_| rng.random_bool(p)).collect();
            for conn in [
                Connectivity::Six,
                Connectivity::Eighteen,
                Connectivity::TwentySix,
            ] {
                let (got, k) = label(&mask, shape, conn).unwrap();
                let want = bfs_label(&mask, shape, conn);
                assert_eq!(got, want, "trial {trial} {conn:?}");
                assert_eq!(k, want.iter().cloned().max().unwrap_or(0));
            }
        }
    }

    #[test]
    fn diagonal_voxels_join_only_with_26() {
        let mut mask = vec![false; 8];
        mask[0] = true;
        mask[7] = true;
        assert_eq!(label(&mask, [2, 2, 2], Connectivity::Six).unwrap().1, 2);
        assert_eq!(
            label(&mask, [2, 2, 2], Connectivity::Eighteen).unwrap().1,
            2
        );
        assert_eq!(
            label(&mask, [2, 2, 2], Connectivity::TwentySix).unwrap().1,
            1
        );
    }

    #[test]
    fn relabel_keeps_order() {
        let mut l = vec![0, 7, 7, 3, 0, 9];
        assert_eq!(relabel_sequential(&mut l), 3);
        assert_eq!(l, vec![0, 2, 2, 1, 0, 3]);
    }
}
