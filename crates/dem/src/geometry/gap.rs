//! Distance between two convex polyhedra and the feature along which they touch.
//!
//! Used at model build time for bonds on edge and vertex contacts (`Params::bond_gap_ratio`,
//! PFC's `bond gap`). The blocks of a tessellation do not interpenetrate, so the distance of two
//! of them is the smallest of the vertex-to-polyhedron distances (each way) and the
//! edge-to-edge distances; each of those that is within the tolerance contributes the midpoint
//! of its closest-point pair to the touching feature (a segment along a shared edge, a point at
//! a shared vertex or at crossing edges).

use crate::geometry::polyhedron::ConvexPolyhedron;
use glam::DVec3;

/// Where two polyhedra touch: their distance and the midpoints of the closest-point pairs that
/// are within the tolerance (at least one).
#[derive(Clone, Debug)]
pub struct Touch {
    /// Euclidean distance (0 when they overlap).
    pub gap_m: f64,
    /// Midpoints of the closest-point pairs within the tolerance.
    pub points: Vec<DVec3>,
}

impl Touch {
    /// The midpoint of the touching feature: halfway between its two points farthest apart
    /// (the middle of a touching segment, the point itself for a vertex contact).
    pub fn midpoint(&self) -> DVec3 {
        let mut best = (0.0, self.points[0], self.points[0]);
        for (i, &p) in self.points.iter().enumerate() {
            for &q in &self.points[i + 1..] {
                let d = (p - q).length_squared();
                if d > best.0 {
                    best = (d, p, q);
                }
            }
        }
        0.5 * (best.1 + best.2)
    }
}

/// Closest point of the segment `[p, q]` to `x`.
fn closest_on_segment(x: DVec3, p: DVec3, q: DVec3) -> DVec3 {
    let d = q - p;
    let l2 = d.length_squared();
    if !(l2 > 0.0) {
        return p;
    }
    p + d * ((x - p).dot(d) / l2).clamp(0.0, 1.0)
}

/// Closest point of the convex polyhedron `b` to `x` (x itself when it is inside).
pub fn closest_point(x: DVec3, b: &ConvexPolyhedron) -> DVec3 {
    let mut best: Option<(f64, DVec3)> = None;
    for f in &b.faces {
        let h = f.normal.dot(x) - f.offset;
        if h <= 0.0 {
            continue;
        }
        // Outside this face's plane: the closest point of the face polygon.
        let y = x - f.normal * h;
        let m = f.verts.len();
        let inside = (0..m).all(|i| {
            let (a, c) = (f.verts[i], f.verts[(i + 1) % m]);
            (c - a).cross(y - a).dot(f.normal) >= 0.0
        });
        let c = if inside {
            y
        } else {
            (0..m)
                .map(|i| closest_on_segment(x, f.verts[i], f.verts[(i + 1) % m]))
                .min_by(|u, v| {
                    (*u - x)
                        .length_squared()
                        .total_cmp(&(*v - x).length_squared())
                })
                .unwrap_or(y)
        };
        let d = (c - x).length_squared();
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, c));
        }
    }
    best.map_or(x, |(_, c)| c)
}

