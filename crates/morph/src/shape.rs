//! Per-grain shape measures (paper section 2.5, with its typos corrected; see
//! ../shared/design/analysis.md): size, principal dimensions a >= b >= c, elongation
//! EI = b/a, flatness FI = c/b, Wadell sphericity SI = (36 pi V²)^(1/3) / A, convexity and
//! box-counting dimension, for every label of a volume or for one closed mesh.

use crate::boxcount::{box_count, BoxCountOptions};
use crate::error::{check_grid, MeshError, MorphError};
use crate::label_mesh::{check_sigma, crop_mask, label_boxes, LabelBox};
use crate::mass::{mass_properties_unchecked, principal_axes, MassProperties, PrincipalAxes};
use crate::smooth::taubin_smooth;
use crate::TriMesh;
use rayon::prelude::*;

/// Which principal dimensions feed a, b, c (and so EI, FI).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum AxesMode {
    /// Extents of the grain along its principal axes (the oriented box the paper's "aligned
    /// with x, y, z" implies): the default.
    Extents,
    /// Full axes 2 sqrt(5 λ) of the ellipsoid with the same second moments.
    Ellipsoid,
}

/// Options of [`measure_labels`] and [`measure_mesh`].
#[derive(Clone, Debug, PartialEq)]
pub struct MeasureOptions {
    /// Gaussian pre-smoothing of each grain's mask before marching cubes, voxels (0 = none;
    /// default 0.75 as spam).
    pub smooth_sigma_vox: f64,
    /// Taubin lambda|mu iterations on the mesh after marching cubes (0 = none).
    pub taubin_iterations: usize,
    /// How a >= b >= c are read ([`AxesMode`]).
    pub axes: AxesMode,
    /// Box counting per grain; None skips it (fd = NaN).
    pub boxcount: Option<BoxCountOptions>,
    /// Re-voxelise each grain to this many voxels across before box counting (size-normalised
    /// F_D); None counts on the original voxels. Meshes given directly use 64 when None.
    pub normalise_vox: Option<usize>,
    /// Compute the convex hull for convexity (costs a hull per grain).
    pub convexity: bool,
}

impl Default for MeasureOptions {
    fn default() -> Self {
        MeasureOptions {
            smooth_sigma_vox: 0.75,
            taubin_iterations: 0,
            axes: AxesMode::Extents,
            boxcount: Some(BoxCountOptions::default()),
            normalise_vox: None,
            convexity: true,
        }
    }
}

/// Measures of one grain. Lengths in m, areas m², volumes m³; `rotation` maps
/// `p - centroid` to the frame with the major axis on x and the minor on z.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ParticleMeasures {
    /// The label (0 for a mesh input).
    pub label: u32,
    /// Voxels of the label (0 for a mesh input).
    pub n_voxels: usize,
    /// Voxel-count volume (mesh volume for a mesh input): the unbiased estimate.
    pub volume_m3: f64,
    /// Volume enclosed by the surface mesh (divergence theorem).
    pub mesh_volume_m3: f64,
    /// Surface area of the mesh.
    pub area_m2: f64,
    /// Equivalent-volume diameter (6 V / pi)^(1/3) from `volume_m3`.
    pub d_eq_m: f64,
    /// a >= b >= c per the chosen [`AxesMode`].
    pub a_m: f64,
    /// Intermediate principal dimension.
    pub b_m: f64,
    /// Minor principal dimension.
    pub c_m: f64,
    /// Extents along the principal axes, sorted (largest first; the axis of largest variance
    /// need not carry the largest extent).
    pub extent_a_m: f64,
    /// Second largest extent.
    pub extent_b_m: f64,
    /// Smallest extent.
    pub extent_c_m: f64,
    /// Equivalent-ellipsoid full axes 2 sqrt(5 λ).
    pub ellipsoid_a_m: f64,
    /// Intermediate equivalent-ellipsoid axis.
    pub ellipsoid_b_m: f64,
    /// Minor equivalent-ellipsoid axis.
    pub ellipsoid_c_m: f64,
    /// Elongation index EI = b / a.
    pub ei: f64,
    /// Flatness index FI = c / b.
    pub fi: f64,
    /// Wadell sphericity from the mesh volume and area (a consistent pair).
    pub si: f64,
    /// Mesh volume / convex hull volume (NaN when not computed).
    pub convexity: f64,
    /// 3D box-counting fractal dimension (NaN when not computed).
    pub fd: f64,
    /// R² of the log-log fit behind `fd`.
    pub fd_r2: f64,
    /// Whether the grain touches the volume's border (cut by the field of view).
    pub touches_border: bool,
    /// False when the grain was too small for the requested smoothing and was meshed raw.
    pub smoothed: bool,
    /// Euler characteristic of the mesh (2 for one closed genus-0 surface).
    pub euler: i64,
    /// Centroid (x, y, z), m.
    pub centroid_m: [f64; 3],
    /// Maps `p - centroid` to the principal frame (major axis on x, minor on z).
    pub rotation: [[f64; 3]; 3],
    /// Inertia tensor about the centroid per unit density (m^5).
    pub inertia_m5: [[f64; 3]; 3],
}

