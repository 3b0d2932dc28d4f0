//! Binary clean-up of the thresholded solid: hole filling, small-object removal, opening.

use crate::edt::distance_transform_edt;
use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, Connectivity, Shape};
use crate::label::{label, label_sizes};
use rayon::prelude::*;

/// Fills holes: every background region that is not connected (with `conn` connectivity) to
/// the border of the volume becomes foreground — `scipy.ndimage.binary_fill_holes` in 3D
/// (whose default structure is 6-connectivity for the background). The background is labelled
/// with the parallel [`label`] (union-find per z-slab, then stitched), the labels met on the six
/// faces are marked as open, and every other background label is filled. This replaces a
/// sequential breadth-first flood from the border: same set, but every core works (see docs/decisions.md, "Measurements behind code choices"). Memory: one byte per voxel for
/// the background mask and four for its labels, freed on return (below the pipeline's peak, which
/// comes later with the distance map and the watershed labels). Returns the number of voxels
/// filled.
pub fn fill_holes(mask: &mut [bool], shape: Shape, conn: Connectivity) -> Result<usize> {
    check_shape(mask.len(), shape)?;
    let [nz, ny, nx] = shape;
    let background: Vec<bool> = mask.par_iter().map(|&m| !m).collect();
    let (lab, n) = label(&background, shape, conn)?;
    drop(background);
    if n == 0 {
        return Ok(0);
    }
    let mut open = vec![false; n as usize + 1];
    let plane = ny * nx;
    let mut mark = |i: usize| open[lab[i] as usize] = true;
    for z in [0, nz - 1] {
        (z * plane..(z + 1) * plane).for_each(&mut mark);
    }
    for z in 0..nz {
        for y in [0, ny - 1] {
            let row = z * plane + y * nx;
            (row..row + nx).for_each(&mut mark);
        }
        for y in 0..ny {
            let row = z * plane + y * nx;
            mark(row);
            mark(row + nx - 1);
        }
    }
    open[0] = true;
    let filled = mask
        .par_iter_mut()
        .zip(lab.par_iter())
        .with_min_len(1 << 14)
        .map(|(m, &l)| {
            if open[l as usize] {
                0usize
            } else {
                *m = true;
                1
            }
        })
        .sum();
    Ok(filled)
}

/// Removes connected objects (with `conn` connectivity) of fewer than `min_voxels` voxels —
/// `skimage.morphology.remove_small_objects`. Returns the number of objects removed.
pub fn remove_small_objects(
    mask: &mut [bool],
    shape: Shape,
    min_voxels: u64,
    conn: Connectivity,
) -> Result<usize> {
    if min_voxels <= 1 {
        return Ok(0);
    }
    let (lab, _) = label(mask, shape, conn)?;
    let sizes = label_sizes(&lab);
    let removed = sizes
        .iter()
        .skip(1)
        .filter(|&&s| s > 0 && s < min_voxels)
        .count();
    mask.par_iter_mut().zip(lab.par_iter()).for_each(|(m, &l)| {
        if l != 0 && sizes[l as usize] < min_voxels {
            *m = false;
        }
    });
    Ok(removed)
}

