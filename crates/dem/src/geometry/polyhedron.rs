//! Convex polyhedra in f64: plane clipping, exact mass properties and polygon helpers.
//!
//! A polyhedron is stored as a list of planar convex faces, each with its own vertex loop
//! (counter-clockwise seen from outside) and outward plane. Keeping explicit coordinates per face
//! (rather than a shared vertex table) makes clipping a face-by-face Sutherland–Hodgman pass plus
//! one 2D convex hull for the cap, which is short and robust: there is no topology to repair.

use glam::{DMat3, DVec3};

/// Where a face came from; used to find faces shared by two blocks (bonds).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FaceTag {
    /// The outer bounding box of the Voronoi construction (never part of a final block).
    Box,
    /// Bisector plane between Voronoi cells `lo < hi`.
    Bisector {
        /// The lower cell index.
        lo: u32,
        /// The higher cell index.
        hi: u32,
    },
    /// An internal split plane (a curved-surface cell cut in two); `id` is unique.
    Split(u32),
    /// A plane of the grain surface.
    Surface,
    /// Any other plane (tests).
    Other,
    /// A plane of the other body in a contact query (marks overlap faces that belong to it).
    Probe,
}

/// One planar convex face: `normal . x = offset` with `normal` pointing out of the polyhedron.
#[derive(Clone, Debug)]
pub struct Face {
    /// Vertices, counter-clockwise seen from outside.
    pub verts: Vec<DVec3>,
    /// Unit outward normal.
    pub normal: DVec3,
    /// Plane offset: `normal . x = offset`.
    pub offset: f64,
    /// Where the face came from.
    pub tag: FaceTag,
}

/// A convex polyhedron as a set of outward-oriented convex faces.
#[derive(Clone, Debug, Default)]
pub struct ConvexPolyhedron {
    /// The faces.
    pub faces: Vec<Face>,
}

/// Volume, centroid and second moments of a solid of unit density.
#[derive(Clone, Copy, Debug)]
pub struct MassProps {
    /// Volume (m³).
    pub volume_m3: f64,
    /// Centroid (m).
    pub centroid_m: DVec3,
    /// Covariance `∫ (x - c)(x - c)^T dV` about the centroid (m^5).
    pub covariance_m5: DMat3,
}

impl MassProps {
    /// Inertia tensor about the centroid for a density `rho`: `rho (tr(C) I - C)`.
    pub fn inertia(&self, rho: f64) -> DMat3 {
        let c = self.covariance_m5;
        let tr = c.x_axis.x + c.y_axis.y + c.z_axis.z;
        (DMat3::from_diagonal(DVec3::splat(tr)) - c) * rho
    }
}

/// Area vector (area times unit normal, right-hand rule) of a planar polygon.
pub fn polygon_area_vector(p: &[DVec3]) -> DVec3 {
    let mut s = DVec3::ZERO;
    if p.len() < 3 {
        return s;
    }
    let o = p[0];
    for i in 1..p.len() - 1 {
        s += (p[i] - o).cross(p[i + 1] - o);
    }
    0.5 * s
}

/// Area and centroid of a planar polygon.
pub fn polygon_area_centroid(p: &[DVec3]) -> (f64, DVec3) {
    if p.len() < 3 {
        return (
            0.0,
            p.iter().copied().sum::<DVec3>() / p.len().max(1) as f64,
        );
    }
    let n = polygon_area_vector(p);
    let nn = n.length();
    if nn == 0.0 {
        return (0.0, p.iter().copied().sum::<DVec3>() / p.len() as f64);
    }
    let u = n / nn;
    let o = p[0];
    let mut a = 0.0;
    let mut c = DVec3::ZERO;
    for i in 1..p.len() - 1 {
        let ai = 0.5 * (p[i] - o).cross(p[i + 1] - o).dot(u);
        a += ai;
        c += ai * (o + p[i] + p[i + 1]) / 3.0;
    }
    if a.abs() < 1e-300 {
        return (0.0, p.iter().copied().sum::<DVec3>() / p.len() as f64);
    }
    (a, c / a)
}

