//! A packing of touching spheres rendered slab by slab: the phantom for volumes larger than
//! memory (bench/scale). Only the sphere list is held; any slab of grey values or truth labels
//! is computed from it, so a 512 x 2048 x 2048 volume is written with the memory of one slab.
//!
//! Packing: random sequential addition with centres at least `contact` x (r1 + r2) apart
//! (`contact` < 1 makes neighbours overlap, so grains touch through necks as in a dense sand),
//! radii uniform in the range, a uniform grid of cells of the largest diameter for the
//! neighbour search. Truth: a voxel inside several spheres belongs to the one of smallest power
//! |x - c|^2 - r^2 (the power diagram, whose cell walls are the planes through the necks).
//! Grey: pore and grain levels mixed by the partial-volume fraction of a one-voxel ramp across
//! each surface, plus Gaussian noise from a hash of the voxel index (the same value whatever
//! the slab, whatever the thread).

use crate::error::{Result, VolumeError};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// A sphere packing in voxel units.
#[derive(Clone, Debug)]
pub struct SpherePack {
    /// (z, y, x) voxels.
    pub shape: [usize; 3],
    /// Centres (z, y, x), voxels; sphere i has truth label i + 1.
    pub centres: Vec<[f64; 3]>,
    /// Radii, voxels.
    pub radii: Vec<f64>,
    /// Grey of pore and grain, and the noise sd (grey units).
    pub pore: f64,
    /// Grey of grain.
    pub grain: f64,
    /// Noise standard deviation, grey units.
    pub noise_sd: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Sphere indices sorted by their lowest z (for the slab search) and that lowest z.
    order: Vec<(f64, u32)>,
}

/// Parameters of [`pack`].
#[derive(Clone, Copy, Debug)]
pub struct SphereParams {
    /// (z, y, x) voxels.
    pub shape: [usize; 3],
    /// Radius range, voxels.
    pub r_min: f64,
    /// Largest radius, voxels.
    pub r_max: f64,
    /// Centre distance over the sum of radii at which spheres may sit (< 1: overlap).
    pub contact: f64,
    /// Union solid fraction aimed at (the packing stops there or when placements fail).
    pub solid_fraction: f64,
    /// Noise sd as a fraction of the grain-pore contrast.
    pub noise: f64,
    /// Seed of the placement and the noise.
    pub seed: u64,
}

/// Random sequential addition (module docs).
pub fn pack(p: &SphereParams) -> Result<SpherePack> {
    let bad = |m: String| Err(VolumeError::invalid("phantom", m));
    if p.shape.contains(&0) {
        return bad(format!(
            "sphere phantom shape {:?} has an empty axis",
            p.shape
        ));
    }
    if !(p.r_min.is_finite() && p.r_min >= 1.0 && p.r_max >= p.r_min && p.r_max.is_finite()) {
        return bad(format!(
            "sphere radii {}..{} voxels: need 1 <= min <= max",
            p.r_min, p.r_max
        ));
    }
    if 2.0 * p.r_max + 2.0 > p.shape.iter().copied().min().unwrap_or(0) as f64 {
        return bad(format!(
            "spheres of radius {} voxels do not fit the volume {:?}",
            p.r_max, p.shape
        ));
    }
    if !(p.contact > 0.5 && p.contact <= 1.0) {
        return bad(format!("contact ratio {} must be in (0.5, 1]", p.contact));
    }
    if !(p.solid_fraction > 0.0 && p.solid_fraction < 0.6) {
        return bad(format!(
            "solid fraction {} must be in (0, 0.6) for random sequential addition",
            p.solid_fraction
        ));
    }
    if !(p.noise.is_finite() && p.noise >= 0.0 && p.noise <= 1.0) {
        return bad(format!("noise {} must be in [0, 1]", p.noise));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(p.seed);
    let cell = 2.0 * p.r_max;
    let dims: [usize; 3] =
        std::array::from_fn(|k| ((p.shape[k] as f64 / cell).ceil() as usize).max(1));
    let n_cells = dims.iter().product::<usize>();
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); n_cells];
    let total = p.shape.iter().map(|&v| v as f64).product::<f64>();
    let mut centres: Vec<[f64; 3]> = Vec::new();
    let mut radii: Vec<f64> = Vec::new();
    let mut solid = 0.0;
    let mut fails = 0usize;
    // Overlaps are small (contact close to 1), so the sum of sphere volumes bounds the union's.
    while solid / total < p.solid_fraction && fails < 20_000 {
        let r = rng.random_range(p.r_min..=p.r_max);
        // Centres keep the sphere inside the volume (grains cut by the faces are not the test).
        let c: [f64; 3] =
            std::array::from_fn(|k| rng.random_range(r..=(p.shape[k] as f64 - 1.0 - r)));
        let ci: [usize; 3] = std::array::from_fn(|k| ((c[k] / cell) as usize).min(dims[k] - 1));
        let mut ok = true;
        'search: for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let q = [ci[0] as i64 + dz, ci[1] as i64 + dy, ci[2] as i64 + dx];
                    if (0..3).any(|k| q[k] < 0 || q[k] >= dims[k] as i64) {
                        continue;
                    }
                    let cell_ix =
                        (q[0] as usize * dims[1] + q[1] as usize) * dims[2] + q[2] as usize;
                    for &j in &grid[cell_ix] {
                        let o = centres[j as usize];
                        let d2: f64 = (0..3).map(|k| (o[k] - c[k]).powi(2)).sum();
                        let m = p.contact * (r + radii[j as usize]);
                        if d2 < m * m {
                            ok = false;
                            break 'search;
                        }
                    }
                }
            }
        }
        if !ok {
            fails += 1;
            continue;
        }
        fails = 0;
        if centres.len() as u64 >= u32::MAX as u64 - 1 {
            break;
        }
        grid[(ci[0] * dims[1] + ci[1]) * dims[2] + ci[2]].push(centres.len() as u32);
        centres.push(c);
        radii.push(r);
        solid += 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    }
    let mut order: Vec<(f64, u32)> = centres
        .iter()
        .zip(&radii)
        .enumerate()
        .map(|(i, (c, r))| (c[0] - r, i as u32))
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    Ok(SpherePack {
        shape: p.shape,
        centres,
        radii,
        pore: 10000.0,
        grain: 30000.0,
        noise_sd: p.noise * 20000.0,
        seed: p.seed,
        order,
    })
}

