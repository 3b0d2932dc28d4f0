//! Volume, centroid, inertia tensor and principal axes of a closed triangle mesh.
//!
//! Reference: exact polyhedral integrals by signed tetrahedra against a reference point
//! (e.g. Tonon 2004, "Explicit exact formulas for the 3-D tetrahedron inertia tensor"): for a
//! tetrahedron with corners v0..v3 and volume V, the second moment is
//! `∫ x xᵀ dV = V/20 (Σ vₖ vₖᵀ + s sᵀ)` with `s = Σ vₖ`.

use crate::error::MeshError;
use crate::trimesh::{tet6, TriMesh};

/// Mass properties of a solid of unit density bounded by a closed mesh. Multiply
/// `inertia_m5` by the density (kg/m^3) to get kg m^2.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MassProperties {
    /// Enclosed volume, m³.
    pub volume_m3: f64,
    /// Centroid of the solid (x, y, z), m.
    pub centroid_m: [f64; 3],
    /// Inertia tensor about the centroid per unit density (m^5): `∫ (|r|² I - r rᵀ) dV`.
    pub inertia_m5: [[f64; 3]; 3],
    /// Second central moment per unit volume (m^2): `∫ r rᵀ dV / V`, the covariance of a
    /// uniform point in the solid.
    pub covariance_m2: [[f64; 3]; 3],
}

/// Principal axes of a solid.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PrincipalAxes {
    /// Unit vectors, rows: major (largest covariance, i.e. smallest moment of inertia),
    /// intermediate, minor. Right-handed: `axes[2] = axes[0] × axes[1]`.
    pub axes: [[f64; 3]; 3],
    /// Covariance eigenvalues (m^2), descending.
    pub variances_m2: [f64; 3],
    /// Principal moments of inertia per unit density (m^5), matching `axes` (ascending).
    pub moments_m5: [f64; 3],
}

impl PrincipalAxes {
    /// The rotation matrix R (rows = principal axes) such that `R (p - centroid)` puts the
    /// major axis on x, the intermediate on y and the minor on z: the grain lying on its flat
    /// face, as the crusher loads it. R is proper (det +1).
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        self.axes
    }

    /// Equivalent-ellipsoid full axes 2 sqrt(5 λ) (m), descending: the solid ellipsoid with the
    /// same second moments (what scikit-image, PoreSpy and spam report).
    pub fn ellipsoid_axes_m(&self) -> [f64; 3] {
        self.variances_m2.map(|l| 2.0 * (5.0 * l.max(0.0)).sqrt())
    }
}

/// Exact volume, centroid and inertia tensor of the solid enclosed by `mesh`, which must be
/// closed and outward oriented ([`TriMesh::check_closed`]). Integrals are taken against the
/// bounding-box centre so that meshes far from the origin keep full precision.
pub fn mass_properties(mesh: &TriMesh) -> Result<MassProperties, MeshError> {
    mesh.check_closed()?;
    Ok(mass_properties_unchecked(mesh))
}

pub(crate) fn mass_properties_unchecked(mesh: &TriMesh) -> MassProperties {
    let (lo, hi) = mesh.bounds();
    let o = [
        (lo[0] + hi[0]) / 2.0,
        (lo[1] + hi[1]) / 2.0,
        (lo[2] + hi[2]) / 2.0,
    ];
    let mut v6 = 0.0;
    let mut m1 = [0.0f64; 3];
    let mut m2 = [[0.0f64; 3]; 3];
    for t in &mesh.triangles {
        let p = |i: u32| {
            let v = mesh.vertices[i as usize];
            [v[0] - o[0], v[1] - o[1], v[2] - o[2]]
        };
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let d = tet6(a, b, c);
        v6 += d;
        let s = [a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2]];
        for i in 0..3 {
            m1[i] += d * s[i];
            for j in i..3 {
                m2[i][j] += d * (a[i] * a[j] + b[i] * b[j] + c[i] * c[j] + s[i] * s[j]);
            }
        }
    }
    let vol = v6 / 6.0;
    // ∫x dV = Σ V_t s/4 = Σ d s / 24; ∫ x xᵀ = Σ V_t/20 (..) = Σ d (..) / 120.
    let c = [m1[0] / 24.0 / vol, m1[1] / 24.0 / vol, m1[2] / 24.0 / vol];
    let mut cov = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in i..3 {
            let second = m2[i][j] / 120.0;
            cov[i][j] = second / vol - c[i] * c[j];
            cov[j][i] = cov[i][j];
        }
    }
    let tr = cov[0][0] + cov[1][1] + cov[2][2];
    let mut inertia = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            inertia[i][j] = vol * (if i == j { tr } else { 0.0 } - cov[i][j]);
        }
    }
    MassProperties {
        volume_m3: vol,
        centroid_m: [c[0] + o[0], c[1] + o[1], c[2] + o[2]],
        inertia_m5: inertia,
        covariance_m2: cov,
    }
}

/// Principal axes of a symmetric covariance matrix (nalgebra's symmetric eigensolver).
/// Eigenvectors are sorted by descending variance and signed deterministically (largest
/// component positive for the major and intermediate axes; the minor is their cross product),
/// so the same grain always yields the same rotation.
pub fn principal_axes(props: &MassProperties) -> PrincipalAxes {
    principal_axes_of_covariance(&props.covariance_m2, props.volume_m3)
}

