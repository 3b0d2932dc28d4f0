//! Meshes, shape measures and box-counting fractal dimension of grains and fragments.
//!
//! Conventions: volumes are C-order slices with a `shape` in (z, y, x) order and x fastest,
//! `spacing_m` in the same (z, y, x) order. Mesh vertices are (x, y, z) in metres, voxel
//! (z, y, x) having its centre at (x·sx, y·sy, z·sz). Lengths are in metres unless a name
//! says otherwise (`_vox` = voxel units).
//!
//! Entry points: [`label_to_mesh`] / [`marching_cubes`] (closed, welded, outward meshes),
//! [`read_mesh`] / [`read_closed_mesh`] / [`write_mesh`] (STL, PLY, OBJ),
//! [`TriMesh::check_closed`], [`mass_properties`], [`principal_axes`],
//! [`align_to_principal_axes`], [`measure_labels`] / [`measure_mesh`] (shape indexes),
//! [`box_count`] / [`box_count_labels`] / [`box_count_mesh`] (fractal dimension),
//! [`mesh_to_voxels`] (solid fill).

#![warn(missing_docs)]
// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod box_occupancy;
pub mod boxcount;
pub mod error;
pub mod fractal;
pub mod label_mesh;
pub mod marching_cubes;
pub mod mass;
pub mod meshio;
pub mod shape;
pub mod smooth;
pub mod trimesh;
pub mod voxelize;

#[cfg(test)]
pub(crate) mod testutil;

pub use boxcount::{
    box_count, Anchor, BoxCountOptions, BoxCountResult, CountMode, MaxSize, SizeLadder,
};
pub use error::{MeshError, MorphError};
pub use fractal::{box_count_labels, label_grey_stats, LabelBoxCount};
pub use label_mesh::{label_box, label_boxes, label_to_mesh, LabelBox};
pub use marching_cubes::marching_cubes;
pub use mass::{
    align_to_principal_axes, mass_properties, principal_axes, MassProperties, PrincipalAxes,
};
pub use meshio::{read_closed_mesh, read_mesh, write_mesh, MeshFormat};
pub use shape::{
    measure_label_crop, measure_labels, measure_labels_meshes, measure_mesh, sphericity, AxesMode,
    MeasureOptions, ParticleMeasures,
};
pub use smooth::{gaussian_filter, taubin_smooth};
pub use trimesh::{Topology, TriMesh};
pub use voxelize::{box_count_mesh, mesh_to_voxels, mesh_to_voxels_on, VoxelGrid};
