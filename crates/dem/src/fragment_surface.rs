//! The surface of a fragment: the boundary of the union of its blocks, as a closed, oriented
//! triangle mesh.
//!
//! Invariants and why:
//! * The union is taken in the as-cut (reference) configuration, where the blocks tile the
//!   grain without gaps or overlaps, so a face patch shared by two blocks of the fragment is
//!   exactly inside the union and disappears, whether the bond on it is intact, broken or was
//!   never made (faces below `min_bond_area_ratio`). In the deformed configuration the blocks
//!   of a bonded fragment are apart by elastic bond strains (~1e-3 of a block) and no boolean
//!   union would be closed.
//! * The reference surface is then placed by the least-squares rigid motion (Kabsch) taking the
//!   fragment's block vertices from their reference to their current positions. A rigid motion
//!   keeps area and volume, so the mesh's area is the fragment's area and its enclosed volume is
//!   the sum of the block volumes.
//! * Only faces tagged as internal planes (Voronoi bisectors and split planes) can be shared;
//!   two such faces are shared where they lie on the same tagged plane with opposite normals.
//!   A face's exposed part is the face minus the opposing faces of the other blocks of the
//!   fragment, kept as convex pieces (Sutherland–Hodgman against each edge of the opposing
//!   face); pieces thinner than the weld tolerance are rounding noise and are dropped.
//! * Pieces meet with T-junctions (a long edge on one side, several short ones on the other).
//!   Vertices are welded within `WELD_REL` of the fragment's size and every vertex lying on a
//!   piece's edge is inserted into that edge, so each edge of the final mesh is used once in
//!   each direction; pieces are then fanned from their centroid (no zero-area triangles even
//!   with the inserted collinear vertices).

use crate::geometry::polyhedron::{polygon_area_vector, ConvexPolyhedron, FaceTag};
use crate::model::block::Block;
use glam::{DMat3, DQuat, DVec3};
use grainbreak_morph::TriMesh;
use std::collections::{BTreeMap, HashMap};

/// Weld and on-edge tolerance, relative to the fragment's reference extent. Cut vertices of
/// neighbouring cells agree to ~1e-12 of the grain (the cutter's plane tolerance is 1e-10 of a
/// cell), real steps between differently cut neighbours are ~1e-3 of a cell and larger.
const WELD_REL: f64 = 1e-8;

/// Closed, outward-oriented surface of the union of `members` (indices into `blocks`), placed
/// at the current poses `pos`/`rot` (indexed like `blocks`) by the best rigid fit.
///
/// # Examples
///
/// Two unit cubes sharing a face (one bisector plane) make a 2 x 1 x 1 box of area 10:
///
/// ```
/// use glam::{DQuat, DVec3};
/// use grainbreak_dem::fragment_surface::fragment_surface;
/// use grainbreak_dem::geometry::polyhedron::{ConvexPolyhedron, FaceTag};
/// use grainbreak_dem::model::block::Block;
///
/// let bar = ConvexPolyhedron::from_box(DVec3::ZERO, DVec3::new(2.0, 1.0, 1.0), FaceTag::Other);
/// let tag = FaceTag::Bisector { lo: 0, hi: 1 };
/// let left = bar.clip(DVec3::X, 1.0, tag, 1e-12).unwrap();
/// let right = bar.clip(-DVec3::X, -1.0, tag, 1e-12).unwrap();
/// let blocks = vec![Block::from_world(&left, 1.0, 0), Block::from_world(&right, 1.0, 1)];
/// let pos: Vec<DVec3> = blocks.iter().map(|b| b.x0_m).collect();
/// let rot: Vec<DQuat> = blocks.iter().map(|b| b.q0).collect();
/// let m = fragment_surface(&blocks, &pos, &rot, &[0, 1]);
/// assert!((m.area() - 10.0).abs() < 1e-9);
/// assert!(m.topology().is_closed_oriented());
/// ```
pub fn fragment_surface(
    blocks: &[Block],
    pos: &[DVec3],
    rot: &[DQuat],
    members: &[usize],
) -> TriMesh {
    if members.is_empty() {
        return TriMesh::default();
    }
    let shapes: Vec<ConvexPolyhedron> = members
        .iter()
        .map(|&i| blocks[i].world_shape(blocks[i].x0_m, blocks[i].q0))
        .collect();
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for s in &shapes {
        let (a, b) = s.aabb();
        lo = lo.min(a);
        hi = hi.max(b);
    }
    let tol = WELD_REL * (hi - lo).max_element().max(f64::MIN_POSITIVE);
    let pieces = exposed_pieces(&shapes, tol);
    let mut mesh = weld_and_triangulate(&pieces, tol);
    let (r, c_ref, c_cur) = rigid_fit(blocks, pos, rot, members);
    for v in &mut mesh.vertices {
        *v = (r * (DVec3::from(*v) - c_ref) + c_cur).to_array();
    }
    mesh
}