/// The mesh moved to its principal frame: centroid at the origin, major axis on x,
/// intermediate on y, minor on z (the grain lying on its flat face, as the crusher loads it),
/// with the mass properties and axes of the original mesh. Rejects meshes that are not
/// closed and outward oriented.
pub fn align_to_principal_axes(
    mesh: &TriMesh,
) -> Result<(TriMesh, MassProperties, PrincipalAxes), MeshError> {
    let props = mass_properties(mesh)?;
    let axes = principal_axes(&props);
    Ok((
        mesh.transformed(&axes.rotation(), props.centroid_m, [0.0; 3]),
        props,
        axes,
    ))
}

pub(crate) fn principal_axes_of_covariance(cov: &[[f64; 3]; 3], volume: f64) -> PrincipalAxes {
    let m = nalgebra::Matrix3::from_fn(|i, j| cov[i][j]);
    let eig = nalgebra::SymmetricEigen::new(m);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let col = |k: usize| {
        let v = eig.eigenvectors.column(idx[k]);
        let mut a = [v[0], v[1], v[2]];
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        a = a.map(|x| x / n);
        let big = (0..3)
            .max_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs()))
            .unwrap();
        if a[big] < 0.0 {
            a = a.map(|x| -x);
        }
        a
    };
    let e0 = col(0);
    let mut e1 = col(1);
    // Re-orthogonalise against e0 (degenerate eigenvalues give any basis of the eigenspace).
    let d = e0[0] * e1[0] + e0[1] * e1[1] + e0[2] * e1[2];
    e1 = [e1[0] - d * e0[0], e1[1] - d * e0[1], e1[2] - d * e0[2]];
    let n = (e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]).sqrt();
    e1 = e1.map(|x| x / n);
    let e2 = [
        e0[1] * e1[2] - e0[2] * e1[1],
        e0[2] * e1[0] - e0[0] * e1[2],
        e0[0] * e1[1] - e0[1] * e1[0],
    ];
    let var = [
        eig.eigenvalues[idx[0]],
        eig.eigenvalues[idx[1]],
        eig.eigenvalues[idx[2]],
    ];
    let tr = var[0] + var[1] + var[2];
    PrincipalAxes {
        axes: [e0, e1, e2],
        variances_m2: var,
        moments_m5: var.map(|l| volume * (tr - l)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{box_mesh, random_rotation};

    #[test]
    fn box_mass_properties_exact() {
        let (lx, ly, lz) = (3.0, 2.0, 1.0);
        let m = box_mesh([lx, ly, lz], [10.0, -5.0, 7.0]);
        let p = mass_properties(&m).unwrap();
        assert!((p.volume_m3 - 6.0).abs() < 1e-12);
        for (c, e) in p.centroid_m.iter().zip([10.0, -5.0, 7.0]) {
            assert!((c - e).abs() < 1e-12);
        }
        let i_xx = 6.0 * (ly * ly + lz * lz) / 12.0;
        let i_zz = 6.0 * (lx * lx + ly * ly) / 12.0;
        assert!((p.inertia_m5[0][0] - i_xx).abs() < 1e-12);
        assert!((p.inertia_m5[2][2] - i_zz).abs() < 1e-12);
        assert!(p.inertia_m5[0][1].abs() < 1e-12);
    }

    #[test]
    fn rotated_box_principal_axes() {
        for seed in 0..20u64 {
            let r = random_rotation(seed);
            let m = box_mesh([4.0, 2.5, 1.0], [0.0; 3]).transformed(&r, [0.0; 3], [1.0, 2.0, 3.0]);
            let p = mass_properties(&m).unwrap();
            let ax = principal_axes(&p);
            // The major axis must be the box's x axis (column 0 of r), up to sign.
            #[allow(clippy::needless_range_loop)] // k indexes a column of r and a row of axes
            for k in 0..3 {
                let truth = [r[0][k], r[1][k], r[2][k]];
                let dot: f64 = (0..3).map(|i| truth[i] * ax.axes[k][i]).sum();
                assert!(
                    (dot.abs() - 1.0).abs() < 1e-9,
                    "seed {seed} axis {k} dot {dot}"
                );
            }
            // Rotating by R puts the box back on x, y, z: extents 4, 2.5, 1.
            let aligned = m.transformed(&ax.rotation(), p.centroid_m, [0.0; 3]);
            let (lo, hi) = aligned.bounds();
            for (k, e) in [4.0, 2.5, 1.0].iter().enumerate() {
                assert!((hi[k] - lo[k] - e).abs() < 1e-9);
            }
            let (al, _, _) = align_to_principal_axes(&m).unwrap();
            let pa = mass_properties(&al).unwrap();
            assert!(pa.centroid_m.iter().all(|c| c.abs() < 1e-9));
            assert!(
                pa.covariance_m2[0][0] > pa.covariance_m2[1][1]
                    && pa.covariance_m2[1][1] > pa.covariance_m2[2][2]
            );
            assert!(pa.covariance_m2[0][1].abs() < 1e-9 && pa.covariance_m2[1][2].abs() < 1e-9);
            assert!(
                (al.signed_volume() - m.signed_volume()).abs() < 1e-9,
                "a proper rotation keeps orientation"
            );
            let det = crate::testutil::det3(&ax.rotation());
            assert!((det - 1.0).abs() < 1e-12);
            assert!(
                ax.variances_m2[0] >= ax.variances_m2[1]
                    && ax.variances_m2[1] >= ax.variances_m2[2]
            );
        }
    }
}
