//! Error types of the morphology crate: one for mesh files and mesh topology, one for the
//! volume-based algorithms (meshing, measures, box counting).

use std::path::PathBuf;

/// Errors reading, writing or validating a triangle mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("cannot open or write mesh file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("unsupported mesh format for {path} (expected .stl, .ply or .obj)")]
    UnsupportedFormat { path: PathBuf },
    #[error("malformed {format} file {path}: {msg}")]
    Parse {
        format: &'static str,
        path: PathBuf,
        msg: String,
    },
    #[error("mesh has no triangles")]
    Empty,
    #[error("mesh has a non-finite vertex coordinate at vertex {index}")]
    NonFinite { index: usize },
    #[error("triangle {triangle} refers to vertex {index} but the mesh has {n_vertices} vertices")]
    BadIndex {
        triangle: usize,
        index: u32,
        n_vertices: usize,
    },
    #[error(
        "mesh is not closed: {boundary_edges} edges belong to only one triangle \
         (a watertight surface is required for volumes, inertia and solid voxelisation)"
    )]
    Open { boundary_edges: usize },
    #[error("mesh is not a 2-manifold: {edges} edges are shared by more than two triangles")]
    NonManifold { edges: usize },
    #[error(
        "mesh triangles are not consistently oriented: {edges} edges are traversed twice \
         in the same direction"
    )]
    Inconsistent { edges: usize },
    #[error("mesh encloses zero volume")]
    ZeroVolume,
    #[error(
        "mesh has {n} disjoint bodies; a grain is one body (`grainbreak measure` splits a \
         mesh file into its bodies and measures each; in code use TriMesh::bodies)"
    )]
    SeveralBodies { n: usize },
}

/// Errors of the volume-based algorithms.
#[derive(Debug, thiserror::Error)]
pub enum MorphError {
    #[error("data length {len} does not match shape {shape:?} ({expected} voxels)")]
    ShapeMismatch {
        len: usize,
        shape: [usize; 3],
        expected: usize,
    },
    #[error("voxel spacing must be finite and positive, got {0:?}")]
    BadSpacing([f64; 3]),
    #[error("invalid parameter {name}: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("label {0} has no voxels")]
    EmptyLabel(u32),
    #[error("the object is empty (no foreground voxels)")]
    EmptyObject,
    #[error(transparent)]
    Mesh(#[from] MeshError),
}

pub(crate) fn check_grid(
    len: usize,
    shape: [usize; 3],
    spacing_m: [f64; 3],
) -> Result<(), MorphError> {
    let expected = shape[0]
        .checked_mul(shape[1])
        .and_then(|v| v.checked_mul(shape[2]))
        .ok_or(MorphError::ShapeMismatch {
            len,
            shape,
            expected: usize::MAX,
        })?;
    if expected != len {
        return Err(MorphError::ShapeMismatch {
            len,
            shape,
            expected,
        });
    }
    if spacing_m.iter().any(|s| !s.is_finite() || *s <= 0.0) {
        return Err(MorphError::BadSpacing(spacing_m));
    }
    Ok(())
}
