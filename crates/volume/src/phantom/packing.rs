//! Placing grains in the box: random positions relaxed until bounding spheres barely overlap,
//! then every pair of grains that still intersects is separated by one shared plane through
//! their overlap, so touching grains meet along a true contact face (dense packing).

use crate::polytope::{dot, norm, scale, sub, Plane, Solid, V3};
use rand::Rng;

/// Relax sphere centres (x, y, z in metres) so that spheres of radius `r` overlap by less than
/// `tol` of the smaller radius. Centres stay inside [lo, hi].
pub fn relax_spheres<R: Rng>(
    rng: &mut R,
    r: &[f64],
    lo: V3,
    hi: V3,
    iters: usize,
    tol: f64,
) -> Vec<V3> {
    let n = r.len();
    let mut c: Vec<V3> = (0..n)
        .map(|_| [0, 1, 2].map(|k| lo[k] + (hi[k] - lo[k]) * rng.random::<f64>()))
        .collect();
    let cell = 2.0 * r.iter().cloned().fold(0.0, f64::max);
    for _ in 0..iters {
        let mut moved = vec![[0.0; 3]; n];
        let mut worst: f64 = 0.0;
        // Uniform grid for neighbour search; pairs visited in a fixed order (deterministic).
        let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / cell).ceil() as usize).max(1));
        let cell_of = |p: V3| {
            [0, 1, 2].map(|k| (((p[k] - lo[k]) / cell).floor().max(0.0) as usize).min(dims[k] - 1))
        };
        let mut grid: Vec<Vec<usize>> = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
        for (i, p) in c.iter().enumerate() {
            let q = cell_of(*p);
            grid[(q[0] * dims[1] + q[1]) * dims[2] + q[2]].push(i);
        }
        for i in 0..n {
            let q = cell_of(c[i]);
            for dx in -1i64..=1 {
                for dy in -1i64..=1 {
                    for dz in -1i64..=1 {
                        let g = [q[0] as i64 + dx, q[1] as i64 + dy, q[2] as i64 + dz];
                        if (0..3).any(|k| g[k] < 0 || g[k] >= dims[k] as i64) {
                            continue;
                        }
                        for &j in &grid
                            [((g[0] as usize) * dims[1] + g[1] as usize) * dims[2] + g[2] as usize]
                        {
                            if j <= i {
                                continue;
                            }
                            let d = sub(c[j], c[i]);
                            let dist = norm(d).max(1e-12);
                            let ov = r[i] + r[j] - dist;
                            if ov > 0.0 {
                                worst = worst.max(ov / r[i].min(r[j]));
                                let u = scale(d, 0.5 * ov / dist);
                                for k in 0..3 {
                                    moved[i][k] -= u[k];
                                    moved[j][k] += u[k];
                                }
                            }
                        }
                    }
                }
            }
        }
        for i in 0..n {
            for k in 0..3 {
                c[i][k] = (c[i][k] + moved[i][k]).clamp(lo[k], hi[k]);
            }
        }
        if worst < tol {
            break;
        }
    }
    c
}

fn bounding_radius(s: &Solid, centre: V3) -> f64 {
    s.vertices()
        .iter()
        .map(|v| norm(sub(*v, centre)))
        .fold(0.0, f64::max)
}

/// Make grains disjoint: for each intersecting pair (in index order), cut both by one plane
/// normal to the line of centres through the centroid of their overlap, keeping `gap` between
/// them. Returns the number of contacts created.
pub fn separate(grains: &mut [Solid], centres: &[V3], gap: f64) -> usize {
    let n = grains.len();
    let mut radius: Vec<f64> = (0..n)
        .map(|i| bounding_radius(&grains[i], centres[i]))
        .collect();
    let mut contacts = 0;
    for i in 0..n {
        for j in i + 1..n {
            if grains[i].is_empty() || grains[j].is_empty() {
                continue;
            }
            if norm(sub(centres[j], centres[i])) >= radius[i] + radius[j] {
                continue;
            }
            // Largest overlap among part pairs decides the contact plane.
            let mut best: Option<(f64, V3)> = None;
            for a in &grains[i].parts {
                for b in &grains[j].parts {
                    let m = a.intersect(b).moments();
                    if m.volume > 0.0 && best.is_none_or(|(v, _)| m.volume > v) {
                        best = Some((m.volume, m.centroid()));
                    }
                }
            }
            let Some((_, p)) = best else { continue };
            let dir = sub(centres[j], centres[i]);
            let l = norm(dir);
            if l == 0.0 {
                continue;
            }
            let nrm = scale(dir, 1.0 / l);
            let d = dot(nrm, p);
            let pi = Plane {
                n: nrm,
                d: d - 0.5 * gap,
            };
            let pj = Plane {
                n: scale(nrm, -1.0),
                d: -d - 0.5 * gap,
            };
            for part in grains[i].parts.iter_mut() {
                *part = part.clip(&pi);
            }
            for part in grains[j].parts.iter_mut() {
                *part = part.clip(&pj);
            }
            for g in [i, j] {
                grains[g].parts.retain(|p| !p.is_empty());
                // A cut can leave the two lobes of a grain apart: keep the larger piece.
                if grains[g].parts.len() == 2
                    && grains[g].parts[0]
                        .intersect(&grains[g].parts[1])
                        .moments()
                        .volume
                        <= 0.0
                {
                    let v0 = grains[g].parts[0].moments().volume;
                    let v1 = grains[g].parts[1].moments().volume;
                    let drop = if v0 >= v1 { 1 } else { 0 };
                    grains[g].parts.remove(drop);
                }
                radius[g] = bounding_radius(&grains[g], centres[g]);
            }
            contacts += 1;
        }
    }
    contacts
}