/// Closest points `(on [p1, q1], on [p2, q2])` of two segments (Ericson, Real-Time Collision
/// Detection, 5.1.9).
fn segment_segment(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> (DVec3, DVec3) {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.length_squared(), d2.length_squared(), d2.dot(r));
    if !(a > 0.0) || !(e > 0.0) {
        if !(a > 0.0) {
            return (p1, closest_on_segment(p1, p2, q2));
        }
        return (closest_on_segment(p2, p1, q1), p2);
    }
    let c = d1.dot(r);
    let b = d1.dot(d2);
    let den = a * e - b * b;
    let mut s = if den > 1e-14 * a * e {
        ((b * f - c * e) / den).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (p1 + d1 * s, p2 + d2 * t)
}

/// Edges of `a` (from its face loops; each shared edge appears once per face) that may come
/// within `tol` of `b`: no face plane of `b` has both end points beyond `tol`.
fn edges_near(a: &ConvexPolyhedron, b: &ConvexPolyhedron, tol: f64) -> Vec<(DVec3, DVec3)> {
    let mut out = Vec::new();
    for f in &a.faces {
        let m = f.verts.len();
        for i in 0..m {
            let (p, q) = (f.verts[i], f.verts[(i + 1) % m]);
            let far = b
                .faces
                .iter()
                .any(|g| (g.normal.dot(p) - g.offset).min(g.normal.dot(q) - g.offset) > tol);
            if !far {
                out.push((p, q));
            }
        }
    }
    out
}

/// Distance of convex polyhedra `a` and `b` that do not interpenetrate (tessellation blocks)
/// and, when it is at most `tol`, where they touch; `None` when they are farther apart.
///
/// # Examples
///
/// Two unit cubes that meet along the edge x = y = 1 touch along that edge, whose midpoint is
/// (1, 1, 0.5):
///
/// ```
/// use glam::DVec3;
/// use grainbreak_dem::geometry::gap::touch;
/// use grainbreak_dem::geometry::polyhedron::{ConvexPolyhedron, FaceTag};
///
/// let a = ConvexPolyhedron::from_box(DVec3::ZERO, DVec3::ONE, FaceTag::Other);
/// let c = ConvexPolyhedron::from_box(DVec3::new(1.0, 1.0, 0.0), DVec3::new(2.0, 2.0, 1.0), FaceTag::Other);
/// let t = touch(&a, &c, 1e-9).unwrap();
/// assert!(t.gap_m < 1e-12);
/// assert!((t.midpoint() - DVec3::new(1.0, 1.0, 0.5)).length() < 1e-12);
/// ```
pub fn touch(a: &ConvexPolyhedron, b: &ConvexPolyhedron, tol: f64) -> Option<Touch> {
    let mut gap = f64::INFINITY;
    let mut points = Vec::new();
    let mut consider = |u: DVec3, v: DVec3| {
        let d = (u - v).length();
        gap = gap.min(d);
        if d <= tol {
            points.push(0.5 * (u + v));
        }
    };
    for (x, y) in [(a, b), (b, a)] {
        for v in x.vertices() {
            consider(v, closest_point(v, y));
        }
    }
    let ea = edges_near(a, b, tol);
    let eb = edges_near(b, a, tol);
    for &(p1, q1) in &ea {
        for &(p2, q2) in &eb {
            let (u, v) = segment_segment(p1, q1, p2, q2);
            consider(u, v);
        }
    }
    if points.is_empty() {
        return None;
    }
    Some(Touch { gap_m: gap, points })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::polyhedron::FaceTag;
    use glam::DMat3;

    fn cube(lo: DVec3) -> ConvexPolyhedron {
        ConvexPolyhedron::from_box(lo, lo + DVec3::ONE, FaceTag::Other)
    }

    #[test]
    fn edge_vertex_and_face_contacts_of_unit_cubes() {
        let a = cube(DVec3::ZERO);
        // Along the edge x = y = 1: the touching segment is that edge, midpoint z = 0.5.
        let t = touch(&a, &cube(DVec3::new(1.0, 1.0, 0.0)), 1e-9).unwrap();
        assert!(t.gap_m < 1e-15);
        assert!((t.midpoint() - DVec3::new(1.0, 1.0, 0.5)).length() < 1e-12);
        // Half the edge: the second cube spans z in [0.5, 1.5].
        let t = touch(&a, &cube(DVec3::new(1.0, 1.0, 0.5)), 1e-9).unwrap();
        assert!((t.midpoint() - DVec3::new(1.0, 1.0, 0.75)).length() < 1e-12);
        // At the vertex (1, 1, 1) only.
        let t = touch(&a, &cube(DVec3::ONE), 1e-9).unwrap();
        assert!(t.gap_m < 1e-15);
        assert!((t.midpoint() - DVec3::ONE).length() < 1e-12);
        // Sharing a face: the touching set spans the face, its midpoint is on it.
        let t = touch(&a, &cube(DVec3::X), 1e-9).unwrap();
        assert!((t.midpoint().x - 1.0).abs() < 1e-12);
        // Apart by 0.01 across the edge: no touch within 1e-3, a gap of 0.01 within 0.02.
        let c = cube(DVec3::new(1.01, 1.0, 0.0));
        assert!(touch(&a, &c, 1e-3).is_none());
        let t = touch(&a, &c, 0.02).unwrap();
        assert!((t.gap_m - 0.01).abs() < 1e-12, "{}", t.gap_m);
        assert!((t.midpoint() - DVec3::new(1.005, 1.0, 0.5)).length() < 1e-12);
        // Far apart.
        assert!(touch(&a, &cube(DVec3::splat(3.0)), 0.1).is_none());
    }

    #[test]
    fn edge_lying_on_a_tilted_face() {
        // B: the unit cube turned 45 degrees about x and moved so that its face y' = 0 holds
        // A's top edge (x, 1, 1) for x in [0.5, 1]; B's edge x = 0.5 crosses A's edge there.
        let s = 0.5f64.sqrt();
        let r = DMat3::from_rotation_x(std::f64::consts::FRAC_PI_4);
        let b = cube(DVec3::ZERO).transformed(r, DVec3::new(0.5, 1.0 + 0.5 * s, 1.0 - 0.5 * s));
        let t = touch(&cube(DVec3::ZERO), &b, 1e-9).unwrap();
        assert!(t.gap_m < 1e-12);
        assert!(
            (t.midpoint() - DVec3::new(0.75, 1.0, 1.0)).length() < 1e-9,
            "{:?}",
            t.midpoint()
        );
    }
}