/// A standard normal value from a hash of (seed, index): SplitMix64 then Box-Muller.
fn hashed_normal(seed: u64, i: u64) -> f64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let a = mix(seed ^ i.wrapping_mul(0xD6E8_FEB8_6659_FD93));
    let b = mix(a);
    let u1 = ((a >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (b >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl SpherePack {
    /// Spheres that reach the slices `z0..z1`.
    fn in_slab(&self, z0: usize, z1: usize) -> Vec<u32> {
        let end = self.order.partition_point(|&(lo, _)| lo <= z1 as f64);
        self.order[..end]
            .iter()
            .filter(|&&(_, i)| {
                let (c, r) = (self.centres[i as usize], self.radii[i as usize]);
                c[0] + r + 1.0 >= z0 as f64
            })
            .map(|&(_, i)| i)
            .collect()
    }

    /// Fill slices `z0..` (as many as the buffers hold) with truth labels and/or grey values.
    pub fn render(&self, z0: usize, labels: Option<&mut [u32]>, grey: Option<&mut [u16]>) {
        let [nz, ny, nx] = self.shape;
        let plane = ny * nx;
        let n = labels
            .as_ref()
            .map(|l| l.len())
            .or(grey.as_ref().map(|g| g.len()))
            .unwrap_or(0);
        let slices = (n / plane).min(nz.saturating_sub(z0));
        let cand = self.in_slab(z0, z0 + slices);
        // Per slice: the winning sphere's power and label, and the partial-volume fraction.
        let render_slice = |z: usize, lab: Option<&mut [u32]>, gr: Option<&mut [u16]>| {
            let zf = z as f64;
            let mut power = vec![f64::INFINITY; plane];
            let mut best = vec![0u32; plane];
            let mut frac = vec![0f32; plane];
            for &i in &cand {
                let (c, r) = (self.centres[i as usize], self.radii[i as usize]);
                let dz = zf - c[0];
                let rr = r + 1.0;
                if dz.abs() > rr {
                    continue;
                }
                let rho = (rr * rr - dz * dz).sqrt();
                let (y0, y1) = (
                    (c[1] - rho).floor().max(0.0) as usize,
                    ((c[1] + rho).ceil() as usize).min(ny - 1),
                );
                for y in y0..=y1 {
                    let dy = y as f64 - c[1];
                    let s2 = rr * rr - dz * dz - dy * dy;
                    if s2 < 0.0 {
                        continue;
                    }
                    let s = s2.sqrt();
                    let (x0, x1) = (
                        (c[2] - s).floor().max(0.0) as usize,
                        ((c[2] + s).ceil() as usize).min(nx - 1),
                    );
                    for x in x0..=x1 {
                        let dx = x as f64 - c[2];
                        let d2 = dz * dz + dy * dy + dx * dx;
                        let k = y * nx + x;
                        // Partial volume: a one-voxel ramp across the surface.
                        let f = (r + 0.5 - d2.sqrt()).clamp(0.0, 1.0) as f32;
                        frac[k] = frac[k].max(f);
                        let pw = d2 - r * r;
                        if d2 <= r * r && pw < power[k] {
                            power[k] = pw;
                            best[k] = i + 1;
                        }
                    }
                }
            }
            if let Some(l) = lab {
                l.copy_from_slice(&best);
            }
            if let Some(g) = gr {
                for (k, v) in g.iter_mut().enumerate() {
                    let f = frac[k] as f64;
                    let idx = (z * plane + k) as u64;
                    let val = self.pore
                        + f * (self.grain - self.pore)
                        + self.noise_sd * hashed_normal(self.seed, idx);
                    *v = val.round().clamp(0.0, 65535.0) as u16;
                }
            }
        };
        match (labels, grey) {
            (Some(l), Some(g)) => l[..slices * plane]
                .par_chunks_mut(plane)
                .zip(g[..slices * plane].par_chunks_mut(plane))
                .enumerate()
                .for_each(|(s, (l, g))| render_slice(z0 + s, Some(l), Some(g))),
            (Some(l), None) => l[..slices * plane]
                .par_chunks_mut(plane)
                .enumerate()
                .for_each(|(s, l)| render_slice(z0 + s, Some(l), None)),
            (None, Some(g)) => g[..slices * plane]
                .par_chunks_mut(plane)
                .enumerate()
                .for_each(|(s, g)| render_slice(z0 + s, None, Some(g))),
            (None, None) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SpherePack {
        pack(&SphereParams {
            shape: [40, 60, 60],
            r_min: 5.0,
            r_max: 7.0,
            contact: 0.9,
            solid_fraction: 0.35,
            noise: 0.0,
            seed: 3,
        })
        .unwrap()
    }

    #[test]
    fn labels_are_the_spheres_and_slabs_agree_with_the_whole() {
        let p = small();
        assert!(p.centres.len() > 20);
        let n = 40 * 60 * 60;
        let mut whole = vec![0u32; n];
        p.render(0, Some(&mut whole), None);
        // Each sphere's centre voxel carries its label; its voxel count is near (4/3) pi r^3
        // (minus what neighbours with a smaller power take at the necks).
        for (i, (c, r)) in p.centres.iter().zip(&p.radii).enumerate() {
            let v = [
                c[0].round() as usize,
                c[1].round() as usize,
                c[2].round() as usize,
            ];
            assert_eq!(whole[(v[0] * 60 + v[1]) * 60 + v[2]], i as u32 + 1);
            let count = whole.iter().filter(|&&l| l == i as u32 + 1).count() as f64;
            let ball = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
            assert!(
                count <= ball * 1.1 && count >= ball * 0.6,
                "{count} vs {ball}"
            );
        }
        // Slabs of 7 slices give the same voxels.
        let mut pieces = vec![0u32; n];
        for z0 in (0..40).step_by(7) {
            let nz = 7.min(40 - z0);
            p.render(z0, Some(&mut pieces[z0 * 3600..(z0 + nz) * 3600]), None);
        }
        assert_eq!(whole, pieces);
        // Grey: grain voxels bright, pore dark (no noise).
        let mut grey = vec![0u16; n];
        p.render(0, None, Some(&mut grey));
        for (g, l) in grey.iter().zip(&whole) {
            if *l != 0 {
                assert!(*g >= 20000, "{g}");
            }
        }
        assert!(grey.iter().filter(|&&g| g == 10000).count() > n / 3);
    }

    #[test]
    fn absurd_parameters_are_refused() {
        let base = SphereParams {
            shape: [40, 60, 60],
            r_min: 5.0,
            r_max: 7.0,
            contact: 0.9,
            solid_fraction: 0.35,
            noise: 0.0,
            seed: 3,
        };
        for p in [
            SphereParams { r_min: 0.2, ..base },
            SphereParams {
                r_max: 40.0,
                ..base
            },
            SphereParams {
                contact: 1.5,
                ..base
            },
            SphereParams {
                solid_fraction: 0.9,
                ..base
            },
            SphereParams {
                noise: f64::NAN,
                ..base
            },
            SphereParams {
                shape: [0, 60, 60],
                ..base
            },
        ] {
            assert!(pack(&p).is_err());
        }
    }
}
