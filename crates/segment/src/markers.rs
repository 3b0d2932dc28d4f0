//! Watershed markers from the distance map: h-maxima (spam) and peak_local_max (scikit-image).

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, unravel, Connectivity, KeySet, Neighbours, Shape};
use crate::maxfilter::maximum_filter;
use rayon::prelude::*;

/// Order-preserving u32 key of a finite f32 (larger value, larger key).
#[inline]
pub(crate) fn f32_key(v: f32) -> u32 {
    let b = v.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// Marker voxels of the h-maxima transform: `skimage.morphology.h_maxima(image, h)` (and the
/// markers of spam's ITK watershed with `level = h`). A voxel `x` is marked when no voxel with
/// a strictly larger value can be reached from `x` along a path (with `conn` connectivity,
/// inside `mask`) whose values all stay above `image[x] - h`; i.e. `x` lies on the top plateau
/// of a maximum whose dynamic is at least `h`. This is the same set as
/// `image - reconstruction_by_dilation(image - h, image) >= h`.
///
/// Algorithm: only voxels without a strictly higher neighbour can qualify; from each such
/// candidate a breadth-first search explores `{image > image[x] - h}` and stops at the first
/// strictly higher voxel. Every voxel of the candidate's value met on the way shares its
/// answer (same component, same level), so a plateau is searched once. On a distance map the
/// searches stay inside the small caps of depth h around the maxima, which makes this much
/// faster than an iterative reconstruction or a sort of all voxels. Memory: the output (1 byte
/// per voxel) plus hash sets of the voxels visited by one search and of the decided plateau
/// voxels (a few per maximum), not a per-voxel stamp array: this step used to set the
/// pipeline's memory peak. Sequential, hence deterministic.
pub fn h_maxima(
    image: &[f32],
    mask: Option<&[bool]>,
    shape: Shape,
    h: f64,
    conn: Connectivity,
) -> Result<Vec<bool>> {
    let n = check_shape(image.len(), shape)?;
    if let Some(m) = mask {
        check_shape(m.len(), shape)?;
    }
    if !(h.is_finite() && h > 0.0) {
        return Err(SegmentError::InvalidParameter {
            name: "h",
            reason: format!("{h} must be finite and > 0"),
        });
    }
    if n >= u32::MAX as usize {
        return Err(SegmentError::TooLarge(n, "h_maxima"));
    }
    if let Some(i) = crate::grey::first_where(image, |v| !v.is_finite()) {
        return Err(SegmentError::NonFinite {
            index: i,
            value: image[i] as f64,
        });
    }
    let inside = |i: usize| mask.is_none_or(|m| m[i]);
    let nb = Neighbours::new(shape, conn);
    // Candidates: no strictly higher neighbour inside the mask. Row by row so that interior
    // voxels use flat offsets (no coordinate division, no bounds checks), stopping at the
    // first higher neighbour: almost every voxel of a distance map has one among the first
    // few, which makes this a small fraction of the search below.
    let [nz, ny, nx] = shape;
    let flat: Vec<isize> = nb
        .offsets()
        .iter()
        .map(|o| o[0] * (ny * nx) as isize + o[1] * nx as isize + o[2])
        .collect();
    let higher_nb = |i: usize, z: usize, y: usize, x: usize| -> bool {
        let v = image[i];
        if z > 0 && y > 0 && x > 0 && z + 1 < nz && y + 1 < ny && x + 1 < nx {
            flat.iter().any(|&d| {
                let j = (i as isize + d) as usize;
                image[j] > v && inside(j)
            })
        } else {
            let mut top = false;
            nb.for_each(i, z, y, x, |j| {
                if image[j] > v && inside(j) {
                    top = true;
                }
            });
            top
        }
    };
    let cand: Vec<u32> = (0..nz * ny)
        .into_par_iter()
        .with_min_len(16)
        .flat_map_iter(|row| {
            let (z, y, base) = (row / ny, row % ny, row * nx);
            (0..nx).filter_map(move |x| {
                let i = base + x;
                (inside(i) && !higher_nb(i, z, y, x)).then_some(i)
            })
        })
        .map(|i| i as u32)
        .collect();
    let mut marker = vec![false; n];
    // Plateau voxels already decided (their answer is in `marker`).
    let mut decided = KeySet::default();
    let mut visited = KeySet::default();
    let mut queue: std::collections::VecDeque<u32> = std::collections::VecDeque::new();
    let mut level: Vec<u32> = Vec::new();
    for &c in &cand {
        if decided.contains(&c) {
            continue;
        }
        let v = image[c as usize];
        let t = v as f64 - h;
        queue.clear();
        level.clear();
        visited.clear();
        queue.push_back(c);
        level.push(c);
        visited.insert(c);
        let mut higher = false;
        'bfs: while let Some(i) = queue.pop_front() {
            let i = i as usize;
            let (z, y, x) = unravel(i, shape);
            let mut found = false;
            nb.for_each(i, z, y, x, |j| {
                if found || !inside(j) {
                    return;
                }
                let w = image[j];
                if (w as f64) <= t {
                    return;
                }
                if w > v {
                    found = true;
                    return;
                }
                if !visited.insert(j as u32) {
                    return;
                }
                queue.push_back(j as u32);
                if w == v {
                    level.push(j as u32);
                }
            });
            if found {
                higher = true;
                break 'bfs;
            }
        }
        for &l in &level {
            decided.insert(l);
            marker[l as usize] = !higher;
        }
    }
    Ok(marker)
}

