//! Test meshes shared by the crate's integration tests.

#![allow(dead_code)]

use grainbreak_morph::TriMesh;

/// The unit sphere: an octahedron subdivided `level` times, new vertices projected onto the
/// sphere. Vertex order depends only on `level`.
pub fn unit_sphere(level: usize) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut v: Vec<[f64; 3]> = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let mut t: Vec<[u32; 3]> = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    for _ in 0..level {
        let mut mid = std::collections::HashMap::new();
        let mut nt = Vec::with_capacity(4 * t.len());
        let mut m = |a: u32, b: u32, v: &mut Vec<[f64; 3]>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (v[a as usize], v[b as usize]);
                let s = [
                    (p[0] + q[0]) / 2.0,
                    (p[1] + q[1]) / 2.0,
                    (p[2] + q[2]) / 2.0,
                ];
                let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                v.push([s[0] / n, s[1] / n, s[2] / n]);
                v.len() as u32 - 1
            })
        };
        for tr in &t {
            let ab = m(tr[0], tr[1], &mut v);
            let bc = m(tr[1], tr[2], &mut v);
            let ca = m(tr[2], tr[0], &mut v);
            nt.extend_from_slice(&[
                [tr[0], ab, ca],
                [ab, tr[1], bc],
                [ca, bc, tr[2]],
                [ab, bc, ca],
            ]);
        }
        t = nt;
    }
    (v, t)
}

/// Ellipsoid mesh with semi-axes `r` ([`unit_sphere`] scaled).
pub fn ellipsoid(r: [f64; 3], level: usize) -> TriMesh {
    let (v, t) = unit_sphere(level);
    TriMesh::new(
        v.iter()
            .map(|p| [p[0] * r[0], p[1] * r[1], p[2] * r[2]])
            .collect(),
        t,
    )
}