/// Exposed convex pieces of every face (reference configuration, CCW around the outward
/// normal).
fn exposed_pieces(shapes: &[ConvexPolyhedron], tol: f64) -> Vec<Vec<DVec3>> {
    // Tagged plane -> faces on it; BTreeMap for a deterministic order.
    let mut by_tag: BTreeMap<FaceTag, Vec<(usize, usize)>> = BTreeMap::new();
    for (m, s) in shapes.iter().enumerate() {
        for (k, f) in s.faces.iter().enumerate() {
            if matches!(f.tag, FaceTag::Bisector { .. } | FaceTag::Split(_)) {
                by_tag.entry(f.tag).or_default().push((m, k));
            }
        }
    }
    let mut pieces = Vec::new();
    for (m, s) in shapes.iter().enumerate() {
        for f in &s.faces {
            let mut region = vec![f.verts.clone()];
            if let Some(list) = by_tag.get(&f.tag) {
                for &(m2, k2) in list {
                    let g = &shapes[m2].faces[k2];
                    if m2 == m || f.normal.dot(g.normal) > -0.999_999 {
                        continue;
                    }
                    // The opposing face, listed CCW around this face's normal.
                    let g_ccw: Vec<DVec3> = g.verts.iter().rev().copied().collect();
                    region = region
                        .into_iter()
                        .flat_map(|p| subtract_convex(&p, &g_ccw, f.normal, tol))
                        .collect();
                    if region.is_empty() {
                        break;
                    }
                }
            }
            pieces.extend(region);
        }
    }
    pieces
}

/// `p \ g` for convex coplanar polygons, both CCW around `n`, as disjoint convex pieces.
fn subtract_convex(p: &[DVec3], g: &[DVec3], n: DVec3, tol: f64) -> Vec<Vec<DVec3>> {
    let mut inside = p.to_vec();
    let mut out = Vec::new();
    let mut touched = false;
    for i in 0..g.len() {
        let (a, b) = (g[i], g[(i + 1) % g.len()]);
        let inward = n.cross(b - a);
        let len = inward.length();
        if len == 0.0 {
            continue;
        }
        let inward = inward / len;
        let outside = clip_half(&inside, a, -inward, tol);
        if is_piece(&outside, tol) {
            out.push(outside);
        } else {
            touched = true;
        }
        inside = clip_half(&inside, a, inward, tol);
        if !is_piece(&inside, tol) {
            // `p` does not reach into `g` (or only by rounding): it stays whole.
            return if touched { out } else { vec![p.to_vec()] };
        }
    }
    out
}

/// Part of `poly` with `(x - a) . nrm >= 0`; distances below `tol` count as on the line, so a
/// vertex on the line is never split off as a sliver.
fn clip_half(poly: &[DVec3], a: DVec3, nrm: DVec3, tol: f64) -> Vec<DVec3> {
    let s = |x: DVec3| {
        let d = (x - a).dot(nrm);
        if d.abs() < tol {
            0.0
        } else {
            d
        }
    };
    let mut out = Vec::with_capacity(poly.len() + 2);
    for j in 0..poly.len() {
        let (q0, q1) = (poly[j], poly[(j + 1) % poly.len()]);
        let (d0, d1) = (s(q0), s(q1));
        if d0 >= 0.0 {
            out.push(q0);
        }
        if (d0 > 0.0 && d1 < 0.0) || (d0 < 0.0 && d1 > 0.0) {
            out.push(q0 + (q1 - q0) * (d0 / (d0 - d1)));
        }
    }
    out
}

