//! Linear and edge-preserving smoothing: separable Gaussian and bilateral filters.

use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, Grey};
use crate::grid::{check_shape, check_spacing, for_each_line, reflect, Shape};
use rayon::prelude::*;

/// Gaussian width, either in voxels per axis or in metres (converted per axis with the voxel
/// spacing, so a physically isotropic blur stays isotropic on anisotropic voxels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sigma {
    /// Standard deviation in voxels, one per axis (z, y, x).
    Voxels([f64; 3]),
    /// Standard deviation in metres, the same in every direction.
    Metres(f64),
}

/// 1D Gaussian kernel truncated at `truncate` sigmas (scipy default 4.0), normalised to 1.
fn kernel(sigma: f64, truncate: f64) -> Vec<f64> {
    let r = (truncate * sigma + 0.5) as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// Gaussian smoothing, one 1D convolution per axis (the Gaussian is separable), each in
/// parallel over lines; reflect boundary and 4-sigma truncation as `scipy.ndimage.gaussian_filter`.
/// Output f32. A sigma of 0 on an axis skips that axis.
pub fn gaussian_filter<T: Grey>(
    data: &[T],
    shape: Shape,
    spacing: [f64; 3],
    sigma: Sigma,
) -> Result<Vec<f32>> {
    check_shape(data.len(), shape)?;
    check_spacing(spacing)?;
    check_finite(data)?;
    let s = match sigma {
        Sigma::Voxels(s) => s,
        Sigma::Metres(m) => [m / spacing[0], m / spacing[1], m / spacing[2]],
    };
    if s.iter().any(|v| !v.is_finite() || *v < 0.0 || *v > 1e3) {
        return Err(SegmentError::InvalidParameter {
            name: "sigma",
            reason: format!("{s:?} voxels must be finite, >= 0 and <= 1000"),
        });
    }
    let mut out: Vec<f32> = data.par_iter().map(|v| v.to_f64() as f32).collect();
    for axis in [2usize, 1, 0] {
        if s[axis] == 0.0 || shape[axis] == 1 {
            continue;
        }
        let k = kernel(s[axis], 4.0);
        let r = (k.len() / 2) as isize;
        for_each_line(&mut out, shape, axis, |inp, o| {
            let n = inp.len();
            for i in 0..n {
                let mut acc = 0.0f64;
                for (j, w) in k.iter().enumerate() {
                    acc += w * inp[reflect(i as isize + j as isize - r, n)] as f64;
                }
                o[i] = acc as f32;
            }
        });
    }
    Ok(out)
}

/// Bilateral filter (Tomasi & Manduchi 1998): each voxel becomes the average of its
/// neighbours within a cube of radius `ceil(2 sigma_spatial)` voxels, weighted by
/// `exp(-d^2 / 2 sigma_spatial^2) * exp(-dI^2 / 2 sigma_range^2)`. Smooths the noise inside
/// grains and pores while keeping the grain/pore edge, which a Gaussian would blur; meant for
/// noisy scans where a 3^3 median is not enough. `sigma_spatial` is in voxels (physical
/// distances through `spacing`, relative to the finest axis), `sigma_range` in grey units.
/// Cost grows as (4 sigma_spatial + 1)^3 per voxel.
pub fn bilateral_filter<T: Grey>(
    data: &[T],
    shape: Shape,
    spacing: [f64; 3],
    sigma_spatial: f64,
    sigma_range: f64,
) -> Result<Vec<f32>> {
    check_shape(data.len(), shape)?;
    check_spacing(spacing)?;
    check_finite(data)?;
    if !(sigma_spatial > 0.0
        && sigma_spatial <= 10.0
        && sigma_range > 0.0
        && sigma_range.is_finite())
    {
        return Err(SegmentError::InvalidParameter {
            name: "bilateral sigmas",
            reason: format!(
                "spatial {sigma_spatial} must be in (0, 10] voxels and range {sigma_range} > 0"
            ),
        });
    }
    let (rel, _) = crate::grid::relative_spacing(spacing);
    let [nz, ny, nx] = shape;
    let reach = (2.0 * sigma_spatial).ceil();
    let rz = (reach / rel[0]).ceil() as isize;
    let ry = (reach / rel[1]).ceil() as isize;
    let rx = (reach / rel[2]).ceil() as isize;
    let mut taps = Vec::new();
    for dz in -rz..=rz {
        for dy in -ry..=ry {
            for dx in -rx..=rx {
                let d2 = (dz as f64 * rel[0]).powi(2)
                    + (dy as f64 * rel[1]).powi(2)
                    + (dx as f64 * rel[2]).powi(2);
                if d2 <= reach * reach {
                    taps.push((
                        dz,
                        dy,
                        dx,
                        (-0.5 * d2 / (sigma_spatial * sigma_spatial)).exp(),
                    ));
                }
            }
        }
    }
    let inv2r = -0.5 / (sigma_range * sigma_range);
    let mut out = vec![0f32; data.len()];
    out.par_chunks_mut(ny * nx)
        .enumerate()
        .for_each(|(z, plane)| {
            for y in 0..ny {
                for x in 0..nx {
                    let c = data[(z * ny + y) * nx + x].to_f64();
                    let (mut num, mut den) = (0.0, 0.0);
                    for &(dz, dy, dx, ws) in &taps {
                        let zz = reflect(z as isize + dz, nz);
                        let yy = reflect(y as isize + dy, ny);
                        let xx = reflect(x as isize + dx, nx);
                        let v = data[(zz * ny + yy) * nx + xx].to_f64();
                        let w = ws * ((v - c) * (v - c) * inv2r).exp();
                        num += w * v;
                        den += w;
                    }
                    plane[y * nx + x] = (num / den) as f32;
                }
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_preserves_mean_and_matches_impulse_response() {
        let shape = [15, 15, 15];
        let mut d = vec![0f32; 15 * 15 * 15];
        d[7 * 225 + 7 * 15 + 7] = 1.0;
        let g = gaussian_filter(&d, shape, [1.0; 3], Sigma::Voxels([1.0, 1.5, 2.0])).unwrap();
        let sum: f64 = g.iter().map(|&v| v as f64).sum();
        assert!((sum - 1.0).abs() < 1e-5);
        // Separable: value at (7, 7, 7 + 2) / value at centre = exp(-(2^2) / (2 * 2^2)).
        let c = g[7 * 225 + 7 * 15 + 7] as f64;
        let e = g[7 * 225 + 7 * 15 + 9] as f64;
        assert!((e / c - (-0.5f64).exp()).abs() < 1e-3, "{}", e / c);
        // Variance along x equals sigma_x^2 = 4.
        let var: f64 = (0..15)
            .map(|x| g[7 * 225 + 7 * 15 + x] as f64 * ((x as f64 - 7.0).powi(2)))
            .sum::<f64>()
            / (0..15).map(|x| g[7 * 225 + 7 * 15 + x] as f64).sum::<f64>();
        assert!((var - 4.0).abs() < 0.1, "{var}");
    }

    #[test]
    fn gaussian_in_metres_honours_anisotropy() {
        // Big enough that the reflected kernel tails do not reach the centre.
        let shape = [9, 17, 17];
        let idx = |z: usize, y: usize, x: usize| (z * 17 + y) * 17 + x;
        let mut d = vec![0f32; 9 * 17 * 17];
        d[idx(4, 8, 8)] = 1.0;
        // z voxels twice as long: sigma 2e-6 m is 1 voxel in z and 2 voxels in y and x.
        let g = gaussian_filter(&d, shape, [2e-6, 1e-6, 1e-6], Sigma::Metres(2e-6)).unwrap();
        let c = g[idx(4, 8, 8)];
        let rz = g[idx(5, 8, 8)] / c; // 1 z voxel = 2e-6 m
        let rx = g[idx(4, 8, 10)] / c; // 2 x voxels = 2e-6 m, same physical offset
        assert!((rz - rx).abs() < 1e-4, "{rz} vs {rx}");
        assert!((rz - (-0.5f32).exp()).abs() < 1e-4);
    }

    #[test]
    fn bilateral_keeps_edge_and_smooths_flat_noise() {
        let shape = [1, 20, 20];
        let d: Vec<f32> = (0..400)
            .map(|i| {
                let x = i % 20;
                let base = if x < 10 { 0.0 } else { 100.0 };
                base + if (i * 7919) % 3 == 0 { 3.0 } else { -1.5 }
            })
            .collect();
        let b = bilateral_filter(&d, shape, [1.0; 3], 1.5, 10.0).unwrap();
        // The edge stays sharp: neighbours across it remain ~100 apart.
        assert!(b[10 * 20 + 10] - b[10 * 20 + 9] > 95.0);
        let var = |v: &[f32]| {
            let m = v.iter().sum::<f32>() / v.len() as f32;
            v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / v.len() as f32
        };
        let left_in: Vec<f32> = (0..20)
            .flat_map(|y| (2..8).map(move |x| y * 20 + x))
            .map(|i| d[i])
            .collect();
        let left_out: Vec<f32> = (0..20)
            .flat_map(|y| (2..8).map(move |x| y * 20 + x))
            .map(|i| b[i])
            .collect();
        assert!(var(&left_out) < 0.3 * var(&left_in));
    }
}
