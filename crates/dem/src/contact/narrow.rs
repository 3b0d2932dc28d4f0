//! Narrow phase for convex blocks and platens.
//!
//! GJK/EPA is known to fail on face-to-face configurations (parry #378, #157; FCL #493), the
//! normal case between Voronoi blocks, so the contact is computed from the exact overlap:
//!
//! 1. separating axes on the face normals of both blocks: a positive gap on any of them means
//!    no contact (and is a lower bound of the distance, used by the Verlet list);
//! 2. otherwise the overlap polyhedron `P = A ∩ B` is computed exactly by clipping B with A's
//!    planes (empty: separated along an edge-edge axis);
//! 3. the contact normal `n` is the face normal of least penetration (the reference face of
//!    polygon-clipping contact), the contact area the projection of P on the contact plane,
//!    `S = 1/2 sum_f |a_f . n|` over the faces of P (area vectors `a_f`; exact for a convex
//!    polyhedron), the overlap depth `V(P) / S` (the mean thickness of P along `n`), capped by
//!    the separating-axis penetration along `n`, and the contact point the centroid of P.
//!
//! Why the projection of all of P and the cap. `V(P)` over the projected area of P's faces on
//! A's boundary only equals the mean thickness when P is bounded on the `+n` side by A's faces
//! alone (face-face, edge-face and vertex-face contacts), but a sliver P at an edge of B,
//! bounded on that side mostly by B's faces, has almost no such area, and the depth then
//! explodes (the energy blow-up that showed it: docs/decisions.md, "Measurements behind code choices"). The mean thickness `V / S` can never exceed the extent of P along `n`, and that
//! extent is at most the separating-axis penetration (P lies between A's reference plane and
//! the deepest vertex of B beyond it), so the cap only guards rounding.
//!
//! For two faces in contact P is a thin slab, so `n` is the face normal, the point is the
//! centroid of the overlap polygon and the depth is the interpenetration: the polygon-clipping
//! answer, and edge-face or vertex-face contacts need no special case (the depth is the mean depth
//! of the overlap volume, as in volume-based polyhedral contact, Feng 2021).

use crate::geometry::polyhedron::{
    polygon_area_centroid, polygon_area_vector, ConvexPolyhedron, FaceTag,
};
use glam::DVec3;

/// Contact geometry between two bodies or a body and a platen.
#[derive(Clone, Copy, Debug)]
pub struct ContactGeom {
    /// Unit normal from A to B (for a platen: from the platen into the block, i.e. the
    /// direction of the force on the block).
    pub normal: DVec3,
    /// Contact point: the centroid of the overlap (m).
    pub point: DVec3,
    /// Overlap depth (m), > 0.
    pub overlap_m: f64,
    /// Area of the overlap's section normal to `normal` (m²).
    pub area_m2: f64,
    /// Volume of the overlap (m³).
    pub volume_m3: f64,
}

/// Largest gap along the face normals of `a` and `b` (positive: separated at least by it).
pub fn sat_separation(a: &ConvexPolyhedron, b: &ConvexPolyhedron) -> f64 {
    sat_axis(a, &a.vertices(), b, &b.vertices()).0
}

/// Separating-axis test on the face normals: the largest gap and its axis oriented from A to
/// B. With a negative gap (overlap) the axis is the face normal of least penetration, the
/// reference face of polygon-clipping contact. `av`, `bv` are the distinct vertices.
pub fn sat_axis(
    a: &ConvexPolyhedron,
    av: &[DVec3],
    b: &ConvexPolyhedron,
    bv: &[DVec3],
) -> (f64, DVec3) {
    let (gap, axis, _) = sat_reference(a, av, b, bv);
    (gap, axis)
}

/// [`sat_axis`] and where its axis comes from: `(true, i)` for face `i` of `a`, `(false, i)`
/// for face `i` of `b`.
fn sat_reference(
    a: &ConvexPolyhedron,
    av: &[DVec3],
    b: &ConvexPolyhedron,
    bv: &[DVec3],
) -> (f64, DVec3, (bool, usize)) {
    let mut best = (f64::NEG_INFINITY, DVec3::Z, (true, 0));
    for (x, yv, sign, from_a) in [(a, bv, 1.0, true), (b, av, -1.0, false)] {
        let mins = face_minima(x, yv);
        for (i, (f, &m)) in x.faces.iter().zip(&mins).enumerate() {
            if m - f.offset > best.0 {
                best = (m - f.offset, f.normal * sign, (from_a, i));
            }
        }
    }
    best
}

