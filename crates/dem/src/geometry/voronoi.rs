//! 3D Voronoi cells by clipping a box with bisector planes (f64).
//!
//! For each seed the box is clipped by the bisector planes of the other seeds in order of
//! increasing distance, stopping when the next seed is farther than twice the cell's current
//! radius (no farther bisector can cut the cell: the security-radius criterion of voro++).
//! Every face keeps the id of the neighbour that made it, which gives the bond topology.

use crate::geometry::polyhedron::{ConvexPolyhedron, FaceTag};
use glam::DVec3;
use rayon::prelude::*;

/// Voronoi cells of `seeds` inside the box `[lo, hi]`, one per seed, in seed order.
/// Cells are never empty for distinct seeds inside the box.
pub fn voronoi_cells(seeds: &[DVec3], lo: DVec3, hi: DVec3) -> Vec<ConvexPolyhedron> {
    let tol = 1e-12 * (hi - lo).max_element();
    (0..seeds.len())
        .into_par_iter()
        .map(|i| {
            let s = seeds[i];
            let mut order: Vec<(f64, usize)> = seeds
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(j, p)| ((*p - s).length_squared(), j))
                .collect();
            order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let mut cell = ConvexPolyhedron::from_box(lo, hi, FaceTag::Box);
            let mut radius = cell.radius_about(s);
            for &(d2, j) in &order {
                if d2.sqrt() > 2.0 * radius {
                    break;
                }
                let n = (seeds[j] - s).normalize();
                let d = n.dot(0.5 * (seeds[j] + s));
                let tag = FaceTag::Bisector {
                    lo: i.min(j) as u32,
                    hi: i.max(j) as u32,
                };
                match cell.clip(n, d, tag, tol) {
                    Some(c) => {
                        if c.faces.len() != cell.faces.len() || c.faces.iter().any(|f| f.tag == tag)
                        {
                            radius = c.radius_about(s);
                        }
                        cell = c;
                    }
                    None => break, // cannot happen for distinct seeds; keep the last cell
                }
            }
            cell
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn cells_tile_the_box_and_faces_pair_up() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let seeds: Vec<DVec3> = (0..60)
            .map(|_| DVec3::new(rng.random(), rng.random(), rng.random()))
            .collect();
        let cells = voronoi_cells(&seeds, DVec3::ZERO, DVec3::ONE);
        let vol: f64 = cells.iter().map(|c| c.mass_props().volume_m3).sum();
        assert!((vol - 1.0).abs() < 1e-10, "volume sum {vol}");
        // Every bisector face of i towards j has a twin of equal area on j.
        use crate::geometry::polyhedron::polygon_area_vector;
        let mut checked = 0;
        for (i, c) in cells.iter().enumerate() {
            for f in &c.faces {
                if let FaceTag::Bisector { lo, hi } = f.tag {
                    let j = if lo as usize == i { hi } else { lo } as usize;
                    let a = polygon_area_vector(&f.verts);
                    let twin = cells[j]
                        .faces
                        .iter()
                        .find(|g| g.tag == f.tag)
                        .expect("twin face");
                    let b = polygon_area_vector(&twin.verts);
                    assert!((a + b).length() < 1e-10 * (1.0 + a.length()));
                    checked += 1;
                }
            }
            // Each seed lies inside its own cell.
            let s = seeds[i];
            assert!(c.faces.iter().all(|f| f.normal.dot(s) <= f.offset + 1e-12));
        }
        assert!(checked > 300);
    }
}