/// Two unit vectors spanning the plane orthogonal to unit `n` (right-handed with `n`).
pub fn plane_basis(n: DVec3) -> (DVec3, DVec3) {
    let a = if n.x.abs() < 0.6 {
        DVec3::X
    } else if n.y.abs() < 0.6 {
        DVec3::Y
    } else {
        DVec3::Z
    };
    let u = (a - n * a.dot(n)).normalize();
    let v = n.cross(u);
    (u, v)
}

/// Second moments of a planar polygon about its centroid in the in-plane basis `(u, v)`:
/// returns `(I_uu, I_vv, I_uv)` with `I_uu = ∫ v'^2 dA` (bending about `u`), `I_vv = ∫ u'^2 dA`,
/// `I_uv = ∫ u' v' dA`, primes relative to `centroid`. Exact (triangle fan, Green's theorem).
pub fn polygon_second_moments(p: &[DVec3], centroid: DVec3, u: DVec3, v: DVec3) -> (f64, f64, f64) {
    let pts: Vec<(f64, f64)> = p
        .iter()
        .map(|q| ((*q - centroid).dot(u), (*q - centroid).dot(v)))
        .collect();
    let (mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0); // ∫x², ∫y², ∫xy
    let n = pts.len();
    for i in 0..n {
        let (x0, y0) = pts[i];
        let (x1, y1) = pts[(i + 1) % n];
        let c = x0 * y1 - x1 * y0;
        ixx += c * (x0 * x0 + x0 * x1 + x1 * x1);
        iyy += c * (y0 * y0 + y0 * y1 + y1 * y1);
        ixy += c * (x0 * y1 + 2.0 * x0 * y0 + 2.0 * x1 * y1 + x1 * y0);
    }
    let s = if polygon_area_vector(p).dot(u.cross(v)) >= 0.0 {
        1.0
    } else {
        -1.0
    };
    (s * iyy / 12.0, s * ixx / 12.0, s * ixy / 24.0)
}

/// 2D convex hull (Andrew's monotone chain), counter-clockwise, collinear points dropped.
pub fn convex_hull_2d(mut pts: Vec<(f64, f64, usize)>, tol: f64) -> Vec<usize> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup_by(|a, b| (a.0 - b.0).abs() <= tol && (a.1 - b.1).abs() <= tol);
    if pts.len() < 3 {
        return pts.iter().map(|p| p.2).collect();
    }
    let cross = |o: &(f64, f64, usize), a: &(f64, f64, usize), b: &(f64, f64, usize)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let tol2 = tol * tol;
    let mut hull: Vec<(f64, f64, usize)> = Vec::with_capacity(2 * pts.len());
    for p in pts.iter() {
        while hull.len() >= 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= tol2 {
            hull.pop();
        }
        hull.push(*p);
    }
    let lower = hull.len() + 1;
    for p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= tol2
        {
            hull.pop();
        }
        hull.push(*p);
    }
    hull.pop();
    hull.iter().map(|p| p.2).collect()
}

impl ConvexPolyhedron {
    /// Axis-aligned box `[lo, hi]` with all faces tagged `tag`.
    pub fn from_box(lo: DVec3, hi: DVec3, tag: FaceTag) -> Self {
        let c = |x: f64, y: f64, z: f64| DVec3::new(x, y, z);
        let (a, b) = (lo, hi);
        let faces = vec![
            (
                vec![
                    c(a.x, a.y, a.z),
                    c(a.x, b.y, a.z),
                    c(b.x, b.y, a.z),
                    c(b.x, a.y, a.z),
                ],
                -DVec3::Z,
                -a.z,
            ),
            (
                vec![
                    c(a.x, a.y, b.z),
                    c(b.x, a.y, b.z),
                    c(b.x, b.y, b.z),
                    c(a.x, b.y, b.z),
                ],
                DVec3::Z,
                b.z,
            ),
            (
                vec![
                    c(a.x, a.y, a.z),
                    c(b.x, a.y, a.z),
                    c(b.x, a.y, b.z),
                    c(a.x, a.y, b.z),
                ],
                -DVec3::Y,
                -a.y,
            ),
            (
                vec![
                    c(a.x, b.y, a.z),
                    c(a.x, b.y, b.z),
                    c(b.x, b.y, b.z),
                    c(b.x, b.y, a.z),
                ],
                DVec3::Y,
                b.y,
            ),
            (
                vec![
                    c(a.x, a.y, a.z),
                    c(a.x, a.y, b.z),
                    c(a.x, b.y, b.z),
                    c(a.x, b.y, a.z),
                ],
                -DVec3::X,
                -a.x,
            ),
            (
                vec![
                    c(b.x, a.y, a.z),
                    c(b.x, b.y, a.z),
                    c(b.x, b.y, b.z),
                    c(b.x, a.y, b.z),
                ],
                DVec3::X,
                b.x,
            ),
        ];
        ConvexPolyhedron {
            faces: faces
                .into_iter()
                .map(|(verts, normal, offset)| Face {
                    verts,
                    normal,
                    offset,
                    tag,
                })
                .collect(),
        }
    }

