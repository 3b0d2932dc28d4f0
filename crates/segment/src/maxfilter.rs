//! Separable grey-level maximum filter (cubic window), used by `peak_local_max`.
//!
//! Algorithm: van Herk (1992) / Gil & Werman (1993): per 1D line, block-wise prefix and suffix
//! maxima give every window maximum with 3 comparisons per sample whatever the window size.
//! Boundary "nearest" (edge values repeat), as `scipy.ndimage.maximum_filter(mode='nearest')`
//! in scikit-image's `peak_local_max`.

use crate::error::Result;
use crate::grid::{check_shape, for_each_line, Shape};

/// Maximum over a cube of edge `2 * radius + 1` voxels around every voxel.
pub fn maximum_filter(data: &[f32], shape: Shape, radius: usize) -> Result<Vec<f32>> {
    check_shape(data.len(), shape)?;
    let mut out = data.to_vec();
    if radius == 0 {
        return Ok(out);
    }
    for axis in [2usize, 1, 0] {
        if shape[axis] == 1 {
            continue;
        }
        for_each_line(&mut out, shape, axis, |inp, o| max_line(inp, radius, o));
    }
    Ok(out)
}

fn max_line(inp: &[f32], r: usize, out: &mut [f32]) {
    let n = inp.len();
    let w = 2 * r + 1;
    // Padded line: r copies of the edge values on both ends ("nearest").
    let m = n + 2 * r;
    let at = |i: usize| inp[i.saturating_sub(r).min(n - 1)];
    let mut g = vec![f32::NEG_INFINITY; m];
    let mut h = vec![f32::NEG_INFINITY; m];
    for i in 0..m {
        g[i] = if i % w == 0 {
            at(i)
        } else {
            g[i - 1].max(at(i))
        };
    }
    for i in (0..m).rev() {
        h[i] = if i % w == w - 1 || i == m - 1 {
            at(i)
        } else {
            h[i + 1].max(at(i))
        };
    }
    for (p, o) in out.iter_mut().enumerate() {
        // window [p, p + w - 1] in padded coordinates
        *o = h[p].max(g[p + w - 1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_naive_window_maximum() {
        let shape = [4, 5, 13];
        let n = 4 * 5 * 13;
        let d: Vec<f32> = (0..n).map(|i| ((i * 37 + 11) % 23) as f32).collect();
        for r in [1usize, 2, 4, 7] {
            let got = maximum_filter(&d, shape, r).unwrap();
            for z in 0..4usize {
                for y in 0..5usize {
                    for x in 0..13usize {
                        let mut m = f32::NEG_INFINITY;
                        for zz in z.saturating_sub(r)..(z + r + 1).min(4) {
                            for yy in y.saturating_sub(r)..(y + r + 1).min(5) {
                                for xx in x.saturating_sub(r)..(x + r + 1).min(13) {
                                    m = m.max(d[(zz * 5 + yy) * 13 + xx]);
                                }
                            }
                        }
                        assert_eq!(got[(z * 5 + y) * 13 + x], m, "r {r} at {z},{y},{x}");
                    }
                }
            }
        }
    }
}