/// `min_v n_f . v` for every face `f` of `x` over the points `yv` (glam's dot, so the values
/// are those of a scalar loop; a minimum of finite values does not depend on the order).
fn face_minima(x: &ConvexPolyhedron, yv: &[DVec3]) -> Vec<f64> {
    #[cfg(target_arch = "x86_64")]
    if !yv.is_empty() && yv.len() <= 64 && crate::cpu::Avx2::detect().is_some() {
        // SAFETY: the token says the CPU has AVX2 (crate::cpu).
        return unsafe { face_minima_avx2(x, yv) };
    }
    x.faces
        .iter()
        .map(|f| {
            yv.iter()
                .fold(f64::INFINITY, |m, v| m.min(f.normal.dot(*v)))
        })
        .collect()
}

/// [`face_minima`] four points at a time (at most 64 points, at least one).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn face_minima_avx2(x: &ConvexPolyhedron, yv: &[DVec3]) -> Vec<f64> {
    use core::arch::x86_64::*;
    // The points by coordinate, padded to a multiple of 4 with the last point (the minimum
    // is unchanged by repeating a point).
    let n4 = yv.len().div_ceil(4) * 4;
    let mut c = [[0.0f64; 64]; 3];
    for k in 0..n4 {
        let v = yv[k.min(yv.len() - 1)];
        (c[0][k], c[1][k], c[2][k]) = (v.x, v.y, v.z);
    }
    x.faces
        .iter()
        .map(|f| {
            let (nx, ny, nz) = (
                _mm256_set1_pd(f.normal.x),
                _mm256_set1_pd(f.normal.y),
                _mm256_set1_pd(f.normal.z),
            );
            let mut m = _mm256_set1_pd(f64::INFINITY);
            for k in (0..n4).step_by(4) {
                let px = _mm256_loadu_pd(c[0].as_ptr().add(k));
                let py = _mm256_loadu_pd(c[1].as_ptr().add(k));
                let pz = _mm256_loadu_pd(c[2].as_ptr().add(k));
                // glam's dot: (x x' + y y') + z z'.
                let d = _mm256_add_pd(
                    _mm256_add_pd(_mm256_mul_pd(nx, px), _mm256_mul_pd(ny, py)),
                    _mm256_mul_pd(nz, pz),
                );
                m = _mm256_min_pd(m, d);
            }
            let mut o = [0.0; 4];
            _mm256_storeu_pd(o.as_mut_ptr(), m);
            o[0].min(o[1]).min(o[2].min(o[3]))
        })
        .collect()
}

/// Contact between convex polyhedra `a` and `b` in world coordinates (see module docs).
pub fn convex_convex(a: &ConvexPolyhedron, b: &ConvexPolyhedron) -> Option<ContactGeom> {
    contact_or_gap(a, &a.vertices(), b, &b.vertices()).touching()
}

/// Whether two blocks overlap: the contact geometry, or a lower bound of the gap between
/// them (a normal outcome of the narrow phase, not an error).
#[derive(Clone, Copy, Debug)]
pub enum Proximity {
    /// The bodies overlap.
    Touching(ContactGeom),
    /// The bodies are apart.
    Apart {
        /// A lower bound of the gap between them (m).
        gap_m: f64,
    },
}

impl Proximity {
    /// The contact geometry when the blocks overlap.
    pub fn touching(self) -> Option<ContactGeom> {
        match self {
            Proximity::Touching(g) => Some(g),
            Proximity::Apart { .. } => None,
        }
    }
}

