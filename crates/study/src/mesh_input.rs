//! A folder of closed grain meshes as a study's input (`input.meshes`): grains reconstructed
//! elsewhere (Avizo, spam, SAM notebooks) or scanned meshes, crushed and analysed like the
//! grains of a volume.
//!
//! There is no scan voxel, so the box-counting pitch must be chosen: `input.voxel_size` when
//! given (the scan's voxel, for results comparable to a volume study), otherwise 1/40 of the
//! median grain's volume-equivalent diameter (a 1.5 mm grain counted at 37.5 um, close to the
//! paper's scan resolution). Grains and fragments are both counted at that one pitch, as in a
//! volume study, so their F_D are comparable.

use crate::results::Morphology;
use grainbreak_morph::{MeasureOptions, TriMesh};
use grainbreak_volume::io::slices::natural_cmp;
use std::path::{Path, PathBuf};

/// Grains per median diameter when no voxel size is given.
pub const DEFAULT_VOXELS_PER_D: f64 = 40.0;

/// One mesh grain: label (1-based file order), file, measures, mesh (metres).
pub struct MeshGrain {
    /// Label: 1-based file order.
    pub label: u32,
    /// The mesh file.
    pub file: PathBuf,
    /// Its measures.
    pub morphology: Morphology,
    /// The mesh, metres.
    pub mesh: TriMesh,
}

/// Mesh files (STL, PLY, OBJ) of `dir` in natural order.
pub fn mesh_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|f| {
            f.extension()
                .map(|x| {
                    let x = x.to_string_lossy().to_ascii_lowercase();
                    matches!(x.as_str(), "stl" | "ply" | "obj")
                })
                .unwrap_or(false)
        })
        .collect();
    files.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
    if files.is_empty() {
        return Err(format!("{}: no .stl, .ply or .obj files", dir.display()));
    }
    Ok(files)
}

pub use crate::config::MeshScale;

fn d_eq(m: &TriMesh) -> f64 {
    grainbreak_dem::geometry::pose::d_eq(m.signed_volume().abs())
}

/// Per-grain scale factors that map diameters `d` onto [lo, hi] keeping their relative
/// sizes: ln d' is an affine function of ln d, so d' = lo (d / d_min)^p with
/// p = ln(hi / lo) / ln(d_max / d_min). A size ratio r between two grains becomes r^p: the
/// order and the relative spacing in log size are kept (p = 1, ratios exactly kept, when the
/// folder already spans hi/lo). When every grain has the same size they all go to
/// sqrt(lo hi). Decision (docs/decisions.md): a log-affine map rather than one common
/// factor, because a folder collected from several sources rarely spans the target range.
pub fn range_scale_factors(d: &[f64], lo: f64, hi: f64) -> Vec<f64> {
    let dmin = d.iter().copied().fold(f64::INFINITY, f64::min);
    let dmax = d.iter().copied().fold(0.0, f64::max);
    let spread = (dmax / dmin).ln();
    d.iter()
        .map(|&di| {
            let target = if spread > 1e-12 {
                lo * ((di / dmin).ln() * (hi / lo).ln() / spread).exp()
            } else {
                (lo * hi).sqrt()
            };
            target / di
        })
        .collect()
}