/// Shape measures of every non-zero label of a (z, y, x) label volume, in parallel (rayon;
/// one grain per task, results in ascending label order, so the output does not depend on the
/// thread count). `grey`, if given, must have the same length (only checked here; callers add
/// grey statistics). `progress` is called once per finished grain.
pub fn measure_labels(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    opts: &MeasureOptions,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<Vec<ParticleMeasures>, MorphError> {
    Ok(
        measure_labels_meshes(labels, shape, spacing_m, opts, false, progress)?
            .into_iter()
            .map(|(m, _)| m)
            .collect(),
    )
}

/// [`measure_labels`] that also returns each grain's mesh when `keep_meshes` is true.
pub fn measure_labels_meshes(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    opts: &MeasureOptions,
    keep_meshes: bool,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<Vec<(ParticleMeasures, Option<TriMesh>)>, MorphError> {
    check_grid(labels.len(), shape, spacing_m)?;
    check_options(opts)?;
    let boxes = label_boxes(labels, shape);
    boxes
        .par_iter()
        .map(|b| {
            let r = measure_box(labels, shape, spacing_m, b, opts)
                .map(|(m, mesh)| (m, keep_meshes.then_some(mesh)));
            if let Some(p) = progress {
                p();
            }
            r
        })
        .collect()
}

fn check_options(opts: &MeasureOptions) -> Result<(), MorphError> {
    check_sigma(opts.smooth_sigma_vox)?;
    if opts.taubin_iterations > 10_000 {
        return Err(MorphError::InvalidParameter {
            name: "taubin_iterations",
            reason: format!("{}", opts.taubin_iterations),
        });
    }
    if let Some(n) = opts.normalise_vox {
        if !(4..=2048).contains(&n) {
            return Err(MorphError::InvalidParameter {
                name: "normalise",
                reason: format!("{n} voxels across (expected 4 to 2048)"),
            });
        }
    }
    Ok(())
}

/// Measure one grain given only the labels inside its bounding box: `crop` is the sub-volume
/// `b.lo..=b.hi` (C order) of a label volume of `full_shape`, `b` the grain's box in the whole
/// volume. The result equals what [`measure_labels_meshes`] gives for this grain on the whole
/// volume (the measurement never looks outside the box), so a volume too large for memory can
/// be measured grain by grain from a chunked store.
pub fn measure_label_crop(
    crop: &[u32],
    b: &LabelBox,
    full_shape: [usize; 3],
    spacing_m: [f64; 3],
    opts: &MeasureOptions,
) -> Result<(ParticleMeasures, TriMesh), MorphError> {
    let cs: [usize; 3] = std::array::from_fn(|k| b.hi[k] - b.lo[k] + 1);
    check_grid(crop.len(), cs, spacing_m)?;
    check_options(opts)?;
    if (0..3).any(|k| b.lo[k] > b.hi[k] || b.hi[k] >= full_shape[k]) {
        return Err(MorphError::InvalidParameter {
            name: "bounding box",
            reason: format!("{:?}..={:?} outside the volume {full_shape:?}", b.lo, b.hi),
        });
    }
    let local = LabelBox {
        label: b.label,
        lo: [0; 3],
        hi: std::array::from_fn(|k| cs[k] - 1),
        n_voxels: b.n_voxels,
    };
    measure_box_at(crop, cs, spacing_m, &local, opts, b.lo, full_shape)
}

fn measure_box(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    b: &LabelBox,
    opts: &MeasureOptions,
) -> Result<(ParticleMeasures, TriMesh), MorphError> {
    measure_box_at(labels, shape, spacing_m, b, opts, [0; 3], shape)
}

/// `measure_box` of a crop at `origin` of a volume of `full_shape` (see [`measure_label_crop`]).
fn measure_box_at(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    b: &LabelBox,
    opts: &MeasureOptions,
    origin: [usize; 3],
    full_shape: [usize; 3],
) -> Result<(ParticleMeasures, TriMesh), MorphError> {
    let (mut mesh, smoothed) = crate::label_mesh::mesh_label_box_at(
        labels,
        shape,
        spacing_m,
        b,
        opts.smooth_sigma_vox,
        origin,
    );
    taubin_smooth(&mut mesh, opts.taubin_iterations, 0.5, -0.53);
    let voxel_volume = spacing_m[0] * spacing_m[1] * spacing_m[2];
    let (fd, fd_r2) = match &opts.boxcount {
        None => (f64::NAN, f64::NAN),
        Some(bc) => {
            let r = match opts.normalise_vox {
                Some(n) => crate::box_count_mesh(&mesh, n, bc),
                None => {
                    let (mask, cs, _) = crop_mask(labels, shape, b, 0);
                    let m8: Vec<u8> = mask.iter().map(|v| (*v > 0.5) as u8).collect();
                    box_count(&m8, cs, bc)
                }
            };
            // Grains too small for two box sizes get NaN rather than failing the whole run.
            r.map(|r| (r.fd, r.r2)).unwrap_or((f64::NAN, f64::NAN))
        }
    };
    let touches =
        (0..3).any(|k| b.lo[k] + origin[k] == 0 || b.hi[k] + origin[k] + 1 == full_shape[k]);
    let m = measures_from_mesh(
        &mesh,
        b.label,
        b.n_voxels,
        b.n_voxels as f64 * voxel_volume,
        opts,
        fd,
        fd_r2,
        touches,
        smoothed,
    )?;
    Ok((m, mesh))
}

/// Shape measures of one closed mesh (a user-supplied grain): V and A from the mesh, F_D on
/// the mesh re-voxelised to `normalise_vox` (default 64) voxels across.
pub fn measure_mesh(mesh: &TriMesh, opts: &MeasureOptions) -> Result<ParticleMeasures, MorphError> {
    mesh.check_closed()?;
    // Two closed bodies pass check_closed, but their "principal dimensions" describe the pair.
    let n = mesh.bodies().len();
    if n > 1 {
        return Err(MeshError::SeveralBodies { n }.into());
    }
    check_options(opts)?;
    let (fd, fd_r2) = match &opts.boxcount {
        None => (f64::NAN, f64::NAN),
        Some(bc) => crate::box_count_mesh(mesh, opts.normalise_vox.unwrap_or(64), bc)
            .map(|r| (r.fd, r.r2))
            .unwrap_or((f64::NAN, f64::NAN)),
    };
    measures_from_mesh(
        mesh,
        1,
        0,
        mesh.signed_volume(),
        opts,
        fd,
        fd_r2,
        false,
        false,
    )
}

#[allow(clippy::too_many_arguments)]
fn measures_from_mesh(
    mesh: &TriMesh,
    label: u32,
    n_voxels: usize,
    volume_m3: f64,
    opts: &MeasureOptions,
    fd: f64,
    fd_r2: f64,
    touches_border: bool,
    smoothed: bool,
) -> Result<ParticleMeasures, MorphError> {
    if mesh.triangles.is_empty() {
        return Err(MeshError::Empty.into());
    }
    let mp: MassProperties = mass_properties_unchecked(mesh);
    if !(mp.volume_m3 > 0.0) {
        return Err(MeshError::ZeroVolume.into());
    }
    let ax: PrincipalAxes = principal_axes(&mp);
    // Sorted so that a >= b >= c holds: the variance order of the principal axes is not
    // always the order of the extents along them (a rhombus-like section).
    let mut ext = extents_along(mesh, &ax.axes);
    ext.sort_by(|x, y| y.total_cmp(x));
    let ell = ax.ellipsoid_axes_m();
    let (a, b, c) = match opts.axes {
        AxesMode::Extents => (ext[0], ext[1], ext[2]),
        AxesMode::Ellipsoid => (ell[0], ell[1], ell[2]),
    };
    let area = mesh.area();
    let v = mp.volume_m3;
    let convexity = if opts.convexity {
        convex_hull_volume(mesh).map(|h| v / h).unwrap_or(f64::NAN)
    } else {
        f64::NAN
    };
    Ok(ParticleMeasures {
        label,
        n_voxels,
        volume_m3,
        mesh_volume_m3: v,
        area_m2: area,
        d_eq_m: (6.0 * volume_m3 / std::f64::consts::PI).cbrt(),
        a_m: a,
        b_m: b,
        c_m: c,
        extent_a_m: ext[0],
        extent_b_m: ext[1],
        extent_c_m: ext[2],
        ellipsoid_a_m: ell[0],
        ellipsoid_b_m: ell[1],
        ellipsoid_c_m: ell[2],
        ei: b / a,
        fi: c / b,
        si: sphericity(v, area),
        convexity,
        fd,
        fd_r2,
        touches_border,
        smoothed,
        // Closed 2-manifold (guaranteed by our marching cubes, checked for mesh inputs):
        // E = 3F/2, so V - E + F = V - F/2 without sorting the edges.
        euler: mesh.vertices.len() as i64 - mesh.triangles.len() as i64 / 2,
        centroid_m: mp.centroid_m,
        rotation: ax.rotation(),
        inertia_m5: mp.inertia_m5,
    })
}

/// Wadell's true sphericity (36 pi V²)^(1/3) / A: 1 for a sphere, < 1 otherwise. (The paper
/// prints V³, which is not dimensionless.)
pub fn sphericity(volume_m3: f64, area_m2: f64) -> f64 {
    (36.0 * std::f64::consts::PI * volume_m3 * volume_m3).cbrt() / area_m2
}

/// Extents (max - min) of the mesh vertices projected on each of `axes`.
pub fn extents_along(mesh: &TriMesh, axes: &[[f64; 3]; 3]) -> [f64; 3] {
    std::array::from_fn(|k| {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in &mesh.vertices {
            let d = axes[k][0] * p[0] + axes[k][1] * p[1] + axes[k][2] * p[2];
            lo = lo.min(d);
            hi = hi.max(d);
        }
        hi - lo
    })
}

/// Volume of the convex hull of the mesh vertices (parry3d's quickhull); None when the hull
/// is degenerate or fails. Points strictly inside the hull of the 26 extreme points along
/// the axis, face- and body-diagonal directions are discarded first (Akl-Toussaint
/// heuristic): they cannot be hull vertices, and a grain mesh loses most of its vertices
/// this way, which makes the hull several times cheaper without changing it.
pub fn convex_hull_volume(mesh: &TriMesh) -> Option<f64> {
    use parry3d_f64::math::Vector3;
    // Coordinates relative to the centre, for precision.
    let (lo, hi) = mesh.bounds();
    let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let scale = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let pts: Vec<[f64; 3]> = mesh
        .vertices
        .iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect();
    // 13 directions (axes, face and body diagonals), both senses, in one pass.
    let mut dirs = Vec::with_capacity(13);
    for dx in -1i32..=1 {
        for dy in -1i32..=1 {
            for dz in -1i32..=1 {
                if (dx, dy, dz) > (0, 0, 0) {
                    dirs.push([dx as f64, dy as f64, dz as f64]);
                }
            }
        }
    }
    let mut best = vec![(f64::INFINITY, 0usize, f64::NEG_INFINITY, 0usize); dirs.len()];
    for (i, p) in pts.iter().enumerate() {
        for (d, b) in dirs.iter().zip(best.iter_mut()) {
            let s = d[0] * p[0] + d[1] * p[1] + d[2] * p[2];
            if s < b.0 {
                *b = (s, i, b.2, b.3);
            }
            if s > b.2 {
                *b = (b.0, b.1, s, i);
            }
        }
    }
    let mut extreme: Vec<usize> = best.iter().flat_map(|b| [b.1, b.3]).collect();
    extreme.sort_unstable();
    extreme.dedup();
    let to_v = |p: &[f64; 3]| Vector3::new(p[0], p[1], p[2]);
    let mut kept: Vec<Vector3> = pts.iter().map(to_v).collect();
    let inner: Vec<Vector3> = extreme.iter().map(|&i| to_v(&pts[i])).collect();
    if let Ok((iv, it)) = parry3d_f64::transformation::try_convex_hull(&inner) {
        let n = iv.len() as f64;
        let cen = iv.iter().fold(Vector3::new(0.0, 0.0, 0.0), |a, p| a + *p) / n;
        let planes: Vec<(Vector3, f64)> = it
            .iter()
            .filter_map(|t| {
                let (a, b, cc) = (iv[t[0] as usize], iv[t[1] as usize], iv[t[2] as usize]);
                let mut nrm = (b - a).cross(cc - a);
                let len = nrm.length();
                if len == 0.0 {
                    return None;
                }
                nrm /= len;
                if nrm.dot(cen - a) > 0.0 {
                    nrm = -nrm;
                }
                Some((nrm, nrm.dot(a)))
            })
            .collect();
        let eps = 1e-9 * scale.max(f64::MIN_POSITIVE);
        if planes.len() >= 4 {
            kept = pts
                .iter()
                .map(to_v)
                .filter(|p| planes.iter().any(|(nrm, d)| nrm.dot(*p) - d > -eps))
                .collect();
            kept.extend(inner.iter().copied());
        }
    }
    let (v, t) = parry3d_f64::transformation::try_convex_hull(&kept).ok()?;
    let hull = TriMesh::new(v.iter().map(|p| [p.x, p.y, p.z]).collect(), t);
    let vol = hull.signed_volume().abs();
    (vol > 0.0).then_some(vol)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{ball_mask, box_mesh, ellipsoid_mask, random_rotation};

    #[test]
    fn sphere_measures() {
        let l: Vec<u32> = ball_mask(48, 20.0).into_iter().map(u32::from).collect();
        let r = measure_labels(&l, [48; 3], [1e-5; 3], &MeasureOptions::default(), None).unwrap();
        assert_eq!(r.len(), 1);
        let m = &r[0];
        assert!((m.si - 1.0).abs() < 0.01, "SI {}", m.si);
        assert!((m.d_eq_m / 40e-5 - 1.0).abs() < 0.01, "d {}", m.d_eq_m);
        assert!(m.ei > 0.98 && m.fi > 0.98);
        assert!(
            m.convexity > 0.98 && m.convexity <= 1.0 + 1e-9,
            "convexity {}",
            m.convexity
        );
        assert!(!m.touches_border && m.smoothed && m.euler == 2);
        // Digitised spheres: mass-count F_D below 3 (analysis.md: r = 16 -> 2.64, r = 32 -> 2.71).
        assert!(m.fd > 2.55 && m.fd < 2.8, "fd {}", m.fd);
    }

    #[test]
    fn rotated_ellipsoid_ei_fi() {
        for seed in [3u64, 11, 29] {
            let rot = random_rotation(seed);
            let n = 70;
            let l: Vec<u32> = ellipsoid_mask(n, [30.0, 20.0, 10.0], &rot)
                .into_iter()
                .map(|v| v as u32 * 5)
                .collect();
            for axes in [AxesMode::Extents, AxesMode::Ellipsoid] {
                let opts = MeasureOptions {
                    axes,
                    boxcount: None,
                    ..Default::default()
                };
                let m = &measure_labels(&l, [n; 3], [1.0; 3], &opts, None).unwrap()[0];
                assert!(
                    (m.ei - 2.0 / 3.0).abs() < 0.01,
                    "seed {seed} {axes:?} EI {}",
                    m.ei
                );
                assert!(
                    (m.fi - 0.5).abs() < 0.01,
                    "seed {seed} {axes:?} FI {}",
                    m.fi
                );
                // The major axis is the body x axis (column 0 of rot), up to sign.
                let dot: f64 = (0..3).map(|i| rot[i][0] * m.rotation[0][i]).sum();
                assert!(dot.abs() > 0.999, "seed {seed} major axis dot {dot}");
                let dotc: f64 = (0..3).map(|i| rot[i][2] * m.rotation[2][i]).sum();
                assert!(dotc.abs() > 0.999, "seed {seed} minor axis dot {dotc}");
                if axes == AxesMode::Ellipsoid {
                    assert!((m.a_m / 60.0 - 1.0).abs() < 0.02, "a {}", m.a_m);
                }
            }
        }
    }

    #[test]
    fn hull_prefilter_keeps_the_hull() {
        use parry3d_f64::math::Vector3;
        let l: Vec<u32> = ellipsoid_mask(40, [15.0, 9.0, 6.0], &random_rotation(2))
            .into_iter()
            .map(u32::from)
            .collect();
        let m = crate::label_to_mesh(&l, [40; 3], [1.0; 3], 1, 0.75).unwrap();
        let all: Vec<Vector3> = m
            .vertices
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect();
        let (v, t) = parry3d_f64::transformation::try_convex_hull(&all).unwrap();
        let full = TriMesh::new(v.iter().map(|p| [p.x, p.y, p.z]).collect(), t)
            .signed_volume()
            .abs();
        let fast = convex_hull_volume(&m).unwrap();
        assert!((fast / full - 1.0).abs() < 1e-9, "{fast} vs {full}");
        assert!(m.signed_volume() / fast > 0.97);
    }

    #[test]
    fn box_mesh_measures_and_convexity() {
        let m = box_mesh([4.0, 2.0, 1.0], [0.0; 3]).transformed(
            &random_rotation(5),
            [0.0; 3],
            [3.0, 1.0, 2.0],
        );
        let p = measure_mesh(&m, &MeasureOptions::default()).unwrap();
        assert!((p.volume_m3 - 8.0).abs() < 1e-12);
        assert!(
            (p.a_m - 4.0).abs() < 1e-9 && (p.b_m - 2.0).abs() < 1e-9 && (p.c_m - 1.0).abs() < 1e-9
        );
        assert!((p.convexity - 1.0).abs() < 1e-9);
        assert!((p.area_m2 - 28.0).abs() < 1e-9);
        let si = (36.0 * std::f64::consts::PI * 64.0f64).cbrt() / 28.0;
        assert!((p.si - si).abs() < 1e-12);
        // A solid 4:2:1 box re-voxelised at 64 across: the thin axis saturates at large boxes,
        // so F_D falls below 3 (aligned, the counts would give 2.857).
        assert!(p.fd > 2.4 && p.fd < 3.0, "fd {}", p.fd);
    }

    #[test]
    fn l_shape_convexity_and_labels_order() {
        // Two labels: an L made of 3 unit cubes of 4^3 voxels (convexity 3/4) and a cube.
        let n = 20;
        let mut l = vec![0u32; n * n * n];
        let mut put = |z0: usize, y0: usize, x0: usize, lab: u32| {
            for z in z0..z0 + 4 {
                for y in y0..y0 + 4 {
                    for x in x0..x0 + 4 {
                        l[(z * n + y) * n + x] = lab;
                    }
                }
            }
        };
        put(2, 2, 2, 9);
        put(2, 2, 6, 9);
        put(2, 6, 2, 9);
        put(12, 12, 12, 4);
        let opts = MeasureOptions {
            smooth_sigma_vox: 0.0,
            ..Default::default()
        };
        let r = measure_labels(&l, [n; 3], [1.0; 3], &opts, None).unwrap();
        assert_eq!(r.iter().map(|m| m.label).collect::<Vec<_>>(), vec![4, 9]);
        assert_eq!(r[1].n_voxels, 192);
        // The voxel L fills 192 of its hull's 224 voxel volumes (the hull adds half the
        // missing quadrant); marching cubes chamfers the edges, which raises the ratio a little.
        assert!(
            (r[1].convexity - 192.0 / 224.0).abs() < 0.04,
            "{}",
            r[1].convexity
        );
        assert!((r[0].convexity - 1.0).abs() < 1e-9);
        // Parallel and serial runs agree exactly.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let serial = pool.install(|| measure_labels(&l, [n; 3], [1.0; 3], &opts, None).unwrap());
        assert_eq!(serial, r);
    }

    #[test]
    fn sand_grain_tessellation_invariance() {
        let dir = std::path::Path::new("/work/shared/data/sand-grain-mesh");
        if !dir.exists() {
            eprintln!("skipping: {} not present", dir.display());
            return;
        }
        let mut got = Vec::new();
        for f in ["sand.stl", "sand_middle.stl", "sand_finer.stl"] {
            let mesh = crate::read_closed_mesh(dir.join(f)).unwrap();
            let opts = MeasureOptions {
                boxcount: None,
                ..Default::default()
            };
            let p = measure_mesh(&mesh, &opts).unwrap();
            eprintln!(
                "{f}: V {} A {} SI {} EI {} FI {} conv {}",
                p.volume_m3, p.area_m2, p.si, p.ei, p.fi, p.convexity
            );
            got.push(p);
        }
        // Reference (trimesh, data README): V = 559821.0, A = 35912.3, SI = 0.9147.
        for p in &got {
            assert!(
                (p.volume_m3 / 559821.0 - 1.0).abs() < 1e-4,
                "V {}",
                p.volume_m3
            );
            assert!((p.area_m2 / 35912.3 - 1.0).abs() < 1e-4, "A {}", p.area_m2);
            assert!((p.si - 0.9147).abs() < 1e-3, "SI {}", p.si);
            assert!((p.si - got[0].si).abs() < 1e-6);
        }
    }
}