/// Like [`convex_convex`] with the distinct vertices given; when there is no contact returns a
/// lower bound of the gap (0 when only the exact intersection proved separation, or when the
/// bodies merely touch: overlaps below 1e-9 of the body size carry no force worth computing).
pub fn contact_or_gap(
    a: &ConvexPolyhedron,
    av: &[DVec3],
    b: &ConvexPolyhedron,
    bv: &[DVec3],
) -> Proximity {
    let (gap, axis, (from_a, reference)) = sat_reference(a, av, b, bv);
    if gap >= 0.0 {
        return Proximity::Apart { gap_m: gap };
    }
    let size = a.extent().max(b.extent());
    if gap > -1e-9 * size {
        return Proximity::Apart { gap_m: 0.0 };
    }
    let tol = 1e-12 * size;
    // P = A ∩ B: the block that owns the reference face clips the other, the reference plane
    // first. That cut leaves the thin slab of the overlap, so most of the remaining planes no
    // longer cut anything and the others cut a small polyhedron (the order's cost: see docs/decisions.md, "Measurements behind code choices").
    let (cutter, mut p) = if from_a {
        (a, b.clone())
    } else {
        (b, a.clone())
    };
    let order =
        std::iter::once(reference).chain((0..cutter.faces.len()).filter(|&i| i != reference));
    for i in order {
        let f = &cutter.faces[i];
        let out = p
            .faces
            .iter()
            .flat_map(|g| g.verts.iter())
            .any(|v| f.normal.dot(*v) - f.offset > tol);
        if out {
            // Clipped to nothing: only the exact intersection proved the separation.
            match p.clip(f.normal, f.offset, FaceTag::Probe, tol) {
                Some(q) => p = q,
                None => return Proximity::Apart { gap_m: 0.0 },
            }
        }
    }
    let mp = p.mass_props();
    // Projected area of the overlap polyhedron on the contact plane (see module docs).
    let mut s = 0.0;
    for f in &p.faces {
        s += polygon_area_vector(&f.verts).dot(axis).abs();
    }
    s *= 0.5;
    // Also rejects NaN from a degenerate clip.
    if !(s > 0.0 && mp.volume_m3 > 0.0) {
        return Proximity::Apart { gap_m: 0.0 };
    }
    Proximity::Touching(ContactGeom {
        normal: axis,
        point: mp.centroid_m,
        overlap_m: (mp.volume_m3 / s).min(-gap),
        area_m2: s,
        volume_m3: mp.volume_m3,
    })
}