    /// Convex polyhedron from the outward planes of a convex set of points given as its faces:
    /// used in tests to build tetrahedra and prisms. `faces` index into `pts`, CCW from outside.
    pub fn from_faces(pts: &[DVec3], faces: &[Vec<usize>]) -> Self {
        let faces = faces
            .iter()
            .map(|f| {
                let verts: Vec<DVec3> = f.iter().map(|&i| pts[i]).collect();
                let normal = polygon_area_vector(&verts).normalize();
                let offset = normal.dot(verts[0]);
                Face {
                    verts,
                    normal,
                    offset,
                    tag: FaceTag::Other,
                }
            })
            .collect();
        ConvexPolyhedron { faces }
    }

    /// Distinct vertices (faces share vertices; duplicates within `tol` merged).
    pub fn vertices(&self) -> Vec<DVec3> {
        let tol = 1e-9 * self.extent().max(1e-300);
        let mut out: Vec<DVec3> = Vec::new();
        for f in &self.faces {
            for &v in &f.verts {
                if !out.iter().any(|w| (*w - v).abs().max_element() <= tol) {
                    out.push(v);
                }
            }
        }
        out
    }

    /// Bounding box `(lo, hi)`.
    pub fn aabb(&self) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for f in &self.faces {
            for &v in &f.verts {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        (lo, hi)
    }

    /// Largest side of the bounding box (0 for an empty polyhedron).
    pub fn extent(&self) -> f64 {
        if self.faces.is_empty() {
            return 0.0;
        }
        let (lo, hi) = self.aabb();
        (hi - lo).max_element()
    }

    /// Fewer than four faces: no volume.
    pub fn is_empty(&self) -> bool {
        self.faces.len() < 4
    }

    /// Keep the part with `n . x <= d` (n unit). New cap face gets `tag`. Returns `None` when
    /// nothing (of positive volume) is left. `tol` is the distance below which a vertex counts
    /// as lying on the plane; pass a small multiple of the polyhedron size.
    pub fn clip(&self, n: DVec3, d: f64, tag: FaceTag, tol: f64) -> Option<ConvexPolyhedron> {
        let mut any_out = false;
        let mut any_in = false;
        for f in &self.faces {
            for &v in &f.verts {
                let s = n.dot(v) - d;
                if s > tol {
                    any_out = true;
                }
                if s < -tol {
                    any_in = true;
                }
            }
        }
        if !any_out {
            return Some(self.clone());
        }
        if !any_in {
            return None;
        }
        let mut faces = Vec::with_capacity(self.faces.len() + 1);
        let mut cap: Vec<DVec3> = Vec::new();
        let mut out: Vec<DVec3> = Vec::with_capacity(16);
        for f in &self.faces {
            out.clear();
            let m = f.verts.len();
            for i in 0..m {
                let a = f.verts[i];
                let b = f.verts[(i + 1) % m];
                let da = n.dot(a) - d;
                let db = n.dot(b) - d;
                if da <= tol {
                    out.push(a);
                    if da.abs() <= tol {
                        cap.push(a);
                    }
                }
                if (da < -tol && db > tol) || (da > tol && db < -tol) {
                    let t = da / (da - db);
                    let p = a + (b - a) * t;
                    out.push(p);
                    cap.push(p);
                }
            }
            // Drop consecutive duplicates created by on-plane vertices.
            let mut poly: Vec<DVec3> = Vec::with_capacity(out.len());
            for &p in out.iter() {
                if poly.last().is_none_or(|q: &DVec3| (*q - p).length() > tol) {
                    poly.push(p);
                }
            }
            while poly.len() > 1 && (poly[0] - *poly.last().unwrap()).length() <= tol {
                poly.pop();
            }
            if poly.len() >= 3 && polygon_area_vector(&poly).length() > tol * tol {
                faces.push(Face {
                    verts: poly,
                    normal: f.normal,
                    offset: f.offset,
                    tag: f.tag,
                });
            }
        }
        if cap.len() >= 3 {
            let (u, v) = plane_basis(n);
            let pts: Vec<(f64, f64, usize)> = cap
                .iter()
                .enumerate()
                .map(|(i, p)| (p.dot(u), p.dot(v), i))
                .collect();
            let hull = convex_hull_2d(pts, tol);
            if hull.len() >= 3 {
                // The hull is CCW in (u, v), i.e. CCW around n = u x v: outward for the cap.
                let verts: Vec<DVec3> = hull.iter().map(|&i| cap[i]).collect();
                if polygon_area_vector(&verts).length() > tol * tol {
                    faces.push(Face {
                        verts,
                        normal: n,
                        offset: d,
                        tag,
                    });
                }
            }
        }
        // No volume test here (it would cost a full mass-properties pass per clip in the
        // contact loop); callers that need a positive volume check it once at the end.
        if faces.len() < 4 {
            return None;
        }
        Some(ConvexPolyhedron { faces })
    }

    /// Exact volume, centroid and covariance by a tetrahedral fan from an interior reference
    /// point (canonical tetrahedron moments, e.g. Tonon 2004); the reference point near the
    /// centre keeps rounding small.
    pub fn mass_props(&self) -> MassProps {
        let mut r = DVec3::ZERO;
        let mut cnt = 0.0;
        for f in &self.faces {
            for &v in &f.verts {
                r += v;
                cnt += 1.0;
            }
        }
        if cnt == 0.0 {
            return MassProps {
                volume_m3: 0.0,
                centroid_m: DVec3::ZERO,
                covariance_m5: DMat3::ZERO,
            };
        }
        r /= cnt;
        let mut vol = 0.0;
        let mut first = DVec3::ZERO;
        let mut second = DMat3::ZERO;
        for f in &self.faces {
            let p = &f.verts;
            for i in 1..p.len().saturating_sub(1) {
                let a = p[0] - r;
                let b = p[i] - r;
                let c = p[i + 1] - r;
                let det = a.dot(b.cross(c));
                let v = det / 6.0;
                vol += v;
                let s = a + b + c;
                first += v * s / 4.0;
                let outer = |x: DVec3| DMat3::from_cols(x * x.x, x * x.y, x * x.z);
                second += (outer(a) + outer(b) + outer(c) + outer(s)) * (det / 120.0);
            }
        }
        if vol <= 0.0 {
            return MassProps {
                volume_m3: vol,
                centroid_m: r,
                covariance_m5: DMat3::ZERO,
            };
        }
        let cl = first / vol;
        let outer = |x: DVec3| DMat3::from_cols(x * x.x, x * x.y, x * x.z);
        let cov = second - outer(cl) * vol;
        MassProps {
            volume_m3: vol,
            centroid_m: cl + r,
            covariance_m5: cov,
        }
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| polygon_area_vector(&f.verts).length())
            .sum()
    }

