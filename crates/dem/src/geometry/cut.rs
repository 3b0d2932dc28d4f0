//! Cutting Voronoi cells by the grain surface into convex blocks.
//!
//! PFC/3DEC keep every block convex by cutting with planes only; we do the same:
//!
//! * A cell that no surface triangle crosses is kept or dropped whole by the inside test of its
//!   centroid.
//! * Where the surface inside a cell is locally convex (every crossing triangle's vertices lie
//!   on the inner side of every other crossing triangle's plane, within `convex_tol_rel` of the
//!   cell size), `cell ∩ grain` equals the cell clipped by the planes of the crossing triangles:
//!   a segment from an outside point of the cell to an inside one leaves the solid through one
//!   of those triangles, so the outside point violates that triangle's half-space. This is exact
//!   for the mesh (no fitting), and it is the common case on sand grains. Within the tolerance a
//!   patch may still be slightly concave (marching-cubes staircase), so the clip is accepted
//!   only if it keeps the volume of `cell ∩ grain` (integrated along rays, [`grain_volume_in`])
//!   within 1 % of the piece; otherwise the piece is treated as concave.
//! * Where it is concave (a dent or crevice crossing the cell), the cell is split in two
//!   through its centroid across its longest principal axis and each half is treated again,
//!   up to `max_depth` levels; the halves stay bonded by their shared split face.
//! * At the depth limit a still-concave piece is cut by the plane of its surface patch's
//!   area-weighted normal, placed so that the piece keeps the volume of `piece ∩ grain`, or
//!   kept/dropped whole when the patch folds back on itself (kept if more than half of it is
//!   inside).
//!
//! Sliver rule (PFC/3DEC practice): pieces with volume below `sliver_volume_ratio` (1 %) of the
//! mean cell volume, or principal aspect ratio above `sliver_aspect`, are removed; the removed
//! volume is reported and is part of the 2 % volume check. Small pieces above that are kept and
//! glued to a neighbour (`model::merge`), so they no longer set the time step.

use crate::geometry::inside::InsideTester;
use crate::geometry::polyhedron::{
    polygon_area_centroid, polygon_area_vector, ConvexPolyhedron, FaceTag,
};
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Options of the surface cut.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CutParams {
    /// Recursion depth of concave-patch splitting (at most 2^depth pieces per cell).
    pub max_depth: usize,
    /// Tolerance of the local-convexity test, as a fraction of the piece's size.
    pub convex_tol_rel: f64,
    /// Pieces smaller than this fraction of the mean cell volume are removed.
    pub sliver_volume_ratio: f64,
    /// Pieces with principal aspect ratio (sqrt of covariance eigenvalue ratio) above this are removed.
    pub sliver_aspect: f64,
    /// Blocks smaller than this fraction of the mean cell volume are glued rigidly to the
    /// bonded neighbour with which they share the largest face (one rigid body of two or more
    /// convex blocks), until the body reaches this size: small pieces from the surface cut
    /// would otherwise set the time step. 0 disables merging.
    pub merge_volume_ratio: f64,
}

impl Default for CutParams {
    fn default() -> Self {
        CutParams {
            max_depth: 3,
            convex_tol_rel: 0.05,
            sliver_volume_ratio: 0.01,
            sliver_aspect: 100.0,
            merge_volume_ratio: 0.5,
        }
    }
}

/// One convex block-to-be and the Voronoi cell it came from.
#[derive(Clone, Debug)]
pub struct Piece {
    /// The block's convex polyhedron.
    pub poly: ConvexPolyhedron,
    /// Index of its Voronoi cell.
    pub cell: u32,
}

/// What the cut did (reported with every run).
#[derive(Clone, Debug, Default, Serialize)]
pub struct CutReport {
    /// Voronoi cells entirely inside the grain (kept whole).
    pub cells_inside: usize,
    /// Cells entirely outside (dropped).
    pub cells_outside: usize,
    /// Cells cut by the grain surface.
    pub cells_cut: usize,
    /// Splits of a cell into two convex pieces where the surface inside it is concave.
    pub splits: usize,
    /// Pieces at the split depth limit cut by one best-fit plane instead.
    pub plane_fallbacks: usize,
    /// Pieces dropped as slivers (too small or too thin).
    pub slivers_removed: usize,
    /// Volume of those pieces (m³).
    pub sliver_volume_m3: f64,
}