/// Contact of a block with a rigid half-space `{x : n . x >= d}` (n unit, pointing into the
/// platen). The normal returned is `-n` (the force direction on the block); the point is the
/// centroid of the cross-section of the block with the platen plane.
pub fn half_space(poly: &ConvexPolyhedron, n: DVec3, d: f64) -> Option<ContactGeom> {
    let mut maxv = f64::NEG_INFINITY;
    for f in &poly.faces {
        for v in &f.verts {
            maxv = maxv.max(n.dot(*v));
        }
    }
    if maxv <= d {
        return None;
    }
    let tol = 1e-12 * poly.extent();
    let p = poly.clip(-n, -d, FaceTag::Probe, tol)?;
    let cap = p.faces.iter().find(|f| f.tag == FaceTag::Probe)?;
    let (area, c) = polygon_area_centroid(&cap.verts);
    let mp = p.mass_props();
    if !(area > 0.0) {
        return None;
    }
    // V / area is the mean depth when the block narrows beyond the platen plane (always, for a
    // shallow contact); the cap by the deepest vertex's penetration keeps it bounded otherwise.
    Some(ContactGeom {
        normal: -n,
        point: c,
        overlap_m: (mp.volume_m3 / area).min(maxv - d),
        area_m2: area,
        volume_m3: mp.volume_m3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vector face minima equal the scalar loop on random points (1 to 64 of them).
    #[test]
    fn face_minima_match_the_scalar_loop() {
        let cube =
            ConvexPolyhedron::from_box(DVec3::splat(-1.0), DVec3::splat(1.0), FaceTag::Probe);
        let mut seed = 1u64;
        let mut r = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for n in 1..=64 {
            let pts: Vec<DVec3> = (0..n).map(|_| DVec3::new(r(), r(), r()) * 3.0).collect();
            let want: Vec<f64> = cube
                .faces
                .iter()
                .map(|f| {
                    pts.iter()
                        .fold(f64::INFINITY, |m, v| m.min(f.normal.dot(*v)))
                })
                .collect();
            let got = face_minima(&cube, &pts);
            assert_eq!(got.len(), 6);
            for (a, b) in want.iter().zip(&got) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n} points");
            }
        }
    }
    use glam::DMat3;

    fn cube(c: DVec3, h: f64) -> ConvexPolyhedron {
        ConvexPolyhedron::from_box(c - DVec3::splat(h), c + DVec3::splat(h), FaceTag::Other)
    }

    #[test]
    fn face_to_face_contact() {
        // Two unit cubes overlapping by 0.01 along x, offset by 0.3 in y: overlap polygon
        // 0.7 x 1 centred at y = 0.15.
        let a = cube(DVec3::ZERO, 0.5);
        let b = cube(DVec3::new(0.99, 0.3, 0.0), 0.5);
        let c = convex_convex(&a, &b).unwrap();
        assert!((c.normal - DVec3::X).length() < 1e-12, "{:?}", c.normal);
        assert!((c.overlap_m - 0.01).abs() < 1e-12);
        assert!((c.area_m2 - 0.7).abs() < 1e-12);
        assert!((c.point - DVec3::new(0.495, 0.15, 0.0)).length() < 1e-12);
        // Reversed roles flip the normal.
        let c2 = convex_convex(&b, &a).unwrap();
        assert!((c2.normal + DVec3::X).length() < 1e-12);
        // Exactly touching and separated: no contact.
        assert!(convex_convex(&a, &cube(DVec3::new(1.0, 0.3, 0.0), 0.5)).is_none());
        assert!(convex_convex(&a, &cube(DVec3::new(1.2, 0.0, 0.0), 0.5)).is_none());
    }

    #[test]
    fn tilted_face_contact_and_edge_separation() {
        // B rotated about the contact normal: still a face-face contact along x.
        let a = cube(DVec3::ZERO, 0.5);
        let rot = DMat3::from_axis_angle(DVec3::X, 0.4);
        let b = cube(DVec3::ZERO, 0.5).transformed(rot, DVec3::new(0.98, 0.0, 0.0));
        let c = convex_convex(&a, &b).unwrap();
        assert!((c.normal - DVec3::X).length() < 1e-9);
        assert!((c.overlap_m - 0.02).abs() < 1e-9);
        // Edge-edge: a's vertical edge (cube turned 45 deg about z) faces b's horizontal edge
        // (cube turned 45 deg about y) across a gap g along x. No face normal separates them
        // but the exact intersection is empty; with g < 0 they overlap.
        let r1 = DMat3::from_axis_angle(DVec3::Z, std::f64::consts::FRAC_PI_4);
        let r2 = DMat3::from_axis_angle(DVec3::Y, std::f64::consts::FRAC_PI_4);
        let h = 0.5 * 2f64.sqrt();
        let a = cube(DVec3::ZERO, 0.5).transformed(r1, DVec3::ZERO);
        let b = cube(DVec3::ZERO, 0.5).transformed(r2, DVec3::new(2.0 * h + 0.01, 0.0, 0.0));
        assert!(
            sat_separation(&a, &b) < 0.0,
            "face normals must not separate this case"
        );
        assert!(convex_convex(&a, &b).is_none());
        let b = cube(DVec3::ZERO, 0.5).transformed(r2, DVec3::new(2.0 * h - 0.01, 0.0, 0.0));
        let c = convex_convex(&a, &b).unwrap();
        // Face-normal SAT gives the least-penetrating face normal (45 deg off the true
        // edge-edge axis here); the overlap is tiny in such contacts.
        assert!(c.normal.x > 0.7, "{:?}", c.normal);
        assert!(c.overlap_m > 0.0 && c.overlap_m < 0.01);
    }

    #[test]
    fn platen_contact() {
        let a = cube(DVec3::ZERO, 0.5);
        // Platen above z = 0.49 pressing down.
        let c = half_space(&a, DVec3::Z, 0.49).unwrap();
        assert!((c.normal + DVec3::Z).length() < 1e-15);
        assert!((c.overlap_m - 0.01).abs() < 1e-12);
        assert!((c.area_m2 - 1.0).abs() < 1e-12);
        assert!((c.point - DVec3::new(0.0, 0.0, 0.49)).length() < 1e-12);
        assert!(half_space(&a, DVec3::Z, 0.5).is_none());
        // A vertex poking into the platen: corner tetrahedron of a rotated cube.
        let r = DMat3::from_axis_angle(
            DVec3::new(1.0, -1.0, 0.0).normalize(),
            (1.0f64 / 3f64.sqrt()).acos(),
        );
        let b = cube(DVec3::ZERO, 0.5).transformed(r, DVec3::ZERO);
        let top = b.aabb().1.z;
        let c = half_space(&b, DVec3::Z, top - 0.01).unwrap();
        // Tetrahedral corner of height h: V = A h / 3, so depth V / A = h / 3.
        assert!((c.overlap_m - 0.01 / 3.0).abs() < 1e-9, "{}", c.overlap_m);
    }
}
