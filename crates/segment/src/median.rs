//! 3D median filter with a cubic window, scipy "reflect" boundary.
//!
//! For the usual 3^3 window the 27 neighbours of a run of 32 consecutive voxels along x are
//! processed together by a fixed compare-exchange network (forgetful selection, Paeth 1990 /
//! Devillard 1998): start with 15 values, repeatedly drop the minimum and the maximum and take
//! in the next value; the survivor is the median. All lanes execute the same min/max sequence,
//! so the compiler vectorises it, which is several times faster than selecting per voxel.
//! Larger windows select per voxel (`select_nth_unstable`), parallel over z-planes.

use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, Grey};
use crate::grid::{check_shape, reflect, Shape};
use rayon::prelude::*;
use std::sync::OnceLock;

const LANES: usize = 32;

/// Comparator list of the forgetful-selection median of 27.
fn network27() -> &'static [(u8, u8)] {
    static NET: OnceLock<Vec<(u8, u8)>> = OnceLock::new();
    NET.get_or_init(|| {
        let mut net = Vec::new();
        let mut set: Vec<u8> = (0..15).collect();
        let mut next = 15u8;
        loop {
            // Minimum to set[0].
            for i in 1..set.len() {
                net.push((set[0], set[i]));
            }
            // Maximum of the rest to the last slot.
            let last = set.len() - 1;
            for i in 1..last {
                net.push((set[i], set[last]));
            }
            set.remove(last);
            set.remove(0);
            if next < 27 {
                set.push(next);
                next += 1;
            } else {
                break;
            }
        }
        debug_assert_eq!(set.len(), 1);
        net.push((set[0], set[0])); // marker: the median lives in set[0]
        net
    })
}

/// Median of `data` over a cube of edge `size` (odd, >= 1) voxels; `size = 3` is the
/// scikit-image/spam default for CT denoising. Boundary: reflect, as
/// `scipy.ndimage.median_filter`, so results agree with it voxel for voxel. Output has the
/// input type (the median is one of the input values). NaN in f32 input is an error.
pub fn median_filter<T: Grey>(data: &[T], shape: Shape, size: usize) -> Result<Vec<T>> {
    check_shape(data.len(), shape)?;
    if size == 0 || size % 2 == 0 || size > 63 {
        return Err(SegmentError::InvalidParameter {
            name: "median size",
            reason: format!("{size} must be odd and in 1..=63"),
        });
    }
    check_finite(data)?;
    if size == 1 {
        return Ok(data.to_vec());
    }
    let [_, ny, nx] = shape;
    let mut out = vec![T::default(); data.len()];
    if size == 3 {
        out.par_chunks_mut(nx).enumerate().for_each_init(
            || vec![T::default(); 9 * (nx + 2)],
            |pad, (row, o)| median3_row(data, shape, row / ny, row % ny, pad, o),
        );
    } else {
        let r = (size / 2) as isize;
        out.par_chunks_mut(ny * nx).enumerate().for_each_init(
            || Vec::with_capacity(size * size * size),
            |buf: &mut Vec<T>, (z, plane)| {
                for y in 0..ny {
                    for x in 0..nx {
                        buf.clear();
                        for dz in -r..=r {
                            let zz = reflect(z as isize + dz, shape[0]);
                            for dy in -r..=r {
                                let yy = reflect(y as isize + dy, ny);
                                let base = (zz * ny + yy) * nx;
                                for dx in -r..=r {
                                    buf.push(data[base + reflect(x as isize + dx, nx)]);
                                }
                            }
                        }
                        let mid = buf.len() / 2;
                        let (_, m, _) =
                            buf.select_nth_unstable_by(mid, |a, b| a.partial_cmp(b).unwrap());
                        plane[y * nx + x] = *m;
                    }
                }
            },
        );
    }
    Ok(out)
}

fn median3_row<T: Grey>(
    data: &[T],
    shape: Shape,
    z: usize,
    y: usize,
    pad: &mut [T],
    out: &mut [T],
) {
    let [nz, ny, nx] = shape;
    let w = nx + 2;
    // Nine source rows (dz, dy), each padded by one reflected voxel on both ends.
    for dz in 0..3 {
        let zz = reflect(z as isize + dz as isize - 1, nz);
        for dy in 0..3 {
            let yy = reflect(y as isize + dy as isize - 1, ny);
            let src = &data[(zz * ny + yy) * nx..(zz * ny + yy + 1) * nx];
            let p = &mut pad[(dz * 3 + dy) * w..(dz * 3 + dy + 1) * w];
            p[1..=nx].copy_from_slice(src);
            p[0] = src[reflect(-1, nx)];
            p[nx + 1] = src[reflect(nx as isize, nx)];
        }
    }
    let net = network27();
    let mut v = [[T::default(); LANES]; 27];
    let mut x0 = 0;
    while x0 < nx {
        let l = LANES.min(nx - x0);
        for r in 0..9 {
            let p = &pad[r * w..(r + 1) * w];
            for dx in 0..3 {
                let k = r * 3 + dx;
                for lane in 0..l {
                    v[k][lane] = p[x0 + lane + dx];
                }
                for lane in l..LANES {
                    v[k][lane] = v[k][0];
                }
            }
        }
        let (&(med, _), body) = net.split_last().unwrap();
        for &(a, b) in body {
            let (a, b) = (a as usize, b as usize);
            for lane in 0..LANES {
                let (p, q) = (v[a][lane], v[b][lane]);
                v[a][lane] = T::min_g(p, q);
                v[b][lane] = T::max_g(p, q);
            }
        }
        out[x0..x0 + l].copy_from_slice(&v[med as usize][..l]);
        x0 += LANES;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn naive(data: &[u16], shape: Shape, size: usize) -> Vec<u16> {
        let r = (size / 2) as isize;
        let [nz, ny, nx] = shape;
        let mut out = vec![0; data.len()];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let mut b = vec![];
                    for dz in -r..=r {
                        for dy in -r..=r {
                            for dx in -r..=r {
                                let (zz, yy, xx) = (
                                    reflect(z as isize + dz, nz),
                                    reflect(y as isize + dy, ny),
                                    reflect(x as isize + dx, nx),
                                );
                                b.push(data[(zz * ny + yy) * nx + xx]);
                            }
                        }
                    }
                    b.sort();
                    out[(z * ny + y) * nx + x] = b[b.len() / 2];
                }
            }
        }
        out
    }

    #[test]
    fn network_and_selection_match_sorting() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for size in [3, 5] {
            for _ in 0..6 {
                let shape = [
                    rng.random_range(1..7),
                    rng.random_range(1..8),
                    rng.random_range(1..70),
                ];
                let n: usize = shape.iter().product();
                let d: Vec<u16> = (0..n).map(|_| rng.random_range(0..50)).collect();
                assert_eq!(
                    median_filter(&d, shape, size).unwrap(),
                    naive(&d, shape, size),
                    "size {size} shape {shape:?}"
                );
            }
        }
    }

    #[test]
    fn removes_salt_noise_and_keeps_f32() {
        let mut d = vec![1.0f32; 5 * 5 * 5];
        d[62] = 1000.0;
        let m = median_filter(&d, [5, 5, 5], 3).unwrap();
        assert!(m.iter().all(|&v| v == 1.0));
    }

    #[test]
    fn rejects_even_size_and_nan() {
        assert!(median_filter(&[1u8; 8], [2, 2, 2], 2).is_err());
        assert!(median_filter(&[f32::NAN; 8], [2, 2, 2], 3).is_err());
    }
}
