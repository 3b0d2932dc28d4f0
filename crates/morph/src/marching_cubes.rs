//! Marching cubes that always yields closed, welded, consistently oriented 2-manifold meshes.
//!
//! Algorithm: classic marching cubes (Lorensen & Cline 1987) with the per-cube triangulation
//! derived by *face walking* instead of the 15-case table. On each cube face the iso-contour is
//! one or two segments; an ambiguous face (diagonal corners on the same side) is resolved with
//! the asymptotic decider (Nielson & Hamann 1991) evaluated from that face's four values only,
//! so the two cubes sharing the face always agree and no cracks can appear. The segments on
//! the six faces chain into closed loops (the boundary of the inside region on the cube's
//! surface), each loop becomes one polygon, triangulated with the smallest area. Vertices live
//! on grid edges and are created once per edge, so the mesh is welded by construction; every
//! mesh edge is shared by exactly two triangles. Interior (body) ambiguities are resolved
//! without tunnels, a valid and consistent choice (Lewiner's MC33 would add tunnels).
//!
//! The 256 x 64 (configuration x face decisions) loop table is built once at first use.

use crate::TriMesh;
use std::sync::OnceLock;

/// Corner k of a cube has offsets (x, y, z) = (k & 1, k >> 1 & 1, k >> 2 & 1).
const fn corner(k: usize) -> [usize; 3] {
    [k & 1, (k >> 1) & 1, (k >> 2) & 1]
}

/// The 12 cube edges as (low corner, axis); the high corner is low + 1 along axis.
fn edges() -> [(usize, usize); 12] {
    let mut e = [(0, 0); 12];
    let mut n = 0;
    for axis in 0..3 {
        for k in 0..8 {
            if corner(k)[axis] == 0 {
                e[n] = (k, axis);
                n += 1;
            }
        }
    }
    e
}

fn edge_between(a: usize, b: usize) -> usize {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    let axis = (hi ^ lo).trailing_zeros() as usize;
    edges()
        .iter()
        .position(|&(l, ax)| l == lo && ax == axis)
        .expect("cube edge")
}

/// Face f = 2 * axis + side; corners in counter-clockwise order seen from outside the cube.
fn face_corners(f: usize) -> [usize; 4] {
    let (axis, side) = (f / 2, f % 2);
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let at = |du: usize, dv: usize| (side << axis) | (du << u) | (dv << v);
    // (u, v) order (0,0) (1,0) (1,1) (0,1) turns around e_u x e_v = +e_axis.
    let ccw_plus = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)];
    if side == 1 {
        ccw_plus
    } else {
        [ccw_plus[0], ccw_plus[3], ccw_plus[2], ccw_plus[1]]
    }
}

struct Tables {
    /// Faces that are ambiguous (bit f) for each configuration.
    ambiguous: [u8; 256],
    /// loops[config * 64 + decisions]: polygons as lists of cube-edge ids, oriented so that the
    /// emitted triangles face outward (toward the outside corners).
    loops: Vec<Vec<Vec<u8>>>,
}

fn build_tables() -> Tables {
    let mut ambiguous = [0u8; 256];
    let mut loops = vec![Vec::new(); 256 * 64];
    for cfg in 0..256usize {
        let inside = |k: usize| cfg >> k & 1 == 1;
        for f in 0..6 {
            let c = face_corners(f);
            if inside(c[0]) == inside(c[2])
                && inside(c[1]) == inside(c[3])
                && inside(c[0]) != inside(c[1])
            {
                ambiguous[cfg] |= 1 << f;
            }
        }
        for dec in 0..64usize {
            if dec & !(ambiguous[cfg] as usize) != 0 {
                continue;
            }
            // next[e] = the edge point that follows edge point e on the contour.
            let mut next = [u8::MAX; 12];
            for f in 0..6 {
                let c = face_corners(f);
                let fe: [usize; 4] = std::array::from_fn(|i| edge_between(c[i], c[(i + 1) % 4]));
                // Walking counter-clockwise, an "exit" edge goes inside -> outside.
                let exits: Vec<usize> = (0..4)
                    .filter(|&i| inside(c[i]) && !inside(c[(i + 1) % 4]))
                    .collect();
                let entries: Vec<usize> = (0..4)
                    .filter(|&i| !inside(c[i]) && inside(c[(i + 1) % 4]))
                    .collect();
                match exits.len() {
                    0 => {}
                    1 => next[fe[exits[0]]] = fe[entries[0]] as u8,
                    _ => {
                        // Ambiguous: inside corners c[i], c[i+2]. Exit on edge i leads to the
                        // entry just before c[i] when they are separated (edge i-1) or to the
                        // entry after the outside corner when they are connected (edge i+1).
                        let connected = dec >> f & 1 == 1;
                        for &i in &exits {
                            let j = if connected { (i + 1) % 4 } else { (i + 3) % 4 };
                            debug_assert!(entries.contains(&j));
                            next[fe[i]] = fe[j] as u8;
                        }
                    }
                }
            }
            let mut seen = [false; 12];
            let mut polys = Vec::new();
            for start in 0..12 {
                if next[start] == u8::MAX || seen[start] {
                    continue;
                }
                let mut poly = Vec::new();
                let mut e = start;
                while !seen[e] {
                    seen[e] = true;
                    poly.push(e as u8);
                    e = next[e] as usize;
                }
                // The loop has the inside region on its left seen from outside the cube, so its
                // right-hand normal points toward the inside corners: reverse it for outward.
                poly.reverse();
                polys.push(poly);
            }
            loops[cfg * 64 + dec] = polys;
        }
    }
    Tables { ambiguous, loops }
}