/// A polygon wider than `tol` on average (area > tol x perimeter).
fn is_piece(p: &[DVec3], tol: f64) -> bool {
    if p.len() < 3 {
        return false;
    }
    let per: f64 = (0..p.len())
        .map(|i| (p[(i + 1) % p.len()] - p[i]).length())
        .sum();
    polygon_area_vector(p).length() > tol * per
}

/// Weld the pieces' vertices, insert T-junction vertices into the edges they lie on, and fan
/// each piece from its centroid.
fn weld_and_triangulate(pieces: &[Vec<DVec3>], tol: f64) -> TriMesh {
    let mut welder = Welder::new(tol);
    let mut loops: Vec<Vec<u32>> = Vec::with_capacity(pieces.len());
    for p in pieces {
        let mut l: Vec<u32> = Vec::with_capacity(p.len());
        for &x in p {
            let i = welder.index(x);
            if l.last() != Some(&i) {
                l.push(i);
            }
        }
        while l.len() > 1 && l.first() == l.last() {
            l.pop();
        }
        if l.len() >= 3 {
            loops.push(l);
        }
    }
    let verts = welder.points;
    // Coarse grid of the welded vertices for the on-edge search.
    let mean_edge = {
        let (mut s, mut k) = (0.0, 0usize);
        for l in &loops {
            for j in 0..l.len() {
                s += (verts[l[(j + 1) % l.len()] as usize] - verts[l[j] as usize]).length();
                k += 1;
            }
        }
        (s / k.max(1) as f64).max(100.0 * tol)
    };
    let cell = |x: DVec3| (x / mean_edge).floor().as_i64vec3().to_array();
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, &x) in verts.iter().enumerate() {
        grid.entry(cell(x)).or_default().push(i as u32);
    }
    let mut vertices: Vec<[f64; 3]> = verts.iter().map(|v| v.to_array()).collect();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    for l in &loops {
        let mut full: Vec<u32> = Vec::with_capacity(l.len() * 2);
        for j in 0..l.len() {
            let (ia, ib) = (l[j], l[(j + 1) % l.len()]);
            full.push(ia);
            let (a, b) = (verts[ia as usize], verts[ib as usize]);
            let e = b - a;
            let len2 = e.length_squared();
            let (c0, c1) = (
                cell(a.min(b) - DVec3::splat(tol)),
                cell(a.max(b) + DVec3::splat(tol)),
            );
            let mut on: Vec<(f64, u32)> = Vec::new();
            for z in c0[2]..=c1[2] {
                for y in c0[1]..=c1[1] {
                    for x in c0[0]..=c1[0] {
                        let Some(list) = grid.get(&[x, y, z]) else {
                            continue;
                        };
                        for &iv in list {
                            if iv == ia || iv == ib {
                                continue;
                            }
                            let v = verts[iv as usize];
                            let t = (v - a).dot(e) / len2;
                            if t <= 0.0 || t >= 1.0 {
                                continue;
                            }
                            if (a + e * t - v).length() < tol {
                                on.push((t, iv));
                            }
                        }
                    }
                }
            }
            on.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
            full.extend(on.into_iter().map(|(_, iv)| iv));
        }
        if full.len() == 3 {
            triangles.push([full[0], full[1], full[2]]);
            continue;
        }
        let c = full.iter().map(|&i| verts[i as usize]).sum::<DVec3>() / full.len() as f64;
        let ic = vertices.len() as u32;
        vertices.push(c.to_array());
        for j in 0..full.len() {
            triangles.push([ic, full[j], full[(j + 1) % full.len()]]);
        }
    }
    TriMesh::new(vertices, triangles)
}

/// Merges points closer than `tol` (first come, first kept: deterministic for a fixed order).
struct Welder {
    tol: f64,
    points: Vec<DVec3>,
    grid: HashMap<[i64; 3], Vec<u32>>,
}

