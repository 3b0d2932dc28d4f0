//! Seeds for the Voronoi blocks: well-spaced points filling the grain.
//!
//! The paper grows balls inside the geometry until they fill it (Fang et al.'s refined BBM
//! modelling). We reach the same end, a dense, well-spaced, random set of N_c centres, with
//! stratified random samples of the solid and a few Lloyd (k-means) iterations: seeds start at
//! N_c random samples and move to the mean of the samples nearest to them. The result tends to a
//! centroidal Voronoi tessellation, whose cells are as round as ball packing gives, and it is
//! deterministic for a given RNG seed.

use crate::error::DemError;
use crate::geometry::inside::InsideTester;
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Stratified samples of the solid: one uniformly jittered point per lattice cell of side
/// `h`, kept when inside. Deterministic for `rng`.
pub fn interior_samples(
    tester: &InsideTester,
    lo: DVec3,
    hi: DVec3,
    h: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<DVec3> {
    let n = ((hi - lo) / h).ceil();
    let (nx, ny, nz) = (
        n.x.max(1.0) as usize,
        n.y.max(1.0) as usize,
        n.z.max(1.0) as usize,
    );
    let mut out = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            // One ray per (j, k) lattice row would share crossings, but jittered points do not
            // share rays; each point is tested on its own (cheap with the bin grid).
            for i in 0..nx {
                let p = lo
                    + DVec3::new(
                        (i as f64 + rng.random::<f64>()) * h,
                        (j as f64 + rng.random::<f64>()) * h,
                        (k as f64 + rng.random::<f64>()) * h,
                    );
                if tester.contains(p) {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// `n_seeds` well-spaced seeds inside the solid (see module docs). `samples_per_seed` sets the
/// sampling density (default 40), `lloyd_iterations` the number of k-means steps (default 8).
pub fn generate_seeds(
    tester: &InsideTester,
    lo: DVec3,
    hi: DVec3,
    volume_m3: f64,
    n_seeds: usize,
    lloyd_iterations: usize,
    seed: u64,
) -> Result<Vec<DVec3>, DemError> {
    if n_seeds < 2 {
        return Err(DemError::param("n_blocks", "need at least 2 seeds"));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let samples_per_seed = 40.0;
    let h = (volume_m3 / (samples_per_seed * n_seeds as f64)).cbrt();
    let samples = interior_samples(tester, lo, hi, h, &mut rng);
    if samples.len() < 4 * n_seeds {
        return Err(DemError::Geometry(format!(
            "only {} interior samples for {} seeds: mesh is too thin or not closed",
            samples.len(),
            n_seeds
        )));
    }
    // Initial seeds: distinct random samples (partial Fisher-Yates).
    let mut idx: Vec<usize> = (0..samples.len()).collect();
    for i in 0..n_seeds {
        let j = rng.random_range(i..idx.len());
        idx.swap(i, j);
    }
    let mut seeds: Vec<DVec3> = idx[..n_seeds].iter().map(|&i| samples[i]).collect();
    let grid = SeedGrid::new(lo, hi, h * samples_per_seed.cbrt());
    for _ in 0..lloyd_iterations {
        let g = grid.build(&seeds);
        let owner: Vec<usize> = samples.par_iter().map(|p| g.nearest(&seeds, *p)).collect();
        let mut sum = vec![DVec3::ZERO; n_seeds];
        let mut cnt = vec![0usize; n_seeds];
        for (p, &o) in samples.iter().zip(&owner) {
            sum[o] += *p;
            cnt[o] += 1;
        }
        for i in 0..n_seeds {
            if cnt[i] > 0 {
                seeds[i] = sum[i] / cnt[i] as f64;
            }
        }
    }
    Ok(seeds)
}

/// Uniform grid over seeds for nearest-seed queries.
struct SeedGrid {
    lo: DVec3,
    cell: f64,
    n: [usize; 3],
}

struct BuiltGrid<'a> {
    g: &'a SeedGrid,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl SeedGrid {
    fn new(lo: DVec3, hi: DVec3, cell: f64) -> Self {
        let n = ((hi - lo) / cell).ceil().max(DVec3::ONE);
        SeedGrid {
            lo,
            cell,
            n: [n.x as usize, n.y as usize, n.z as usize],
        }
    }
    fn key(&self, p: DVec3) -> [usize; 3] {
        let f = (p - self.lo) / self.cell;
        [
            (f.x.max(0.0) as usize).min(self.n[0] - 1),
            (f.y.max(0.0) as usize).min(self.n[1] - 1),
            (f.z.max(0.0) as usize).min(self.n[2] - 1),
        ]
    }
    fn build(&self, seeds: &[DVec3]) -> BuiltGrid<'_> {
        let nc = self.n[0] * self.n[1] * self.n[2];
        let mut count = vec![0u32; nc + 1];
        let keys: Vec<usize> = seeds
            .iter()
            .map(|p| {
                let k = self.key(*p);
                (k[2] * self.n[1] + k[1]) * self.n[0] + k[0]
            })
            .collect();
        for &k in &keys {
            count[k + 1] += 1;
        }
        for i in 0..nc {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; seeds.len()];
        for (i, &k) in keys.iter().enumerate() {
            items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        BuiltGrid {
            g: self,
            start: count,
            items,
        }
    }
}

impl BuiltGrid<'_> {
    /// Exact nearest seed: search growing shells of cells until the best distance is certain.
    fn nearest(&self, seeds: &[DVec3], p: DVec3) -> usize {
        let g = self.g;
        let k = g.key(p);
        let mut best = (f64::INFINITY, usize::MAX);
        let maxr = g.n[0].max(g.n[1]).max(g.n[2]);
        for r in 0..=maxr {
            for dz in -(r as i64)..=(r as i64) {
                for dy in -(r as i64)..=(r as i64) {
                    for dx in -(r as i64)..=(r as i64) {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r as i64 {
                            continue;
                        }
                        let (x, y, z) = (k[0] as i64 + dx, k[1] as i64 + dy, k[2] as i64 + dz);
                        if x < 0 || y < 0 || z < 0 {
                            continue;
                        }
                        let (x, y, z) = (x as usize, y as usize, z as usize);
                        if x >= g.n[0] || y >= g.n[1] || z >= g.n[2] {
                            continue;
                        }
                        let c = (z * g.n[1] + y) * g.n[0] + x;
                        for &i in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
                            let d = (seeds[i as usize] - p).length_squared();
                            if d < best.0 || (d == best.0 && (i as usize) < best.1) {
                                best = (d, i as usize);
                            }
                        }
                    }
                }
            }
            // Every point outside the searched shells is farther than r * cell.
            if best.1 != usize::MAX && best.0.sqrt() <= r as f64 * g.cell {
                break;
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose::tests::box_mesh;
    use glam::DMat3;

    #[test]
    fn seeds_fill_box_evenly_and_are_deterministic() {
        let m = box_mesh(DVec3::new(1.0, 0.5, 0.5), DMat3::IDENTITY, DVec3::ZERO);
        let t = InsideTester::new(&m);
        let lo = DVec3::new(-1.0, -0.5, -0.5);
        let s = generate_seeds(&t, lo, -lo, 2.0, 64, 8, 7).unwrap();
        let s2 = generate_seeds(&t, lo, -lo, 2.0, 64, 8, 7).unwrap();
        assert_eq!(s, s2);
        assert_eq!(s.len(), 64);
        // All inside, roughly equal split between the x halves, and nearest-neighbour distances
        // far from zero (well spaced: CVT spacing ~ (V/N)^(1/3) = 0.31).
        assert!(s
            .iter()
            .all(|p| p.abs().cmple(DVec3::new(1.0, 0.5, 0.5)).all()));
        let left = s.iter().filter(|p| p.x < 0.0).count();
        assert!((left as i64 - 32).abs() <= 4, "left {left}");
        let mut dmin = f64::INFINITY;
        for i in 0..s.len() {
            for j in 0..i {
                dmin = dmin.min((s[i] - s[j]).length());
            }
        }
        assert!(dmin > 0.12, "min spacing {dmin}");
        assert!(generate_seeds(&t, lo, -lo, 2.0, 1, 8, 7).is_err());
    }
}
