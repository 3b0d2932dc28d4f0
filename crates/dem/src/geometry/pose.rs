//! Grain validation, solid mass properties and the loading pose.
//!
//! The paper (section 2.4) moves the grain's centroid to the origin and rotates its principal
//! axes onto x, y, z in descending size, so that the platens load along the minor axis (z).
//! These are small, self-contained pieces; they can be swapped for the morphology crate's mass
//! properties once that lands, without changing the crusher.

use crate::error::DemError;
use glam::{DMat3, DVec3};
use grainbreak_morph::TriMesh;
use std::collections::HashMap;

/// Volume, centroid and covariance of the solid enclosed by a closed, outward-oriented mesh
/// (divergence theorem over the tetrahedra spanned by each triangle and a reference point).
pub fn solid_mass_props(mesh: &TriMesh) -> crate::geometry::polyhedron::MassProps {
    let r: DVec3 = mesh.vertices.iter().map(|v| DVec3::from(*v)).sum::<DVec3>()
        / mesh.vertices.len().max(1) as f64;
    let outer = |x: DVec3| DMat3::from_cols(x * x.x, x * x.y, x * x.z);
    let mut vol = 0.0;
    let mut first = DVec3::ZERO;
    let mut second = DMat3::ZERO;
    for t in &mesh.triangles {
        let a = DVec3::from(mesh.vertices[t[0] as usize]) - r;
        let b = DVec3::from(mesh.vertices[t[1] as usize]) - r;
        let c = DVec3::from(mesh.vertices[t[2] as usize]) - r;
        let det = a.dot(b.cross(c));
        vol += det / 6.0;
        let s = a + b + c;
        first += det / 24.0 * s;
        second += (outer(a) + outer(b) + outer(c) + outer(s)) * (det / 120.0);
    }
    let cl = if vol != 0.0 { first / vol } else { DVec3::ZERO };
    crate::geometry::polyhedron::MassProps {
        volume_m3: vol,
        centroid_m: cl + r,
        covariance_m5: second - outer(cl) * vol,
    }
}