impl Welder {
    fn new(tol: f64) -> Self {
        Welder {
            tol,
            points: Vec::new(),
            grid: HashMap::new(),
        }
    }
    fn index(&mut self, x: DVec3) -> u32 {
        let c = (x / (2.0 * self.tol)).floor().as_i64vec3();
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let k = (c + glam::I64Vec3::new(dx, dy, dz)).to_array();
                    if let Some(list) = self.grid.get(&k) {
                        for &i in list {
                            if (self.points[i as usize] - x).length() < self.tol {
                                return i;
                            }
                        }
                    }
                }
            }
        }
        let i = self.points.len() as u32;
        self.points.push(x);
        self.grid.entry(c.to_array()).or_default().push(i);
        i
    }
}

/// Least-squares rigid motion `x_cur = R (x_ref - c_ref) + c_cur` of the members' block
/// vertices (Kabsch, with the reflection removed). Returns `(R, c_ref, c_cur)`.
fn rigid_fit(
    blocks: &[Block],
    pos: &[DVec3],
    rot: &[DQuat],
    members: &[usize],
) -> (DMat3, DVec3, DVec3) {
    let mut pairs: Vec<(DVec3, DVec3)> = Vec::new();
    for &i in members {
        let b = &blocks[i];
        for v in &b.verts {
            pairs.push((b.q0 * *v + b.x0_m, rot[i] * *v + pos[i]));
        }
    }
    let n = pairs.len().max(1) as f64;
    let c_ref = pairs.iter().map(|p| p.0).sum::<DVec3>() / n;
    let c_cur = pairs.iter().map(|p| p.1).sum::<DVec3>() / n;
    let mut h = nalgebra::Matrix3::<f64>::zeros();
    for (r, c) in &pairs {
        let (r, c) = (*r - c_ref, *c - c_cur);
        h += nalgebra::Vector3::new(r.x, r.y, r.z) * nalgebra::RowVector3::new(c.x, c.y, c.z);
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        // Degenerate (a single point): the first member's own rotation.
        let i = members[0];
        return (
            DMat3::from_quat(rot[i] * blocks[i].q0.inverse()),
            c_ref,
            c_cur,
        );
    };
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r =
        v * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * u.transpose();
    let m = DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    );
    (m, c_ref, c_cur)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 x 1 x 1 bar cut by the bisector x = 1 into two unit cubes, and a 2 x 2 x 1 plate of
    /// four unit cubes (two bisectors each way, as a Voronoi tessellation of four seeds).
    fn cubes(nx: u32, ny: u32) -> Vec<Block> {
        let mut out = Vec::new();
        for y in 0..ny {
            for x in 0..nx {
                let id = y * nx + x;
                let lo = DVec3::new(x as f64, y as f64, 0.0);
                let mut p = ConvexPolyhedron::from_box(lo, lo + DVec3::ONE, FaceTag::Other);
                // Re-tag the internal faces as bisectors between the neighbouring cells.
                for f in &mut p.faces {
                    let n = f.normal;
                    let nb = if n.x > 0.5 && x + 1 < nx {
                        Some(id + 1)
                    } else if n.x < -0.5 && x > 0 {
                        Some(id - 1)
                    } else if n.y > 0.5 && y + 1 < ny {
                        Some(id + nx)
                    } else if n.y < -0.5 && y > 0 {
                        Some(id - nx)
                    } else {
                        None
                    };
                    if let Some(j) = nb {
                        f.tag = FaceTag::Bisector {
                            lo: id.min(j),
                            hi: id.max(j),
                        };
                    }
                }
                out.push(Block::from_world(&p, 2650.0, id));
            }
        }
        out
    }

    fn rest(blocks: &[Block]) -> (Vec<DVec3>, Vec<DQuat>) {
        blocks.iter().map(|b| (b.x0_m, b.q0)).unzip()
    }

    #[test]
    fn two_bonded_unit_cubes_have_area_ten_and_a_closed_surface() {
        let b = cubes(2, 1);
        let (pos, rot) = rest(&b);
        let m = fragment_surface(&b, &pos, &rot, &[0, 1]);
        assert!((m.area() - 10.0).abs() < 1e-9, "area {}", m.area());
        assert!(m.topology().is_closed_oriented(), "{:?}", m.topology());
        assert!((m.signed_volume() - 2.0).abs() < 1e-9);
        assert_eq!(m.topology().euler, 2);
        // Each cube alone: area 6, closed.
        for i in 0..2 {
            let m = fragment_surface(&b, &pos, &rot, &[i]);
            assert!((m.area() - 6.0).abs() < 1e-9);
            assert!(m.topology().is_closed_oriented());
        }
    }

    #[test]
    fn four_cubes_area_and_closure_after_a_rigid_motion() {
        // 2 x 2 x 1 plate: area 2 (4 + 4) + 4 x 2 (sides) = 16, volume 4.
        let b = cubes(2, 2);
        let (p0, q0) = rest(&b);
        let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 0.7);
        let t = DVec3::new(3.0, -1.0, 0.25);
        let pos: Vec<DVec3> = p0.iter().map(|p| q * *p + t).collect();
        let rot: Vec<DQuat> = q0.iter().map(|r| q * *r).collect();
        let m = fragment_surface(&b, &pos, &rot, &[0, 1, 2, 3]);
        assert!((m.area() - 16.0).abs() < 1e-9, "area {}", m.area());
        assert!((m.signed_volume() - 4.0).abs() < 1e-9);
        assert!(m.topology().is_closed_oriented(), "{:?}", m.topology());
        // The mesh is the rest shape moved rigidly: its area centroid (the box's centre, by
        // symmetry) is q c0 + t.
        let mut ac = DVec3::ZERO;
        for t in &m.triangles {
            let p: Vec<DVec3> = t
                .iter()
                .map(|&i| DVec3::from(m.vertices[i as usize]))
                .collect();
            ac += polygon_area_vector(&p).length() * (p[0] + p[1] + p[2]) / 3.0;
        }
        let c0 = q * DVec3::new(1.0, 1.0, 0.5) + t;
        assert!(
            (ac / m.area() - c0).length() < 1e-9,
            "{:?} vs {c0:?}",
            ac / m.area()
        );
        // An L of three cubes: area 14, closed (the fourth cube's faces are exposed on the L).
        let m = fragment_surface(&b, &pos, &rot, &[0, 1, 2]);
        assert!((m.area() - 14.0).abs() < 1e-9, "area {}", m.area());
        assert!(m.topology().is_closed_oriented(), "{:?}", m.topology());
    }

    #[test]
    fn partly_shared_faces_leave_the_uncovered_part_exposed() {
        // A 1 x 1 x 1 cube under a 2 x 1 x 1 bar offset by half a cube: they share a 0.5 x 1
        // patch of the plane z = 1. Union area = 6 + 10 - 2 x 0.5 = 15, closed with
        // T-junctions on both sides.
        let tag = FaceTag::Split(7);
        let mut lower = ConvexPolyhedron::from_box(DVec3::ZERO, DVec3::ONE, FaceTag::Other);
        let mut upper = ConvexPolyhedron::from_box(
            DVec3::new(0.5, 0.0, 1.0),
            DVec3::new(2.5, 1.0, 2.0),
            FaceTag::Other,
        );
        for f in &mut lower.faces {
            if f.normal.z > 0.5 {
                f.tag = tag;
            }
        }
        for f in &mut upper.faces {
            if f.normal.z < -0.5 {
                f.tag = tag;
            }
        }
        let b = vec![
            Block::from_world(&lower, 1.0, 0),
            Block::from_world(&upper, 1.0, 1),
        ];
        let (pos, rot) = rest(&b);
        let m = fragment_surface(&b, &pos, &rot, &[0, 1]);
        assert!((m.area() - 15.0).abs() < 1e-9, "area {}", m.area());
        assert!((m.signed_volume() - 3.0).abs() < 1e-9);
        assert!(m.topology().is_closed_oriented(), "{:?}", m.topology());
    }
}