/// Binary opening by a Euclidean ball of radius `radius` (in the unit of `spacing`): erosion
/// keeps voxels farther than `radius` from the background, dilation keeps voxels within
/// `radius` of the eroded set. Both steps are exact thresholds of the EDT, so the ball honours
/// anisotropic spacing and any radius costs the same. Removes bridges and spurs thinner than
/// the ball. The outside of the volume counts as neither solid nor pore (grains cut by the
/// border are not eroded from the border), unlike scipy's default `border_value=0`.
pub fn binary_opening(
    mask: &mut [bool],
    shape: Shape,
    spacing: [f64; 3],
    radius: f64,
) -> Result<()> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(SegmentError::InvalidParameter {
            name: "opening radius",
            reason: format!("{radius} must be finite and > 0"),
        });
    }
    let d = distance_transform_edt(mask, shape, spacing)?;
    let r = radius as f32;
    let eroded: Vec<bool> = d.par_iter().map(|&v| v > r).collect();
    drop(d);
    if !eroded.iter().any(|&e| e) {
        mask.iter_mut().for_each(|m| *m = false);
        return Ok(());
    }
    let inv: Vec<bool> = eroded.par_iter().map(|&e| !e).collect();
    drop(eroded);
    let d2 = distance_transform_edt(&inv, shape, spacing)?;
    mask.par_iter_mut()
        .zip(d2.par_iter())
        .for_each(|(m, &v)| *m = *m && v <= r);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{unravel, Neighbours};

    #[test]
    fn fills_enclosed_cavity_but_not_open_one() {
        // 7^3 hollow cube with a cavity at the centre, plus a tunnel to the border in a copy.
        let shape = [7, 7, 7];
        let idx = |z: usize, y: usize, x: usize| (z * 7 + y) * 7 + x;
        let mut m = vec![false; 343];
        for z in 1..6 {
            for y in 1..6 {
                for x in 1..6 {
                    m[idx(z, y, x)] = true;
                }
            }
        }
        m[idx(3, 3, 3)] = false;
        m[idx(3, 3, 2)] = false;
        let mut open = m.clone();
        open[idx(3, 3, 1)] = false; // tunnel from the cavity to the outside
        assert_eq!(fill_holes(&mut m, shape, Connectivity::Six).unwrap(), 2);
        assert!(m[idx(3, 3, 3)] && m[idx(3, 3, 2)]);
        assert_eq!(fill_holes(&mut open, shape, Connectivity::Six).unwrap(), 0);
        assert!(!open[idx(3, 3, 3)]);
    }

    /// The breadth-first flood from the border that `fill_holes` replaced, as a reference.
    fn fill_holes_bfs(mask: &mut [bool], shape: Shape, conn: Connectivity) -> usize {
        let [nz, ny, nx] = shape;
        let nb = Neighbours::new(shape, conn);
        let mut reached = vec![false; mask.len()];
        let mut stack: Vec<usize> = Vec::new();
        for i in 0..mask.len() {
            let (z, y, x) = unravel(i, shape);
            let border = z == 0 || y == 0 || x == 0 || z + 1 == nz || y + 1 == ny || x + 1 == nx;
            if border && !mask[i] {
                reached[i] = true;
                stack.push(i);
            }
        }
        while let Some(i) = stack.pop() {
            let (z, y, x) = unravel(i, shape);
            nb.for_each(i, z, y, x, |j| {
                if !mask[j] && !reached[j] {
                    reached[j] = true;
                    stack.push(j);
                }
            });
        }
        let mut filled = 0;
        for (m, r) in mask.iter_mut().zip(reached) {
            if !*m && !r {
                *m = true;
                filled += 1;
            }
        }
        filled
    }

    #[test]
    fn fill_holes_equals_the_border_flood_on_random_volumes() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for (k, shape) in [[1, 9, 13], [7, 8, 9], [13, 5, 17], [2, 2, 2], [1, 1, 5]]
            .into_iter()
            .enumerate()
        {
            for p in [0.3, 0.55, 0.7] {
                let n = shape[0] * shape[1] * shape[2];
                let m: Vec<bool> = (0..n).map(|_| rng.random_bool(p)).collect();
                for conn in [
                    Connectivity::Six,
                    Connectivity::Eighteen,
                    Connectivity::TwentySix,
                ] {
                    let (mut a, mut b) = (m.clone(), m.clone());
                    let fa = fill_holes(&mut a, shape, conn).unwrap();
                    let fb = fill_holes_bfs(&mut b, shape, conn);
                    assert_eq!((fa, &a), (fb, &b), "case {k} p {p} {conn:?}");
                }
            }
        }
    }

    #[test]
    fn removes_only_small_objects() {
        let shape = [1, 5, 9];
        let mut m = vec![false; 45];
        m[0] = true; // size 1
        for x in 4..9 {
            m[2 * 9 + x] = true; // size 5
        }
        assert_eq!(
            remove_small_objects(&mut m, shape, 3, Connectivity::Six).unwrap(),
            1
        );
        assert!(!m[0]);
        assert_eq!(m.iter().filter(|&&v| v).count(), 5);
    }

    #[test]
    fn opening_cuts_thin_bridge_between_blobs() {
        // Two 7x7x7 cubes joined by a 1-voxel-thick bridge; opening with r = 1.5 removes the
        // bridge and keeps most of the cubes.
        let shape = [9, 9, 21];
        let n = 9 * 9 * 21;
        let idx = |z: usize, y: usize, x: usize| (z * 9 + y) * 21 + x;
        let mut m = vec![false; n];
        for z in 1..8 {
            for y in 1..8 {
                for x in (1..8).chain(13..20) {
                    m[idx(z, y, x)] = true;
                }
            }
        }
        for x in 8..13 {
            m[idx(4, 4, x)] = true;
        }
        binary_opening(&mut m, shape, [1.0; 3], 1.5).unwrap();
        let (_, k) = label(&m, shape, Connectivity::TwentySix).unwrap();
        assert_eq!(k, 2);
        assert!(!m[idx(4, 4, 10)]);
        assert!(m[idx(4, 4, 4)] && m[idx(4, 4, 16)]);
    }
}