/// Sutherland–Hodgman: part of polygon `p` with `n . x <= d`.
pub fn clip_polygon(p: &[DVec3], n: DVec3, d: f64, tol: f64) -> Vec<DVec3> {
    let mut out = Vec::with_capacity(p.len() + 2);
    let m = p.len();
    for i in 0..m {
        let a = p[i];
        let b = p[(i + 1) % m];
        let da = n.dot(a) - d;
        let db = n.dot(b) - d;
        if da <= tol {
            out.push(a);
        }
        if (da < -tol && db > tol) || (da > tol && db < -tol) {
            out.push(a + (b - a) * (da / (da - db)));
        }
    }
    out
}

/// A surface triangle and its part inside the current piece.
#[derive(Clone)]
struct Crossing {
    normal: DVec3,
    offset: f64,
    part: Vec<DVec3>,
}

fn crossings(
    poly: &ConvexPolyhedron,
    tris: &[[DVec3; 3]],
    cand: &[u32],
    tol: f64,
) -> (Vec<u32>, Vec<Crossing>) {
    let (lo, hi) = poly.aabb();
    let mut ids = Vec::new();
    let mut out = Vec::new();
    for &k in cand {
        let t = &tris[k as usize];
        let tlo = t[0].min(t[1]).min(t[2]);
        let thi = t[0].max(t[1]).max(t[2]);
        if tlo.cmpgt(hi + DVec3::splat(tol)).any() || thi.cmplt(lo - DVec3::splat(tol)).any() {
            continue;
        }
        let mut part: Vec<DVec3> = t.to_vec();
        for f in &poly.faces {
            part = clip_polygon(&part, f.normal, f.offset, tol);
            if part.len() < 3 {
                break;
            }
        }
        if part.len() < 3 || polygon_area_vector(&part).length() <= tol * tol {
            continue;
        }
        let av = (t[1] - t[0]).cross(t[2] - t[0]);
        let len = av.length();
        if len == 0.0 {
            continue;
        }
        let normal = av / len;
        ids.push(k);
        out.push(Crossing {
            normal,
            offset: normal.dot(t[0]),
            part,
        });
    }
    (ids, out)
}

fn locally_convex(cr: &[Crossing], tol: f64) -> bool {
    cr.iter().all(|a| {
        cr.iter()
            .all(|b| b.part.iter().all(|v| a.normal.dot(*v) - a.offset <= tol))
    })
}

fn principal_axis(poly: &ConvexPolyhedron) -> (DVec3, DVec3, f64) {
    let mp = poly.mass_props();
    let (rot, vals) = crate::geometry::pose::principal_rotation(mp.covariance_m5);
    let axis = rot.row(0);
    let aspect = if vals[2] > 0.0 {
        (vals[0] / vals[2]).sqrt()
    } else {
        f64::INFINITY
    };
    (mp.centroid_m, axis, aspect)
}

struct Ctx<'a> {
    tester: &'a InsideTester,
    tris: &'a [[DVec3; 3]],
    params: &'a CutParams,
    cell: u32,
    next_split: u32,
    splits: usize,
    fallbacks: usize,
}