/// Check that a mesh can be crushed: finite coordinates, valid indices, closed and consistently
/// oriented (every directed edge appears exactly once and its reverse exactly once), positive
/// enclosed volume and not degenerate (smallest principal extent > 1e-3 of the largest).
/// Self-intersection is not tested (it would be O(T^2)); the volume-sum check of the block
/// model catches gross cases.
pub fn validate_mesh(mesh: &TriMesh) -> Result<(), DemError> {
    let g = |m: String| Err(DemError::Geometry(m));
    if mesh.triangles.len() < 4 || mesh.vertices.len() < 4 {
        return g(format!(
            "mesh has {} vertices and {} triangles; a closed surface needs at least 4 of each",
            mesh.vertices.len(),
            mesh.triangles.len()
        ));
    }
    if mesh
        .vertices
        .iter()
        .any(|v| v.iter().any(|c| !c.is_finite()))
    {
        return g("mesh has non-finite vertex coordinates".into());
    }
    let nv = mesh.vertices.len() as u32;
    let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(mesh.triangles.len() * 3);
    for t in &mesh.triangles {
        if t.iter().any(|&i| i >= nv) {
            return g(format!("triangle {t:?} indexes past the {nv} vertices"));
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue; // degenerate triangles carry no area; tolerated
        }
        for k in 0..3 {
            *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    let mut open = 0usize;
    let mut nonmanifold = 0usize;
    for (&(a, b), &cnt) in &edges {
        if cnt > 1 {
            nonmanifold += 1;
        }
        match edges.get(&(b, a)) {
            Some(&c) if c == cnt => {}
            _ => open += 1,
        }
    }
    if open > 0 || nonmanifold > 0 {
        return g(format!(
            "mesh is not a closed, consistently oriented surface: {open} open or mis-oriented \
             edges, {nonmanifold} non-manifold edges (weld duplicate vertices and fix the \
             orientation first)"
        ));
    }
    let mp = solid_mass_props(mesh);
    if mp.volume_m3 <= 0.0 || !mp.volume_m3.is_finite() {
        return g(format!(
            "enclosed volume is {:.3e} m^3 (inward-facing triangles or a flat mesh)",
            mp.volume_m3
        ));
    }
    let ext = principal_extents(mesh);
    if ext[2] < 1e-3 * ext[0] {
        return g(format!(
            "grain is degenerate (flat): principal extents {:.3e} / {:.3e} / {:.3e} m",
            ext[0], ext[1], ext[2]
        ));
    }
    Ok(())
}

/// A grain's volume-equivalent diameter must lie between a micrometre and a metre. Outside
/// that a mesh is almost always in the wrong unit (an STL in mm read as m), and Table 1's
/// physics would be applied to a 1 pm or a 1000 km particle (the first ran into max_steps with
/// a 0 N peak, the second reported 184 MPa). Called by the entry points that take a user's
/// mesh (the CLI's crush, the study); the block-model builder itself is unit-agnostic.
pub fn check_grain_size(mesh: &TriMesh) -> Result<(), DemError> {
    let v = solid_mass_props(mesh).volume_m3;
    let d_eq = (6.0 * v / std::f64::consts::PI).cbrt();
    if !(1e-6..=1.0).contains(&d_eq) {
        return Err(DemError::Geometry(format!(
            "volume-equivalent diameter {d_eq:.3e} m is outside 1 um to 1 m: is the mesh unit \
             right (--mesh-unit, e.g. 1mm), or rescale it (--scale-to-d 1.5mm)?"
        )));
    }
    Ok(())
}

/// Rotation whose rows are the principal axes of the solid's covariance in descending order of
/// size (so `rot * (x - c)` puts the major axis on x and the minor on z), right-handed.
pub fn principal_rotation(cov: DMat3) -> (DMat3, [f64; 3]) {
    let m = nalgebra::Matrix3::from_fn(|i, j| cov.col(j)[i]);
    let eig = m.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let col = |k: usize| {
        let c = eig.eigenvectors.column(idx[k]);
        DVec3::new(c[0], c[1], c[2]).normalize()
    };
    // Deterministic sign: the largest component of each axis positive.
    let fix = |v: DVec3| {
        let a = v.abs();
        let s = if a.x >= a.y && a.x >= a.z {
            v.x
        } else if a.y >= a.z {
            v.y
        } else {
            v.z
        };
        if s < 0.0 {
            -v
        } else {
            v
        }
    };
    let e0 = fix(col(0));
    let e1 = fix(col(1));
    let e2 = e0.cross(e1);
    let vals = [
        eig.eigenvalues[idx[0]],
        eig.eigenvalues[idx[1]],
        eig.eigenvalues[idx[2]],
    ];
    (DMat3::from_cols(e0, e1, e2).transpose(), vals)
}

/// Extents of the mesh along its principal axes, descending (m).
pub fn principal_extents(mesh: &TriMesh) -> [f64; 3] {
    let mp = solid_mass_props(mesh);
    let (rot, _) = principal_rotation(mp.covariance_m5);
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for v in &mesh.vertices {
        let p = rot * (DVec3::from(*v) - mp.centroid_m);
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let e = hi - lo;
    [e.x, e.y, e.z]
}

/// The pose applied to a grain: `posed = rotation * (original - centroid)`.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    /// The original mesh's centroid (m).
    pub centroid_m: DVec3,
    /// Rotation applied about it.
    pub rotation: DMat3,
}

/// Move the centroid to the origin and the principal axes onto x (major), y, z (minor).
/// Returns the posed mesh and the transformation (paper section 2.4).
pub fn pose_grain(mesh: &TriMesh) -> (TriMesh, Pose) {
    let mp = solid_mass_props(mesh);
    let (rot, _) = principal_rotation(mp.covariance_m5);
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| (rot * (DVec3::from(*v) - mp.centroid_m)).to_array())
        .collect();
    (
        TriMesh::new(vertices, mesh.triangles.clone()),
        Pose {
            centroid_m: mp.centroid_m,
            rotation: rot,
        },
    )
}

/// Uniformly scale a mesh about its centroid so that its volume-equivalent diameter
/// `(6 V / pi)^(1/3)` becomes `d_eq_m`.
pub fn scale_to_d_eq(mesh: &TriMesh, d_eq_m: f64) -> Result<TriMesh, DemError> {
    if !(d_eq_m.is_finite() && d_eq_m > 0.0) {
        return Err(DemError::param(
            "scale_to_d",
            format!("{d_eq_m} m is not a positive length"),
        ));
    }
    let mp = solid_mass_props(mesh);
    if mp.volume_m3 <= 0.0 {
        return Err(DemError::Geometry(
            "cannot scale a mesh with non-positive volume".into(),
        ));
    }
    let d0 = (6.0 * mp.volume_m3 / std::f64::consts::PI).cbrt();
    let s = d_eq_m / d0;
    let c = mp.centroid_m;
    Ok(TriMesh::new(
        mesh.vertices
            .iter()
            .map(|v| (c + (DVec3::from(*v) - c) * s).to_array())
            .collect(),
        mesh.triangles.clone(),
    ))
}

/// Volume-equivalent diameter of a volume (m).
pub fn d_eq(volume_m3: f64) -> f64 {
    (6.0 * volume_m3 / std::f64::consts::PI).cbrt()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Closed, outward box mesh (12 triangles) of half-sizes `h`, rotated by `rot`.
    pub fn box_mesh(h: DVec3, rot: DMat3, t: DVec3) -> TriMesh {
        let mut v = Vec::new();
        for i in 0..8 {
            let p = DVec3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            );
            v.push((rot * p + t).to_array());
        }
        let q = |a: u32, b: u32, c: u32, d: u32| [[a, b, c], [a, c, d]];
        let mut tr = Vec::new();
        for f in [
            q(0, 2, 3, 1),
            q(4, 5, 7, 6),
            q(0, 1, 5, 4),
            q(2, 6, 7, 3),
            q(0, 4, 6, 2),
            q(1, 3, 7, 5),
        ] {
            tr.extend_from_slice(&f);
        }
        TriMesh::new(v, tr)
    }

    #[test]
    fn box_mass_props_and_pose() {
        let rot = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let m = box_mesh(DVec3::new(1.0, 3.0, 2.0), rot, DVec3::new(5.0, -1.0, 2.0));
        validate_mesh(&m).unwrap();
        let mp = solid_mass_props(&m);
        assert!((mp.volume_m3 - 48.0).abs() < 1e-9);
        assert!((mp.centroid_m - DVec3::new(5.0, -1.0, 2.0)).length() < 1e-12);
        let (posed, _) = pose_grain(&m);
        let ext = principal_extents(&posed);
        assert!((ext[0] - 6.0).abs() < 1e-9 && (ext[1] - 4.0).abs() < 1e-9);
        assert!((ext[2] - 2.0).abs() < 1e-9);
        // Posed: extents along x, y, z are 6, 4, 2 and the centroid is at the origin.
        let (mut lo, mut hi) = (DVec3::splat(1e9), DVec3::splat(-1e9));
        for v in &posed.vertices {
            lo = lo.min(DVec3::from(*v));
            hi = hi.max(DVec3::from(*v));
        }
        assert!(((hi - lo) - DVec3::new(6.0, 4.0, 2.0)).length() < 1e-9);
        assert!(solid_mass_props(&posed).centroid_m.length() < 1e-12);
        assert!(posed.signed_volume() > 0.0);
    }

    #[test]
    fn bad_meshes_are_rejected() {
        let mut m = box_mesh(DVec3::ONE, DMat3::IDENTITY, DVec3::ZERO);
        m.triangles.pop();
        assert!(matches!(validate_mesh(&m), Err(DemError::Geometry(_))));
        let mut inv = box_mesh(DVec3::ONE, DMat3::IDENTITY, DVec3::ZERO);
        for t in &mut inv.triangles {
            t.swap(1, 2);
        }
        assert!(validate_mesh(&inv).is_err());
        let flat = box_mesh(DVec3::new(1.0, 1.0, 1e-6), DMat3::IDENTITY, DVec3::ZERO);
        assert!(validate_mesh(&flat).is_err());
        let mut nan = box_mesh(DVec3::ONE, DMat3::IDENTITY, DVec3::ZERO);
        nan.vertices[0][0] = f64::NAN;
        assert!(validate_mesh(&nan).is_err());
        assert!(validate_mesh(&TriMesh::default()).is_err());
    }

    #[test]
    fn scaling_sets_d_eq() {
        let m = box_mesh(DVec3::ONE, DMat3::IDENTITY, DVec3::X);
        let s = scale_to_d_eq(&m, 1.5e-3).unwrap();
        assert!((d_eq(solid_mass_props(&s).volume_m3) - 1.5e-3).abs() < 1e-15);
        assert!(scale_to_d_eq(&m, -1.0).is_err());
    }
}
