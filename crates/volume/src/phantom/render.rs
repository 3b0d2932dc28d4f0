//! Turning analytic grains into a CT-like image: partial-volume grey values by supersampling
//! boundary voxels, a Gaussian point-spread blur, ring artefacts and noise.

use crate::polytope::{Solid, V3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

/// The voxelised phantom before blur and noise.
pub struct Rendered {
    /// Solid fraction per voxel in [0, 1].
    pub fraction: Vec<f32>,
    /// Label of the grain containing each voxel centre (0 = pore).
    pub labels: Vec<u32>,
}

/// Axis-aligned bounds of a solid (x, y, z order), in metres.
pub fn bounds(s: &Solid) -> (V3, V3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in s.vertices() {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    (lo, hi)
}

/// Render grains (label i + 1 for `grains[i]`) into a `(z, y, x)` grid with spacing
/// `sp = [dz, dy, dx]` metres; voxel (k, j, i) has its centre at ((i+.5)dx, (j+.5)dy, (k+.5)dz).
/// Voxels cut by a surface are supersampled `ss`^3 times.
pub fn rasterize(grains: &[Solid], shape: [usize; 3], sp: [f64; 3], ss: usize) -> Rendered {
    let [nz, ny, nx] = shape;
    let boxes: Vec<([usize; 3], [usize; 3])> = grains
        .iter()
        .map(|g| {
            let (lo, hi) = bounds(g);
            // (x, y, z) bounds to index ranges (z, y, x), clamped to the grid.
            let r = |k: usize, n: usize| {
                let a = ((lo[k] / sp[2 - k]).floor().max(0.0) as usize).min(n);
                let b = ((hi[k] / sp[2 - k]).ceil().max(0.0) as usize).min(n);
                (a, b)
            };
            let (x0, x1) = r(0, nx);
            let (y0, y1) = r(1, ny);
            let (z0, z1) = r(2, nz);
            ([z0, y0, x0], [z1, y1, x1])
        })
        .collect();
    let half_diag = 0.5 * (sp[0] * sp[0] + sp[1] * sp[1] + sp[2] * sp[2]).sqrt();
    let mut fraction = vec![0f32; nz * ny * nx];
    let mut labels = vec![0u32; nz * ny * nx];
    let plane = ny * nx;
    fraction
        .par_chunks_mut(plane)
        .zip(labels.par_chunks_mut(plane))
        .enumerate()
        .for_each(|(z, (fr, lb))| {
            let pz = (z as f64 + 0.5) * sp[0];
            for (gi, (g, (b0, b1))) in grains.iter().zip(&boxes).enumerate() {
                if z < b0[0] || z >= b1[0] {
                    continue;
                }
                for y in b0[1]..b1[1] {
                    let py = (y as f64 + 0.5) * sp[1];
                    for x in b0[2]..b1[2] {
                        let px = (x as f64 + 0.5) * sp[2];
                        let p = [px, py, pz];
                        let s = g.sdf_bound(p);
                        if s > half_diag {
                            continue;
                        }
                        let i = y * nx + x;
                        if s <= 0.0 && lb[i] == 0 {
                            lb[i] = gi as u32 + 1;
                        }
                        let f = if s < -half_diag {
                            1.0
                        } else {
                            let mut hit = 0usize;
                            for a in 0..ss {
                                for b in 0..ss {
                                    for c in 0..ss {
                                        let q = [
                                            px + ((c as f64 + 0.5) / ss as f64 - 0.5) * sp[2],
                                            py + ((b as f64 + 0.5) / ss as f64 - 0.5) * sp[1],
                                            pz + ((a as f64 + 0.5) / ss as f64 - 0.5) * sp[0],
                                        ];
                                        if g.sdf_bound(q) <= 0.0 {
                                            hit += 1;
                                        }
                                    }
                                }
                            }
                            hit as f32 / (ss * ss * ss) as f32
                        };
                        fr[i] = (fr[i] + f).min(1.0);
                    }
                }
            }
        });
    Rendered { fraction, labels }
}

/// Separable Gaussian blur (sigma in voxels per axis z, y, x), mirrored borders.
pub fn gaussian_blur(data: &mut [f32], shape: [usize; 3], sigma_vox: [f64; 3]) {
    let [nz, ny, nx] = shape;
    for axis in 0..3 {
        let s = sigma_vox[axis];
        if s <= 0.0 {
            continue;
        }
        let r = (3.0 * s).ceil() as isize;
        let mut k: Vec<f32> = (-r..=r)
            .map(|i| (-(i * i) as f64 / (2.0 * s * s)).exp() as f32)
            .collect();
        let sum: f32 = k.iter().sum();
        k.iter_mut().for_each(|v| *v /= sum);
        let n = shape[axis] as isize;
        let mirror = |i: isize| -> usize {
            let mut i = i;
            if n == 1 {
                return 0;
            }
            loop {
                if i < 0 {
                    i = -i - 1;
                } else if i >= n {
                    i = 2 * n - i - 1;
                } else {
                    return i as usize;
                }
            }
        };
        match axis {
            2 => data.par_chunks_mut(nx).for_each(|row| {
                let src = row.to_vec();
                for (x, out) in row.iter_mut().enumerate() {
                    *out = k
                        .iter()
                        .enumerate()
                        .map(|(j, w)| w * src[mirror(x as isize + j as isize - r)])
                        .sum();
                }
            }),
            1 => data.par_chunks_mut(ny * nx).for_each(|pl| {
                let src = pl.to_vec();
                for y in 0..ny {
                    for x in 0..nx {
                        pl[y * nx + x] = k
                            .iter()
                            .enumerate()
                            .map(|(j, w)| w * src[mirror(y as isize + j as isize - r) * nx + x])
                            .sum();
                    }
                }
            }),
            _ => {
                let src = data.to_vec();
                data.par_chunks_mut(ny * nx)
                    .enumerate()
                    .for_each(|(z, pl)| {
                        for (i, out) in pl.iter_mut().enumerate() {
                            *out = k
                                .iter()
                                .enumerate()
                                .map(|(j, w)| {
                                    w * src[mirror(z as isize + j as isize - r) * ny * nx + i]
                                })
                                .sum();
                        }
                    });
            }
        }
        let _ = nz;
    }
}

/// Ring artefacts (concentric about the z axis through the image centre, identical in every
/// slice as from a miscalibrated detector column) plus Gaussian noise. `rings` and `noise_sd`
/// are in the same units as `data`. Each slice has its own seeded generator: the result does
/// not depend on the thread count.
pub fn add_rings_and_noise(
    data: &mut [f32],
    shape: [usize; 3],
    rings: f64,
    noise_sd: f64,
    seed: u64,
) {
    let [_, ny, nx] = shape;
    let rmax = ((ny * ny + nx * nx) as f64).sqrt() as usize + 2;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5249_4e47);
    let ring_offset: Vec<f32> = if rings > 0.0 {
        let nd = Normal::new(0.0, 1.0).unwrap();
        // A ring every few radii, each a one-voxel-wide band.
        (0..rmax)
            .map(|_| {
                if rand::Rng::random::<f64>(&mut rng) < 0.15 {
                    (rings * nd.sample(&mut rng)) as f32
                } else {
                    0.0
                }
            })
            .collect()
    } else {
        vec![0.0; rmax]
    };
    let (cy, cx) = (ny as f64 / 2.0, nx as f64 / 2.0);
    data.par_chunks_mut(ny * nx)
        .enumerate()
        .for_each(|(z, pl)| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add(z as u64),
            );
            let nd = Normal::new(0.0, noise_sd.max(0.0)).unwrap();
            for y in 0..ny {
                for x in 0..nx {
                    let r = (((y as f64 + 0.5 - cy).powi(2) + (x as f64 + 0.5 - cx).powi(2)).sqrt())
                        as usize;
                    let mut v = pl[y * nx + x] + ring_offset[r];
                    if noise_sd > 0.0 {
                        v += nd.sample(&mut rng) as f32;
                    }
                    pl[y * nx + x] = v;
                }
            }
        });
}