fn process(
    ctx: &mut Ctx,
    poly: ConvexPolyhedron,
    cand: &[u32],
    depth: usize,
    out: &mut Vec<ConvexPolyhedron>,
) {
    let size = poly.extent();
    let tol = 1e-10 * size;
    let (ids, cr) = crossings(&poly, ctx.tris, cand, tol);
    if cr.is_empty() {
        if ctx.tester.contains(poly.mass_props().centroid_m) {
            out.push(poly);
        }
        return;
    }
    if locally_convex(&cr, ctx.params.convex_tol_rel * size) {
        let mut p = Some(poly.clone());
        for c in &cr {
            p = p.and_then(|q| q.clip(c.normal, c.offset, FaceTag::Surface, tol));
        }
        // Within the tolerance a patch may still be slightly concave (marching-cubes staircase,
        // small dents), and then every triangle plane shaves off a little of the solid: accept
        // the clip only if it keeps the volume of `piece ∩ grain`, else split like a concave
        // patch (the volume check and its effect: see docs/decisions.md, "Measurements behind code choices").
        let v_clip = p.as_ref().map_or(0.0, |q| q.mass_props().volume_m3);
        let accept = depth >= ctx.params.max_depth || {
            let v_piece = poly.mass_props().volume_m3;
            v_clip >= grain_volume_in(&poly, ctx.tester, FALLBACK_RAYS) - CONVEX_CLIP_LOSS * v_piece
        };
        if accept {
            if let Some(p) = p {
                out.push(p);
            }
            return;
        }
    }
    if depth < ctx.params.max_depth {
        let (c, axis, _) = principal_axis(&poly);
        let id = ctx.cell * 64 + ctx.next_split;
        ctx.next_split += 1;
        ctx.splits += 1;
        let d = axis.dot(c);
        if let Some(a) = poly.clip(axis, d, FaceTag::Split(id), tol) {
            process(ctx, a, &ids, depth + 1, out);
        }
        if let Some(b) = poly.clip(-axis, -d, FaceTag::Split(id), tol) {
            process(ctx, b, &ids, depth + 1, out);
        }
        return;
    }
    ctx.fallbacks += 1;
    let v_in = grain_volume_in(&poly, ctx.tester, FALLBACK_RAYS);
    let mut nsum = DVec3::ZERO;
    let mut asum = 0.0;
    let mut csum = DVec3::ZERO;
    for c in &cr {
        let (a, cc) = polygon_area_centroid(&c.part);
        nsum += c.normal * a;
        asum += a;
        csum += cc * a;
    }
    if nsum.length() > 0.3 * asum && asum > 0.0 {
        // The plane of the patch's mean normal, shifted so that the piece keeps the volume of
        // `piece ∩ grain`: the least-squares plane through the patch centroid cut off the
        // caps of curved concave patches (-2 to -3 % of the volume of 80-block phantom grains).
        let n = nsum.normalize();
        let d = volume_matching_offset(&poly, n, v_in, tol).unwrap_or_else(|| n.dot(csum / asum));
        if let Some(p) = poly.clip(n, d, FaceTag::Surface, tol) {
            out.push(p);
        }
    } else if v_in > 0.5 * poly.mass_props().volume_m3 {
        out.push(poly);
    }
}

/// Largest volume loss (fraction of the piece) accepted from clipping a nearly convex patch by
/// its triangle planes; the ray integration itself is good to ~1 % of the piece.
const CONVEX_CLIP_LOSS: f64 = 0.01;

/// Rays per axis of the volume integration of a fallback piece (144 rays: the error of the
/// midpoint rule across the rays is ~1 % of the piece, which is itself ~1/8 of a cell).
const FALLBACK_RAYS: usize = 12;

/// Volume of `poly ∩ grain`: exact along x on a `k x k` grid of rays over the piece's (y, z)
/// extent (the ray's inside intervals of the grain, from its surface crossings, intersected
/// with the piece's chord), midpoint rule across the rays.
pub fn grain_volume_in(poly: &ConvexPolyhedron, tester: &InsideTester, k: usize) -> f64 {
    let (lo, hi) = poly.aabb();
    let (dy, dz) = ((hi.y - lo.y) / k as f64, (hi.z - lo.z) / k as f64);
    let mut v = 0.0;
    for j in 0..k {
        let y = lo.y + (j as f64 + 0.5) * dy;
        for l in 0..k {
            let z = lo.z + (l as f64 + 0.5) * dz;
            // Chord of the convex piece along x: each face n . x <= d bounds x on one side.
            let (mut a, mut b) = (f64::NEG_INFINITY, f64::INFINITY);
            let mut empty = false;
            for f in &poly.faces {
                let r = f.offset - f.normal.y * y - f.normal.z * z;
                if f.normal.x > 1e-12 {
                    b = b.min(r / f.normal.x);
                } else if f.normal.x < -1e-12 {
                    a = a.max(r / f.normal.x);
                } else if r < 0.0 {
                    empty = true;
                }
            }
            if empty || a >= b {
                continue;
            }
            let xs = tester.crossings(y, z);
            for w in xs.chunks_exact(2) {
                v += (w[1].min(b) - w[0].max(a)).max(0.0);
            }
        }
    }
    v * dy * dz
}

