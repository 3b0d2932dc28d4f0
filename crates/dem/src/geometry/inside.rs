//! Point-in-solid queries against a closed triangle mesh by ray parity along +x.
//!
//! Triangles are binned on a (y, z) grid so a query touches only the triangles its ray can hit.
//! Rays are shifted by a fixed irrational fraction of a bin so that they do not pass exactly
//! through mesh vertices or edges of axis-aligned meshes (the usual parity failure); the shift
//! is far below any length that matters for classifying block centroids and seed samples.

use glam::DVec3;
use grainbreak_morph::TriMesh;

/// Ray-parity inside test with a (y, z) bin grid over the triangles.
pub struct InsideTester {
    tris: Vec<[DVec3; 3]>,
    lo: [f64; 2],
    cell: [f64; 2],
    n: [usize; 2],
    bins: Vec<Vec<u32>>,
    jitter: [f64; 2],
}

impl InsideTester {
    /// Build the bins (about 4 triangles per bin on average).
    pub fn new(mesh: &TriMesh) -> Self {
        let tris: Vec<[DVec3; 3]> = mesh
            .triangles
            .iter()
            .map(|t| {
                [
                    DVec3::from(mesh.vertices[t[0] as usize]),
                    DVec3::from(mesh.vertices[t[1] as usize]),
                    DVec3::from(mesh.vertices[t[2] as usize]),
                ]
            })
            .collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for t in &tris {
            for p in t {
                lo[0] = lo[0].min(p.y);
                lo[1] = lo[1].min(p.z);
                hi[0] = hi[0].max(p.y);
                hi[1] = hi[1].max(p.z);
            }
        }
        let side = ((tris.len() as f64 / 4.0).sqrt().ceil() as usize).clamp(1, 512);
        let n = [side, side];
        let cell = [
            ((hi[0] - lo[0]) / side as f64).max(1e-300),
            ((hi[1] - lo[1]) / side as f64).max(1e-300),
        ];
        let mut bins = vec![Vec::new(); side * side];
        for (k, t) in tris.iter().enumerate() {
            let (mut a, mut b) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for p in t {
                a[0] = a[0].min(p.y);
                a[1] = a[1].min(p.z);
                b[0] = b[0].max(p.y);
                b[1] = b[1].max(p.z);
            }
            let i0 = (((a[0] - lo[0]) / cell[0]).floor().max(0.0) as usize).min(side - 1);
            let i1 = (((b[0] - lo[0]) / cell[0]).floor().max(0.0) as usize).min(side - 1);
            let j0 = (((a[1] - lo[1]) / cell[1]).floor().max(0.0) as usize).min(side - 1);
            let j1 = (((b[1] - lo[1]) / cell[1]).floor().max(0.0) as usize).min(side - 1);
            for i in i0..=i1 {
                for j in j0..=j1 {
                    bins[i * side + j].push(k as u32);
                }
            }
        }
        let jitter = [cell[0] * 1.234_567e-7, cell[1] * 7.654_321e-8];
        InsideTester {
            tris,
            lo,
            cell,
            n,
            bins,
            jitter,
        }
    }

    /// Sorted x coordinates where the ray `{(x, y, z): x in R}` crosses the surface.
    pub fn crossings(&self, y: f64, z: f64) -> Vec<f64> {
        let y = y + self.jitter[0];
        let z = z + self.jitter[1];
        let fi = (y - self.lo[0]) / self.cell[0];
        let fj = (z - self.lo[1]) / self.cell[1];
        let mut xs = Vec::new();
        if !(fi >= 0.0 && fj >= 0.0) || fi >= self.n[0] as f64 || fj >= self.n[1] as f64 {
            return xs;
        }
        let (i, j) = (fi as usize, fj as usize);
        for &k in &self.bins[i * self.n[1] + j] {
            let [a, b, c] = self.tris[k as usize];
            // Barycentric test in the (y, z) projection.
            let d = (b.y - a.y) * (c.z - a.z) - (c.y - a.y) * (b.z - a.z);
            if d == 0.0 {
                continue;
            }
            let u = ((y - a.y) * (c.z - a.z) - (c.y - a.y) * (z - a.z)) / d;
            let v = ((b.y - a.y) * (z - a.z) - (y - a.y) * (b.z - a.z)) / d;
            if u < 0.0 || v < 0.0 || u + v > 1.0 {
                continue;
            }
            xs.push(a.x + u * (b.x - a.x) + v * (c.x - a.x));
        }
        xs.sort_by(f64::total_cmp);
        xs
    }

    /// True when `p` is inside the solid (odd number of crossings beyond `p.x`).
    pub fn contains(&self, p: DVec3) -> bool {
        let xs = self.crossings(p.y, p.z);
        xs.iter().filter(|&&x| x > p.x).count() % 2 == 1
    }

    /// The triangles as coordinate triples.
    pub fn triangles(&self) -> &[[DVec3; 3]] {
        &self.tris
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose::tests::box_mesh;
    use glam::DMat3;

    #[test]
    fn inside_box_and_rotated_box() {
        let m = box_mesh(DVec3::new(1.0, 2.0, 3.0), DMat3::IDENTITY, DVec3::ZERO);
        let t = InsideTester::new(&m);
        assert!(t.contains(DVec3::ZERO));
        assert!(t.contains(DVec3::new(0.99, 1.99, -2.99)));
        assert!(!t.contains(DVec3::new(1.01, 0.0, 0.0)));
        assert!(!t.contains(DVec3::new(0.0, 0.0, 3.5)));
        // A ray along an edge line of the mesh (y = 0 diagonal of the face triangulation).
        assert!(t.contains(DVec3::new(0.0, 0.0, 0.0)));
        let rot = DMat3::from_axis_angle(DVec3::new(1.0, 1.0, 0.0).normalize(), 0.6);
        let r = InsideTester::new(&box_mesh(DVec3::ONE, rot, DVec3::ZERO));
        // Monte-Carlo volume of the rotated cube against its exact value 8.
        let mut inside = 0usize;
        let n = 40;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let p = DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) / n as f64
                        * 4.0
                        - DVec3::splat(2.0);
                    inside += r.contains(p) as usize;
                }
            }
        }
        let vol = inside as f64 * (4.0 / n as f64).powi(3);
        assert!((vol - 8.0).abs() < 0.15, "vol {vol}");
    }
}