    /// Apply `x -> rot * x + t` to every vertex and plane.
    pub fn transformed(&self, rot: DMat3, t: DVec3) -> ConvexPolyhedron {
        ConvexPolyhedron {
            faces: self
                .faces
                .iter()
                .map(|f| {
                    let verts: Vec<DVec3> = f.verts.iter().map(|&v| rot * v + t).collect();
                    let normal = rot * f.normal;
                    let offset = normal.dot(verts[0]);
                    Face {
                        verts,
                        normal,
                        offset,
                        tag: f.tag,
                    }
                })
                .collect(),
        }
    }

    /// [`transformed`](Self::transformed) into `out`, which must have this polyhedron's face
    /// and vertex structure (a clone of it, transformed any number of times): no allocation,
    /// for the per-step world shapes of the blocks.
    pub fn transform_into(&self, rot: DMat3, t: DVec3, out: &mut ConvexPolyhedron) {
        debug_assert_eq!(self.faces.len(), out.faces.len());
        for (f, o) in self.faces.iter().zip(out.faces.iter_mut()) {
            for (v, w) in f.verts.iter().zip(o.verts.iter_mut()) {
                *w = rot * *v + t;
            }
            o.normal = rot * f.normal;
            o.offset = o.normal.dot(o.verts[0]);
        }
    }