/// Offset `d` with `volume(poly ∩ {n . x <= d}) = target` (bisection: the volume grows
/// monotonically with d between the extreme vertices). `None` for a degenerate piece.
fn volume_matching_offset(poly: &ConvexPolyhedron, n: DVec3, target: f64, tol: f64) -> Option<f64> {
    let verts = poly.vertices();
    let mut lo = verts
        .iter()
        .map(|v| n.dot(*v))
        .fold(f64::INFINITY, f64::min);
    let mut hi = verts
        .iter()
        .map(|v| n.dot(*v))
        .fold(f64::NEG_INFINITY, f64::max);
    if !(hi > lo) {
        return None;
    }
    let total = poly.mass_props().volume_m3;
    if target >= total {
        return Some(hi);
    }
    if target <= 0.0 {
        return Some(lo);
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let v = poly
            .clip(n, mid, FaceTag::Surface, tol)
            .map_or(0.0, |p| p.mass_props().volume_m3);
        if v < target {
            lo = mid;
        } else {
            hi = mid;
        }
        if (v - target).abs() <= 1e-4 * total {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

/// Cut every cell by the grain surface (see module docs). Cells are processed in parallel and
/// the output keeps cell order, so the result does not depend on the thread count.
pub fn cut_cells(
    cells: &[ConvexPolyhedron],
    tester: &InsideTester,
    params: &CutParams,
    grain_volume_m3: f64,
) -> (Vec<Piece>, CutReport) {
    let tris = tester.triangles();
    let all: Vec<u32> = (0..tris.len() as u32).collect();
    let per_cell: Vec<(Vec<ConvexPolyhedron>, usize, usize, u8)> = cells
        .par_iter()
        .enumerate()
        .map(|(i, cell)| {
            let mut ctx = Ctx {
                tester,
                tris,
                params,
                cell: i as u32,
                next_split: 0,
                splits: 0,
                fallbacks: 0,
            };
            let mut out = Vec::new();
            let (ids, _) = crossings(cell, tris, &all, 1e-10 * cell.extent());
            let kind = if ids.is_empty() { 0u8 } else { 1 };
            process(&mut ctx, cell.clone(), &ids, 0, &mut out);
            (out, ctx.splits, ctx.fallbacks, kind)
        })
        .collect();
    let mean_cell = grain_volume_m3 / cells.len().max(1) as f64;
    let mut rep = CutReport::default();
    let mut pieces = Vec::new();
    for (i, (out, splits, fallbacks, kind)) in per_cell.into_iter().enumerate() {
        rep.splits += splits;
        rep.plane_fallbacks += fallbacks;
        match (kind, out.is_empty()) {
            (0, true) => rep.cells_outside += 1,
            (0, false) => rep.cells_inside += 1,
            _ => rep.cells_cut += 1,
        }
        for p in out {
            let v = p.mass_props().volume_m3;
            let (_, _, aspect) = principal_axis(&p);
            if v < params.sliver_volume_ratio * mean_cell || aspect > params.sliver_aspect {
                rep.slivers_removed += 1;
                rep.sliver_volume_m3 += v;
                continue;
            }
            pieces.push(Piece {
                poly: p,
                cell: i as u32,
            });
        }
    }
    (pieces, rep)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose::tests::box_mesh;
    use crate::geometry::voronoi::voronoi_cells;
    use glam::DMat3;
    use grainbreak_morph::TriMesh;

    /// Outward icosphere-like mesh: octahedron subdivided `level` times, projected on a sphere.
    pub fn sphere_mesh(r: f64, level: usize) -> TriMesh {
        let mut v: Vec<DVec3> = vec![
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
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
            let mut nt = Vec::new();
            let mut m = |a: u32, b: u32, v: &mut Vec<DVec3>| -> u32 {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                    v.len() as u32 - 1
                })
            };
            for tr in &t {
                let ab = m(tr[0], tr[1], &mut v);
                let bc = m(tr[1], tr[2], &mut v);
                let ca = m(tr[2], tr[0], &mut v);
                nt.push([tr[0], ab, ca]);
                nt.push([ab, tr[1], bc]);
                nt.push([ca, bc, tr[2]]);
                nt.push([ab, bc, ca]);
            }
            t = nt;
        }
        TriMesh::new(v.iter().map(|p| (*p * r).to_array()).collect(), t)
    }

    fn run_cut(mesh: &TriMesh, n: usize) -> (Vec<Piece>, CutReport, f64) {
        let tester = InsideTester::new(mesh);
        let mp = crate::geometry::pose::solid_mass_props(mesh);
        let (mut lo, mut hi) = (DVec3::splat(1e300), DVec3::splat(-1e300));
        for v in &mesh.vertices {
            lo = lo.min(DVec3::from(*v));
            hi = hi.max(DVec3::from(*v));
        }
        let seeds =
            crate::geometry::seeds::generate_seeds(&tester, lo, hi, mp.volume_m3, n, 6, 1).unwrap();
        let pad = 0.05 * (hi - lo);
        let cells = voronoi_cells(&seeds, lo - pad, hi + pad);
        let (p, r) = cut_cells(&cells, &tester, &CutParams::default(), mp.volume_m3);
        (p, r, mp.volume_m3)
    }

    #[test]
    fn box_grain_volume_is_exact() {
        // A rotated box: convex, so the cut is exact up to slivers.
        let rot = DMat3::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.5);
        let m = box_mesh(DVec3::new(1.0, 0.7, 0.5), rot, DVec3::ZERO);
        let (pieces, rep, v) = run_cut(&m, 40);
        let sum: f64 = pieces.iter().map(|p| p.poly.mass_props().volume_m3).sum();
        assert!(
            ((sum + rep.sliver_volume_m3) - v).abs() < 1e-9 * v,
            "{sum} + {} vs {v}",
            rep.sliver_volume_m3
        );
        assert!((sum - v).abs() < 0.02 * v);
        assert_eq!(rep.splits, 0, "a convex grain needs no splits");
        assert!(rep.cells_cut > 0);
    }

    #[test]
    fn sphere_grain_volume_within_tolerance() {
        let m = sphere_mesh(1.0, 3);
        let (pieces, _, v) = run_cut(&m, 50);
        let sum: f64 = pieces.iter().map(|p| p.poly.mass_props().volume_m3).sum();
        assert!((sum - v).abs() < 0.02 * v, "{sum} vs {v}");
    }

    #[test]
    fn concave_grain_is_split_and_volume_kept() {
        // Two overlapping-free boxes joined into an L shape (non-convex) as one closed mesh:
        // build it as a box with a notch by welding two boxes would need CSG; instead use a
        // dumbbell: two spheres joined by a thin neck is also non-convex. We use an L-shaped
        // prism mesh written out explicitly.
        let l = l_prism(1.0, 0.4);
        crate::geometry::pose::validate_mesh(&l).unwrap();
        let (pieces, rep, v) = run_cut(&l, 60);
        let sum: f64 = pieces.iter().map(|p| p.poly.mass_props().volume_m3).sum();
        assert!((sum - v).abs() < 0.02 * v, "{sum} vs {v} ({rep:?})");
        assert!(
            rep.splits > 0,
            "the re-entrant corner must force splits: {rep:?}"
        );
    }

    /// An L-shaped prism (extruded along z from 0 to h): outer square of side 1 without the
    /// quadrant x > 0.5, y > 0.5.
    pub fn l_prism(s: f64, h: f64) -> TriMesh {
        let poly2 = [
            (0.0, 0.0),
            (s, 0.0),
            (s, 0.5 * s),
            (0.5 * s, 0.5 * s),
            (0.5 * s, s),
            (0.0, s),
        ];
        let n = poly2.len() as u32;
        let mut v = Vec::new();
        for &(x, y) in &poly2 {
            v.push([x, y, 0.0]);
        }
        for &(x, y) in &poly2 {
            v.push([x, y, h]);
        }
        let mut t = Vec::new();
        // Bottom (normal -z) and top (+z), triangulated from the convex-visible vertex 0 and 3:
        // fan from vertex 3 (the re-entrant corner) covers the L exactly.
        for (a, b) in [(4u32, 5u32), (5, 0), (0, 1), (1, 2)] {
            t.push([3, b, a]);
            t.push([n + 3, n + a, n + b]);
        }
        for i in 0..n {
            let j = (i + 1) % n;
            t.push([i, j, n + j]);
            t.push([i, n + j, n + i]);
        }
        TriMesh::new(v, t)
    }
}
