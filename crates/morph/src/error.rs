//! Error types of the morphology crate: one for mesh files and mesh topology, one for the
//! volume-based algorithms (meshing, measures, box counting).

use std::path::PathBuf;

/// Errors reading, writing or validating a triangle mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be opened, read or written.
    #[error("cannot open or write mesh file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The extension is none of .stl, .ply, .obj.
    #[error("unsupported mesh format for {path} (expected .stl, .ply or .obj)")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// The file is not a valid file of its format.
    #[error("malformed {format} file {path}: {msg}")]
    Parse {
        /// The file format.
        format: &'static str,
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// No triangles.
    #[error("mesh has no triangles")]
    Empty,
    /// A vertex coordinate is NaN or infinite.
    #[error("mesh has a non-finite vertex coordinate at vertex {index}")]
    NonFinite {
        /// Position of the offending value.
        index: usize,
    },
    /// A triangle names a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {index} but the mesh has {n_vertices} vertices")]
    BadIndex {
        /// Index of the triangle.
        triangle: usize,
        /// Position of the offending value.
        index: u32,
        /// Vertices in the mesh.
        n_vertices: usize,
    },
    #[error(
        "mesh is not closed: {boundary_edges} edges belong to only one triangle \
         (a watertight surface is required for volumes, inertia and solid voxelisation)"
    )]
    /// Edges with one triangle only: the surface has holes.
    Open {
        /// Edges with one triangle.
        boundary_edges: usize,
    },
    /// Edges shared by three or more triangles.
    #[error("mesh is not a 2-manifold: {edges} edges are shared by more than two triangles")]
    NonManifold {
        /// Offending edges.
        edges: usize,
    },
    #[error(
        "mesh triangles are not consistently oriented: {edges} edges are traversed twice \
         in the same direction"
    )]
    /// Neighbouring triangles with opposite orientations.
    Inconsistent {
        /// Offending edges.
        edges: usize,
    },
    /// The closed surface encloses no volume.
    #[error("mesh encloses zero volume")]
    ZeroVolume,
    #[error(
        "mesh has {n} disjoint bodies; a grain is one body (`grainbreak measure` splits a \
         mesh file into its bodies and measures each; in code use TriMesh::bodies)"
    )]
    /// More than one connected body where one grain is expected.
    SeveralBodies {
        /// How many.
        n: usize,
    },
}

/// Errors of the volume-based algorithms.
#[derive(Debug, thiserror::Error)]
pub enum MorphError {
    /// The data length is not the product of the shape.
    #[error("data length {len} does not match shape {shape:?} ({expected} voxels)")]
    ShapeMismatch {
        /// Data length.
        len: usize,
        /// [nz, ny, nx].
        shape: [usize; 3],
        /// Voxels the shape needs.
        expected: usize,
    },
    /// A voxel spacing that is not finite and positive.
    #[error("voxel spacing must be finite and positive, got {0:?}")]
    BadSpacing([f64; 3]),
    /// A parameter outside its allowed values: which one, and why.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why the value is refused.
        reason: String,
    },
    /// The label has no voxels.
    #[error("label {0} has no voxels")]
    EmptyLabel(u32),
    /// The object has no foreground voxels.
    #[error("the object is empty (no foreground voxels)")]
    EmptyObject,
    /// A mesh error (file or topology).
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