    /// Largest distance from `c` to a vertex (radius of the ball about `c` enclosing the block).
    pub fn radius_about(&self, c: DVec3) -> f64 {
        self.faces
            .iter()
            .flat_map(|f| f.verts.iter())
            .map(|v| (*v - c).length())
            .fold(0.0, f64::max)
    }
}

/// Intersection of two convex coplanar polygons (`a` and `b` both listed CCW around `n`):
/// `b` clipped by the edge lines of `a` (Sutherland–Hodgman). Returns the overlap polygon.
pub fn intersect_coplanar(a: &[DVec3], b: &[DVec3], n: DVec3, tol: f64) -> Vec<DVec3> {
    let mut poly: Vec<DVec3> = b.to_vec();
    let m = a.len();
    for i in 0..m {
        if poly.len() < 3 {
            return Vec::new();
        }
        let p0 = a[i];
        let p1 = a[(i + 1) % m];
        // Inward normal of edge p0->p1 for a CCW polygon around n.
        let e = p1 - p0;
        let inward = n.cross(e);
        let len = inward.length();
        if len == 0.0 {
            continue;
        }
        let inward = inward / len;
        let mut out = Vec::with_capacity(poly.len() + 2);
        let k = poly.len();
        for j in 0..k {
            let q0 = poly[j];
            let q1 = poly[(j + 1) % k];
            let d0 = (q0 - p0).dot(inward);
            let d1 = (q1 - p0).dot(inward);
            if d0 >= -tol {
                out.push(q0);
            }
            if (d0 < -tol && d1 > tol) || (d0 > tol && d1 < -tol) {
                out.push(q0 + (q1 - q0) * (d0 / (d0 - d1)));
            }
        }
        poly = out;
    }
    let mut clean: Vec<DVec3> = Vec::with_capacity(poly.len());
    for p in poly {
        if clean.last().is_none_or(|q: &DVec3| (*q - p).length() > tol) {
            clean.push(p);
        }
    }
    while clean.len() > 1 && (clean[0] - *clean.last().unwrap()).length() <= tol {
        clean.pop();
    }
    if clean.len() < 3 {
        return Vec::new();
    }
    clean
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube() -> ConvexPolyhedron {
        ConvexPolyhedron::from_box(DVec3::ZERO, DVec3::ONE, FaceTag::Box)
    }

    #[test]
    fn cube_mass_props_exact() {
        let m = ConvexPolyhedron::from_box(DVec3::ZERO, DVec3::new(1.0, 2.0, 3.0), FaceTag::Box)
            .mass_props();
        assert!((m.volume_m3 - 6.0).abs() < 1e-12);
        assert!((m.centroid_m - DVec3::new(0.5, 1.0, 1.5)).length() < 1e-12);
        // ∫ x'^2 dV for a box = V a^2 / 12.
        assert!((m.covariance_m5.x_axis.x - 6.0 / 12.0).abs() < 1e-12);
        assert!((m.covariance_m5.y_axis.y - 6.0 * 4.0 / 12.0).abs() < 1e-12);
        assert!((m.covariance_m5.z_axis.z - 6.0 * 9.0 / 12.0).abs() < 1e-12);
        assert!(m.covariance_m5.x_axis.y.abs() < 1e-12);
        let i = m.inertia(1.0);
        // I_zz of a box = m (a^2 + b^2) / 12.
        assert!((i.z_axis.z - 6.0 * (1.0 + 4.0) / 12.0).abs() < 1e-12);
    }

    #[test]
    fn tetra_mass_props() {
        let pts = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z];
        let t = ConvexPolyhedron::from_faces(
            &pts,
            &[vec![0, 2, 1], vec![0, 1, 3], vec![0, 3, 2], vec![1, 2, 3]],
        );
        let m = t.mass_props();
        assert!((m.volume_m3 - 1.0 / 6.0).abs() < 1e-14);
        assert!((m.centroid_m - DVec3::splat(0.25)).length() < 1e-14);
        // ∫ x^2 dV over the unit tetrahedron = 1/60; about the centroid: 1/60 - V/16 = 1/160.
        assert!((m.covariance_m5.x_axis.x - 1.0 / 160.0).abs() < 1e-14);
        // ∫ x y dV = 1/120; about the centroid: 1/120 - V/16 = -1/480.
        assert!((m.covariance_m5.x_axis.y + 1.0 / 480.0).abs() < 1e-14);
    }

    #[test]
    fn clip_cube_diagonal_halves() {
        let c = unit_cube();
        let n = DVec3::new(1.0, 1.0, 1.0).normalize();
        let d = n.dot(DVec3::splat(0.5));
        let a = c.clip(n, d, FaceTag::Other, 1e-12).unwrap();
        let b = c.clip(-n, -d, FaceTag::Other, 1e-12).unwrap();
        assert!((a.mass_props().volume_m3 - 0.5).abs() < 1e-12);
        assert!((b.mass_props().volume_m3 - 0.5).abs() < 1e-12);
        // The cap is a regular hexagon of side sqrt(2)/2: area 3 sqrt(3)/4.
        let cap = a.faces.iter().find(|f| f.tag == FaceTag::Other).unwrap();
        assert_eq!(cap.verts.len(), 6);
        let area = polygon_area_vector(&cap.verts).length();
        assert!((area - 3.0 * 3f64.sqrt() / 4.0).abs() < 1e-12);
        assert!(
            polygon_area_vector(&cap.verts).dot(n) > 0.0,
            "cap must face outward"
        );
        // Corner cut: tetrahedron of volume 1/6 * (0.5)^3.
        let e = c.clip(n, 0.5 / 3f64.sqrt(), FaceTag::Other, 1e-12).unwrap();
        assert!((e.mass_props().volume_m3 - 0.125 / 6.0).abs() < 1e-14);
        assert_eq!(e.faces.len(), 4);
    }

    #[test]
    fn clip_through_vertices_and_outside() {
        let c = unit_cube();
        // Plane x + y = 1 passes through two edges exactly: prism halves.
        let n = DVec3::new(1.0, 1.0, 0.0).normalize();
        let a = c
            .clip(n, n.dot(DVec3::new(1.0, 0.0, 0.0)), FaceTag::Other, 1e-12)
            .unwrap();
        assert!((a.mass_props().volume_m3 - 0.5).abs() < 1e-12);
        assert_eq!(a.faces.len(), 5);
        assert!(c.clip(DVec3::X, -0.1, FaceTag::Other, 1e-12).is_none());
        let same = c.clip(DVec3::X, 1.0, FaceTag::Other, 1e-12).unwrap();
        assert_eq!(same.faces.len(), 6);
    }

    #[test]
    fn polygon_moments_of_rectangle() {
        let p = vec![
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(2.0, 1.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        ];
        let (a, c) = polygon_area_centroid(&p);
        assert!((a - 2.0).abs() < 1e-14);
        let (iuu, ivv, iuv) = polygon_second_moments(&p, c, DVec3::X, DVec3::Y);
        // b h^3 / 12 about the x axis, h b^3 / 12 about y.
        assert!((iuu - 2.0 / 12.0).abs() < 1e-14);
        assert!((ivv - 8.0 / 12.0).abs() < 1e-14);
        assert!(iuv.abs() < 1e-14);
        // Clockwise listing gives the same moments.
        let mut q = p.clone();
        q.reverse();
        let (iuu2, ivv2, _) = polygon_second_moments(&q, c, DVec3::X, DVec3::Y);
        assert!((iuu2 - iuu).abs() < 1e-14 && (ivv2 - ivv).abs() < 1e-14);
    }

    #[test]
    fn coplanar_intersection_of_squares() {
        let sq = |o: f64| {
            vec![
                DVec3::new(o, o, 0.0),
                DVec3::new(o + 1.0, o, 0.0),
                DVec3::new(o + 1.0, o + 1.0, 0.0),
                DVec3::new(o, o + 1.0, 0.0),
            ]
        };
        let i = intersect_coplanar(&sq(0.0), &sq(0.5), DVec3::Z, 1e-12);
        let (a, c) = polygon_area_centroid(&i);
        assert!((a - 0.25).abs() < 1e-14);
        assert!((c - DVec3::new(0.75, 0.75, 0.0)).length() < 1e-14);
        assert!(intersect_coplanar(&sq(0.0), &sq(2.0), DVec3::Z, 1e-12).is_empty());
    }
}