/// Options of [`peak_local_max`], named as in scikit-image.
#[derive(Clone, Copy, Debug)]
pub struct PeakOptions {
    /// Peaks closer than this (Chebyshev distance, voxels) to a higher accepted peak are
    /// dropped; the maximum filter window is `2 * min_distance + 1`.
    pub min_distance: usize,
    /// Only values strictly above this are peaks (scikit-image default: the image minimum,
    /// 0 for a distance map).
    pub threshold_abs: f32,
    /// Drop peaks within `min_distance` of the volume border (scikit-image default true;
    /// grainbreak defaults to false because grains cut by the border are still grains).
    pub exclude_border: bool,
}

/// Local maxima of `image` as `skimage.feature.peak_local_max`: voxels equal to the maximum
/// of their `(2 md + 1)^3` window and above `threshold_abs` (and inside `mask`), sorted by
/// decreasing value (ties in raster order, as numpy's stable argsort), then accepted greedily
/// unless within Chebyshev distance `< min_distance` of an already accepted peak. Returns the
/// flat indices of the accepted peaks in acceptance order. The greedy spacing test uses a
/// uniform grid of cells of edge `min_distance`, so it is O(peaks) instead of a k-d tree query.
pub fn peak_local_max(
    image: &[f32],
    mask: Option<&[bool]>,
    shape: Shape,
    opts: PeakOptions,
) -> Result<Vec<usize>> {
    let n = check_shape(image.len(), shape)?;
    if let Some(m) = mask {
        check_shape(m.len(), shape)?;
    }
    if opts.min_distance == 0 || opts.min_distance > 1000 {
        return Err(SegmentError::InvalidParameter {
            name: "min_distance",
            reason: format!("{} voxels must be in 1..=1000", opts.min_distance),
        });
    }
    let md = opts.min_distance;
    let maxf = maximum_filter(image, shape, md)?;
    let [nz, ny, nx] = shape;
    let border = |z: usize, y: usize, x: usize| {
        opts.exclude_border && {
            let b = md;
            z < b || y < b || x < b || z + b >= nz || y + b >= ny || x + b >= nx
        }
    };
    let mut cand: Vec<usize> = (0..n)
        .into_par_iter()
        .filter(|&i| {
            let v = image[i];
            if !(v > opts.threshold_abs) || v != maxf[i] || !mask.is_none_or(|m| m[i]) {
                return false;
            }
            let (z, y, x) = unravel(i, shape);
            !border(z, y, x)
        })
        .collect();
    drop(maxf);
    // Stable sort by decreasing value keeps raster order among equal values.
    cand.sort_by(|&a, &b| image[b].partial_cmp(&image[a]).unwrap());
    let cell = md;
    let (cz, cy, cx) = (nz.div_ceil(cell), ny.div_ceil(cell), nx.div_ceil(cell));
    let mut grid: std::collections::HashMap<usize, Vec<(usize, usize, usize)>> =
        std::collections::HashMap::new();
    let mut accepted = Vec::new();
    for &i in &cand {
        let (z, y, x) = unravel(i, shape);
        let (gz, gy, gx) = (z / cell, y / cell, x / cell);
        let mut ok = true;
        'outer: for az in gz.saturating_sub(1)..(gz + 2).min(cz) {
            for ay in gy.saturating_sub(1)..(gy + 2).min(cy) {
                for ax in gx.saturating_sub(1)..(gx + 2).min(cx) {
                    if let Some(v) = grid.get(&((az * cy + ay) * cx + ax)) {
                        for &(pz, py, px) in v {
                            let d = z.abs_diff(pz).max(y.abs_diff(py)).max(x.abs_diff(px));
                            if d < md {
                                ok = false;
                                break 'outer;
                            }
                        }
                    }
                }
            }
        }
        if ok {
            grid.entry((gz * cy + gy) * cx + gx)
                .or_default()
                .push((z, y, x));
            accepted.push(i);
        }
    }
    Ok(accepted)
}