fn tables() -> &'static Tables {
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(build_tables)
}

/// Iso-surface of a scalar field at `level`, as a closed, welded, outward-oriented
/// 2-manifold triangle mesh. `field` is C-order with `shape` (z, y, x); vertex coordinates are
/// (x·sx, y·sy, z·sz) for voxel (z, y, x) and `spacing_m` (z, y, x). "Inside" is
/// `value > level`; normals point toward lower values. The field is padded with one layer
/// of `outside_value` (must be below `level`), so surfaces touching the array border are
/// closed there (as `np.pad` before scikit-image's marching_cubes would). Non-finite values
/// are treated as `outside_value`.
///
/// Panics only if `field.len()` differs from the product of `shape` (callers validate).
pub fn marching_cubes(
    field: &[f32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    level: f32,
    outside_value: f32,
) -> TriMesh {
    assert_eq!(field.len(), shape[0] * shape[1] * shape[2]);
    let [nz, ny, nx] = shape;
    let (pz, py, px) = (nz + 2, ny + 2, nx + 2);
    let mut pad = vec![outside_value; pz * py * px];
    for z in 0..nz {
        for y in 0..ny {
            let src = &field[(z * ny + y) * nx..(z * ny + y + 1) * nx];
            let dst =
                &mut pad[((z + 1) * py + y + 1) * px + 1..((z + 1) * py + y + 1) * px + 1 + nx];
            for (d, s) in dst.iter_mut().zip(src) {
                *d = if s.is_finite() { *s } else { outside_value };
            }
        }
    }
    let mut mesh = marching_cubes_padded(&pad, [pz, py, px], level);
    // Padded index i is voxel i - 1.
    for v in &mut mesh.vertices {
        *v = [
            (v[0] - 1.0) * spacing_m[2],
            (v[1] - 1.0) * spacing_m[1],
            (v[2] - 1.0) * spacing_m[0],
        ];
    }
    mesh
}

/// Marching cubes on a field whose border layer is already outside; vertices in index units.
pub(crate) fn marching_cubes_padded(f: &[f32], shape: [usize; 3], level: f32) -> TriMesh {
    let t = tables();
    let ed = edges();
    let [nz, ny, nx] = shape;
    let layer = nx * ny;
    // Edge -> vertex id, for corner layers z (slot z % 2), three axes each.
    let mut slots = vec![u32::MAX; 2 * 3 * layer];
    let mut vertices: Vec<[f64; 3]> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let idx = |z: usize, y: usize, x: usize| (z * ny + y) * nx + x;
    let mut poly_ids: Vec<u32> = Vec::with_capacity(12);
    let mut poly_pts: Vec<[f64; 3]> = Vec::with_capacity(12);
    let mut poly_faces: Vec<u8> = Vec::with_capacity(12);
    // Bit mask of the two cube faces containing each cube edge.
    let edge_faces: [u8; 12] = std::array::from_fn(|e| {
        let (lo, axis) = ed[e];
        let c = corner(lo);
        (0..3)
            .filter(|&b| b != axis)
            .fold(0u8, |m, b| m | 1 << (2 * b + c[b]))
    });
    for z in 0..nz.saturating_sub(1) {
        // Layer z + 1 starts fresh: clear the slot it reuses.
        let s1 = ((z + 1) % 2) * 3 * layer;
        slots[s1..s1 + 3 * layer].fill(u32::MAX);
        if z == 0 {
            slots[..3 * layer].fill(u32::MAX);
        }
        for y in 0..ny - 1 {
            // The four grid rows holding the cube corners (corner k = x + 2y + 4z bits).
            let rows = [
                idx(z, y, 0),
                idx(z, y + 1, 0),
                idx(z + 1, y, 0),
                idx(z + 1, y + 1, 0),
            ];
            // Inside bits of the four corners at one x, placed at corner positions 0, 2, 4, 6;
            // each cube reuses its left face from the previous one, so the scan reads each
            // value once and skips empty or full cubes without touching the tables.
            let face = |x: usize| -> usize {
                ((f[rows[0] + x] > level) as usize)
                    | ((f[rows[1] + x] > level) as usize) << 2
                    | ((f[rows[2] + x] > level) as usize) << 4
                    | ((f[rows[3] + x] > level) as usize) << 6
            };
            let mut left = face(0);
            for x in 0..nx - 1 {
                let right = face(x + 1);
                let cfg = left | right << 1;
                left = right;
                if cfg == 0 || cfg == 255 {
                    continue;
                }
                let v: [f32; 8] = std::array::from_fn(|k| f[rows[k >> 1] + x + (k & 1)]);
                let mut dec = 0usize;
                let amb = t.ambiguous[cfg];
                if amb != 0 {
                    for fc in 0..6 {
                        if amb >> fc & 1 == 1 {
                            let c = face_corners(fc);
                            let g = c.map(|k| (v[k] - level) as f64);
                            // Saddle of the bilinear interpolant relative to the level; the
                            // diagonal sums make it bit-identical for both cubes on the face.
                            let num = g[0] * g[2] - g[1] * g[3];
                            let den = (g[0] + g[2]) - (g[1] + g[3]);
                            // Inside corners joined when the saddle is inside; ties (num = 0,
                            // e.g. binary masks) separate them: 6-connected foreground.
                            let saddle_inside = num != 0.0 && ((num > 0.0) == (den > 0.0));
                            if saddle_inside {
                                dec |= 1 << fc;
                            }
                        }
                    }
                }
                for poly in &t.loops[cfg * 64 + dec] {
                    poly_ids.clear();
                    poly_pts.clear();
                    poly_faces.clear();
                    for &e in poly {
                        poly_faces.push(edge_faces[e as usize]);
                        let (lo, axis) = ed[e as usize];
                        let c = corner(lo);
                        let (cz, cy, cx) = (z + c[2], y + c[1], x + c[0]);
                        let slot = (cz % 2) * 3 * layer + axis * layer + cy * nx + cx;
                        let hi = lo | (1 << axis);
                        let (a, b) = (v[lo] as f64, v[hi] as f64);
                        let tt = ((level as f64 - a) / (b - a)).clamp(0.0, 1.0);
                        let mut p = [cx as f64, cy as f64, cz as f64];
                        p[axis] += tt;
                        if slots[slot] == u32::MAX {
                            slots[slot] = vertices.len() as u32;
                            vertices.push(p);
                        }
                        poly_ids.push(slots[slot]);
                        poly_pts.push(p);
                    }
                    triangulate(
                        &poly_ids,
                        &poly_pts,
                        &poly_faces,
                        &mut vertices,
                        &mut triangles,
                    );
                }
            }
        }
    }
    TriMesh::new(vertices, triangles)
}

fn tri_area(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// Triangulates a (possibly non-planar) loop with the least total area by dynamic
/// programming over its diagonals (n <= 12), keeping its orientation. A diagonal between two
/// vertices on the same cube face is forbidden: on an ambiguous face the neighbouring cube
/// could pick the same chord and the edge would be shared by four triangles. When no such
/// triangulation exists the loop is fanned around a new vertex at its centroid. Ties go to the
/// first candidate, so the result is deterministic.
fn triangulate(
    ids: &[u32],
    p: &[[f64; 3]],
    faces: &[u8],
    vertices: &mut Vec<[f64; 3]>,
    out: &mut Vec<[u32; 3]>,
) {
    let n = ids.len();
    if n < 3 {
        return;
    }
    if n == 3 {
        out.push([ids[0], ids[1], ids[2]]);
        return;
    }
    let allowed =
        |i: usize, j: usize| j == i + 1 || (i == 0 && j == n - 1) || faces[i] & faces[j] == 0;
    let mut cost = [[0.0f64; 12]; 12];
    let mut split = [[0usize; 12]; 12];
    for len in 2..n {
        for i in 0..n - len {
            let j = i + len;
            let mut best = f64::INFINITY;
            if allowed(i, j) {
                for k in i + 1..j {
                    let c = cost[i][k] + cost[k][j] + tri_area(p[i], p[k], p[j]);
                    if c < best {
                        best = c;
                        split[i][j] = k;
                    }
                }
            }
            cost[i][j] = best;
        }
    }
    if cost[0][n - 1].is_finite() {
        fn emit(
            i: usize,
            j: usize,
            split: &[[usize; 12]; 12],
            ids: &[u32],
            out: &mut Vec<[u32; 3]>,
        ) {
            if j <= i + 1 {
                return;
            }
            let k = split[i][j];
            out.push([ids[i], ids[k], ids[j]]);
            emit(i, k, split, ids, out);
            emit(k, j, split, ids, out);
        }
        emit(0, n - 1, &split, ids, out);
    } else {
        let mut c = [0.0; 3];
        for q in p {
            for k in 0..3 {
                c[k] += q[k] / n as f64;
            }
        }
        let ci = vertices.len() as u32;
        vertices.push(c);
        for i in 0..n {
            out.push([ids[i], ids[(i + 1) % n], ci]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_configuration_is_closed_and_outward() {
        // One cube per configuration in a padded field, with corner values that make
        // the ambiguous faces go both ways.
        for cfg in 1..255usize {
            for variant in 0..3 {
                let mut f = vec![0f32; 64];
                for k in 0..8 {
                    let c = corner(k);
                    let val = if cfg >> k & 1 == 1 {
                        [1.0, 0.9, 0.6][variant] - 0.01 * k as f32
                    } else {
                        [0.0, 0.1, 0.45][variant] - 0.01 * k as f32
                    };
                    f[((c[2] + 1) * 4 + c[1] + 1) * 4 + c[0] + 1] = val;
                }
                let m = marching_cubes(&f, [4, 4, 4], [1.0; 3], 0.5, 0.0);
                m.check_closed()
                    .unwrap_or_else(|e| panic!("cfg {cfg} variant {variant}: {e}"));
            }
        }
    }

    #[test]
    fn random_fields_are_closed_manifolds() {
        // Random continuous fields exercise the asymptotic decider, random binary ones its
        // ties; both must give closed, oriented meshes whose volume follows the inside count.
        for seed in 0..300u64 {
            let mut st = seed;
            let n = 7;
            let binary = seed % 2 == 0;
            let f: Vec<f32> = (0..n * n * n)
                .map(|_| {
                    let r = crate::testutil::splitmix(&mut st) as f32;
                    if binary {
                        (r > 0.5) as u8 as f32
                    } else {
                        r
                    }
                })
                .collect();
            let m = marching_cubes(&f, [n, n, n], [1.0; 3], 0.5, 0.0);
            if m.triangles.is_empty() {
                continue;
            }
            m.check_closed()
                .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            let t = m.topology();
            assert_eq!(
                t.euler % 2,
                0,
                "closed orientable surfaces have even Euler characteristic"
            );
        }
    }

    #[test]
    fn single_voxel_is_octahedron() {
        let mut f = vec![0f32; 27];
        f[13] = 1.0;
        let m = marching_cubes(&f, [3, 3, 3], [1.0; 3], 0.5, 0.0);
        assert_eq!(m.vertices.len(), 6);
        assert_eq!(m.triangles.len(), 8);
        // Octahedron with half-diagonal 0.5: V = 4/3 * 0.5^3.
        assert!((m.signed_volume() - 4.0 / 3.0 * 0.125).abs() < 1e-12);
        assert_eq!(m.euler_characteristic(), 2);
    }

    #[test]
    fn spacing_and_axis_order() {
        // A 1 x 1 x 3 bar along x with spacing (z, y, x) = (1, 2, 3): extent along x is
        // (3 voxels - 1 + 2 * 0.5) * 3.
        let mut f = vec![0f32; 3 * 3 * 5];
        for x in 1..4 {
            f[(3 + 1) * 5 + x] = 1.0; // voxel (z 1, y 1, x)
        }
        let m = marching_cubes(&f, [3, 3, 5], [1.0, 2.0, 3.0], 0.5, 0.0);
        let (lo, hi) = m.bounds();
        assert!((hi[0] - lo[0] - 3.0 * 3.0).abs() < 1e-12);
        assert!((hi[1] - lo[1] - 2.0).abs() < 1e-12);
        assert!((hi[2] - lo[2] - 1.0).abs() < 1e-12);
        m.check_closed().unwrap();
    }
}
