//! A folder of closed grain meshes as a study's input (`input.meshes`): grains reconstructed
//! elsewhere (Avizo, spam, SAM notebooks) or scanned meshes, crushed and analysed like the
//! grains of a volume.
//!
//! There is no scan voxel, so the box-counting pitch must be chosen: `input.voxel_size` when
//! given (the scan's voxel, for results comparable to a volume study), otherwise 1/40 of the
//! median grain's volume-equivalent diameter (a 1.5 mm grain counted at 37.5 um, close to the
//! paper's scan resolution). Grains and fragments are both counted at that one pitch, as in a
//! volume study, so their F_D are comparable.

use crate::lab_input::natural_cmp;
use crate::results::Morphology;
use grainbreak_morph::{MeasureOptions, TriMesh};
use std::path::{Path, PathBuf};

/// Grains per median diameter when no voxel size is given.
pub const DEFAULT_VOXELS_PER_D: f64 = 40.0;

/// One mesh grain: label (1-based file order), file, measures, mesh (metres).
pub struct MeshGrain {
    pub label: u32,
    pub file: PathBuf,
    pub morphology: Morphology,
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

/// Read and measure every mesh of `dir`; `mesh_unit_m` scales the file's coordinates to
/// metres (STL has no unit: 1e-3 for millimetre files); `scale_to_d_m` then rescales each
/// grain about its centroid to that volume-equivalent diameter (for meshes in arbitrary
/// units, like `grainbreak crush --scale-to-d`). Returns the grains, the pitch used
/// for box counting, and one message per file that could not be used (open mesh, unreadable).
pub fn load_meshes(
    dir: &Path,
    mesh_unit_m: f64,
    scale_to_d_m: Option<f64>,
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
                if let Some(d) = scale_to_d_m {
                    let d0 = (6.0 * m.signed_volume().abs() / std::f64::consts::PI).cbrt();
                    if !(d0 > 0.0) {
                        issues.push(format!("{}: zero volume", f.display()));
                        continue;
                    }
                    let k = d / d0;
                    for v in &mut m.vertices {
                        for c in v.iter_mut() {
                            *c *= k;
                        }
                    }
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
    let mut d: Vec<f64> = read
        .iter()
        .map(|(_, _, m)| (6.0 * m.signed_volume().abs() / std::f64::consts::PI).cbrt())
        .collect();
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
        let (fd, fd_r2) = match &opts.boxcount {
            None => (f64::NAN, f64::NAN),
            Some(bc) => grainbreak_morph::mesh_to_voxels(&mesh, pitch)
                .and_then(|g| grainbreak_morph::box_count(&g.mask, g.shape, bc))
                .map(|r| (r.fd, r.r2))
                .unwrap_or((f64::NAN, f64::NAN)),
        };
        let mut morphology = crate::runner::morph_of(&m);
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