/// Turns a set of marker voxels into watershed seed labels 1..=n (connected components with
/// `conn`, numbered in raster order, as `scipy.ndimage.label` of the marker mask).
pub fn label_markers(marker: &[bool], shape: Shape, conn: Connectivity) -> Result<(Vec<u32>, u32)> {
    crate::label::label(marker, shape, conn)
}

/// Seed labels from point peaks: each peak its own label, numbered in raster order.
pub fn peaks_to_labels(peaks: &[usize], n: usize) -> Result<(Vec<u32>, u32)> {
    if peaks.len() >= u32::MAX as usize {
        return Err(SegmentError::LabelOverflow {
            max: u32::MAX as u64 - 1,
        });
    }
    let mut sorted = peaks.to_vec();
    sorted.sort_unstable();
    let mut lab = vec![0u32; n];
    for (k, &i) in sorted.iter().enumerate() {
        lab[i] = k as u32 + 1;
    }
    Ok((lab, sorted.len() as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference h-maxima: reconstruction by dilation iterated to stability.
    fn h_maxima_reference(f: &[f32], shape: Shape, h: f32) -> Vec<bool> {
        let nb = Neighbours::new(shape, Connectivity::TwentySix);
        let mut rec: Vec<f32> = f.iter().map(|v| v - h).collect();
        loop {
            let mut changed = false;
            for i in 0..f.len() {
                let (z, y, x) = unravel(i, shape);
                let mut m = rec[i];
                nb.for_each(i, z, y, x, |j| m = m.max(rec[j]));
                let m = m.min(f[i]);
                if m > rec[i] {
                    rec[i] = m;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        // skimage shifts by a tiny resolution so that the peak plateau itself qualifies.
        f.iter().zip(&rec).map(|(a, b)| a - b >= h).collect()
    }

    #[test]
    fn h_maxima_1d_profile() {
        // peaks 5 (dynamic 5), 3.5 over saddle 3 (dynamic 0.5), 4 over saddle 2 (dynamic 2)
        let f = [0.0, 1.0, 5.0, 3.0, 3.5, 2.0, 4.0, 0.0f32];
        let m = h_maxima(&f, None, [1, 1, 8], 1.0, Connectivity::TwentySix).unwrap();
        assert_eq!(
            m,
            vec![false, false, true, false, false, false, true, false]
        );
        let m = h_maxima(&f, None, [1, 1, 8], 0.4, Connectivity::TwentySix).unwrap();
        assert_eq!(m, vec![false, false, true, false, true, false, true, false]);
        // h larger than every dynamic except the global maximum's
        let m = h_maxima(&f, None, [1, 1, 8], 4.5, Connectivity::TwentySix).unwrap();
        assert_eq!(m.iter().filter(|&&b| b).count(), 1);
    }

    #[test]
    fn h_maxima_matches_reconstruction_on_random_images() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            let shape = [
                rng.random_range(1..5),
                rng.random_range(1..7),
                rng.random_range(1..7),
            ];
            let n: usize = shape.iter().product();
            // Quarter-integer values so that "a - b >= h" has no rounding ambiguity.
            let f: Vec<f32> = (0..n)
                .map(|_| rng.random_range(0..24) as f32 * 0.25)
                .collect();
            let got = h_maxima(&f, None, shape, 1.0, Connectivity::TwentySix).unwrap();
            assert_eq!(got, h_maxima_reference(&f, shape, 1.0), "{shape:?} {f:?}");
        }
    }

    #[test]
    fn peak_local_max_min_distance() {
        // Two cones of height 10 and 8 at x = 5 and x = 12 along a line.
        let f: Vec<f32> = (0..20)
            .map(|x: i32| {
                (10.0 - (x - 5).abs() as f32)
                    .max(8.0 - (x - 12).abs() as f32)
                    .max(0.0)
            })
            .collect();
        let opts = PeakOptions {
            min_distance: 3,
            threshold_abs: 0.0,
            exclude_border: false,
        };
        assert_eq!(
            peak_local_max(&f, None, [1, 1, 20], opts).unwrap(),
            vec![5, 12]
        );
        let opts = PeakOptions {
            min_distance: 8,
            ..opts
        };
        assert_eq!(peak_local_max(&f, None, [1, 1, 20], opts).unwrap(), vec![5]);
        // A flat plateau of 4 equal maxima: the first in raster order wins, the others are closer
        // than min_distance.
        let g = [0.0, 3.0, 3.0, 3.0, 3.0, 0.0f32];
        let opts = PeakOptions {
            min_distance: 2,
            threshold_abs: 0.0,
            exclude_border: false,
        };
        assert_eq!(
            peak_local_max(&g, None, [1, 1, 6], opts).unwrap(),
            vec![1, 3]
        );
    }
}