/// Read and measure every mesh of `dir`; `mesh_unit_m` scales the file's coordinates to
/// metres (STL has no unit: 1e-3 for millimetre files); `scale` then sizes the grains.
/// Returns the grains, the pitch used for box counting, and one message per file that could
/// not be used (open mesh, unreadable).
pub fn load_meshes(
    dir: &Path,
    mesh_unit_m: f64,
    scale: MeshScale,
    voxel_size_m: Option<f64>,
    opts: &MeasureOptions,
) -> Result<(Vec<MeshGrain>, f64, Vec<String>), String> {
    let files = mesh_files(dir)?;
    let mut issues = Vec::new();
    let mut read: Vec<(u32, PathBuf, TriMesh)> = Vec::new();
    for (i, f) in files.iter().enumerate() {
        match grainbreak_morph::read_closed_mesh(f) {
            Ok(mut m) => {
                for v in &mut m.vertices {
                    for c in v.iter_mut() {
                        *c *= mesh_unit_m;
                    }
                }
                if !(d_eq(&m) > 0.0) {
                    issues.push(format!("{}: zero volume", f.display()));
                    continue;
                }
                read.push((i as u32 + 1, f.clone(), m));
            }
            Err(e) => issues.push(format!("{}: {e}", f.display())),
        }
    }
    if read.is_empty() {
        return Err(format!(
            "{}: no usable closed mesh ({})",
            dir.display(),
            issues.join("; ")
        ));
    }
    let ds: Vec<f64> = read.iter().map(|(_, _, m)| d_eq(m)).collect();
    let factors: Vec<f64> = match scale {
        MeshScale::AsRead => vec![1.0; ds.len()],
        MeshScale::ToD(d) => ds.iter().map(|di| d / di).collect(),
        MeshScale::ToRange(lo, hi) => range_scale_factors(&ds, lo, hi),
    };
    for ((_, _, m), k) in read.iter_mut().zip(&factors) {
        // About the origin: every later stage poses the grain itself, so only the size matters.
        for v in &mut m.vertices {
            for c in v.iter_mut() {
                *c *= k;
            }
        }
    }
    let mut d: Vec<f64> = read.iter().map(|(_, _, m)| d_eq(m)).collect();
    d.sort_by(f64::total_cmp);
    let pitch = voxel_size_m.unwrap_or(d[d.len() / 2] / DEFAULT_VOXELS_PER_D);
    let no_count = MeasureOptions {
        boxcount: None,
        ..opts.clone()
    };
    let mut grains = Vec::new();
    for (label, file, mesh) in read {
        let m = match grainbreak_morph::measure_mesh(&mesh, &no_count) {
            Ok(m) => m,
            Err(e) => {
                issues.push(format!("{}: {e}", file.display()));
                continue;
            }
        };
        let (fd, fd_r2) = match (&opts.boxcount, opts.normalise_vox) {
            (None, _) => (f64::NAN, f64::NAN),
            (Some(bc), Some(n)) => grainbreak_morph::box_count_mesh(&mesh, n, bc)
                .map(|r| (r.fd, r.r2))
                .unwrap_or((f64::NAN, f64::NAN)),
            (Some(bc), None) => grainbreak_morph::mesh_to_voxels(&mesh, pitch)
                .and_then(|g| grainbreak_morph::box_count(&g.mask, g.shape, bc))
                .map(|r| (r.fd, r.r2))
                .unwrap_or((f64::NAN, f64::NAN)),
        };
        let mut morphology = crate::results::morph_of(&m);
        morphology.fd = fd;
        morphology.fd_r2 = fd_r2;
        grains.push(MeshGrain {
            label,
            file,
            morphology,
            mesh,
        });
    }
    Ok((grains, pitch, issues))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With `normalise_vox` a grain and its copy at twice the size get the same F_D (bit for
    /// bit: the grids scale exactly), while one common pitch gives the larger copy a higher
    /// one (mass counting reads the size in voxels).
    #[test]
    fn normalised_box_counting_does_not_read_size() {
        let octa = |k: f64| TriMesh {
            vertices: [
                [1.3, 0.0, 0.0],
                [-0.9, 0.1, 0.0],
                [0.0, 1.1, 0.2],
                [0.1, -0.8, 0.0],
                [0.0, 0.0, 0.7],
                [0.2, 0.1, -1.2],
            ]
            .iter()
            .map(|v| v.map(|c| c * k * 1e-3))
            .collect(),
            triangles: vec![
                [0, 2, 4],
                [2, 1, 4],
                [1, 3, 4],
                [3, 0, 4],
                [2, 0, 5],
                [1, 2, 5],
                [3, 1, 5],
                [0, 3, 5],
            ],
        };
        let dir = tempfile::tempdir().unwrap();
        grainbreak_morph::write_mesh(dir.path().join("a.stl"), &octa(1.0)).unwrap();
        grainbreak_morph::write_mesh(dir.path().join("b.stl"), &octa(2.0)).unwrap();
        let fd = |normalise_vox| {
            let opts = MeasureOptions {
                normalise_vox,
                ..MeasureOptions::default()
            };
            let (g, _, issues) =
                load_meshes(dir.path(), 1.0, MeshScale::AsRead, None, &opts).unwrap();
            assert!(issues.is_empty(), "{issues:?}");
            [g[0].morphology.fd, g[1].morphology.fd]
        };
        let [a, b] = fd(Some(48));
        assert!(a > 2.0 && a < 3.0, "{a}");
        assert_eq!(a.to_bits(), b.to_bits());
        let [a, b] = fd(None);
        assert!(b > a + 0.02, "{a} {b}");
    }

    #[test]
    fn range_map_hits_the_ends_and_keeps_log_spacing() {
        // 0.4, 0.5657 (geometric middle), 0.8 mm onto 1.2-1.8 mm: the ends go to the ends,
        // the geometric middle to the geometric middle sqrt(1.2 * 1.8) = 1.46969 mm.
        let d = [0.4e-3, (0.4e-3f64 * 0.8e-3).sqrt(), 0.8e-3];
        let k = range_scale_factors(&d, 1.2e-3, 1.8e-3);
        let out: Vec<f64> = d.iter().zip(&k).map(|(a, b)| a * b).collect();
        assert!((out[0] - 1.2e-3).abs() < 1e-15, "{out:?}");
        assert!((out[2] - 1.8e-3).abs() < 1e-15, "{out:?}");
        assert!(
            (out[1] - (1.2e-3f64 * 1.8e-3).sqrt()).abs() < 1e-15,
            "{out:?}"
        );
        // A folder already spanning hi/lo = 1.5 keeps its ratios exactly: one common factor.
        let d = [1.0, 1.2, 1.5];
        let k = range_scale_factors(&d, 1.2e-3, 1.8e-3);
        assert!(k.iter().all(|x| (x / k[0] - 1.0).abs() < 1e-12), "{k:?}");
        assert!((k[0] - 1.2e-3).abs() < 1e-15);
        // Equal sizes: all to the geometric middle.
        let k = range_scale_factors(&[2.0, 2.0], 1.2e-3, 1.8e-3);
        assert!((2.0 * k[1] - (1.2e-3f64 * 1.8e-3).sqrt()).abs() < 1e-15);
    }
}
