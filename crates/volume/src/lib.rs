//! CT volumes for grainbreak: the `Volume` type, readers and writers for the formats micro-CT
//! data comes in, summary statistics, atomic file output and the synthetic sand phantom.
//!
//! Conventions: arrays are C-ordered with shape `(z, y, x)` (x fastest), spacing and origin are
//! in metres per axis in the same `(z, y, x)` order.

#![warn(missing_docs)]

pub mod atomic;
pub mod budget;
pub mod cpu;
pub mod error;
pub mod io;
pub mod phantom;
pub mod polytope;
pub mod stats;
pub mod union_find;
pub mod units;
pub mod volume;
pub mod voxel;

pub use error::VolumeError;
pub use io::{
    read_volume, read_volume_with_source, write_labels, write_volume, Endian, Format, RawSpec,
    ReadOptions, SpacingSource,
};
pub use volume::{AnyVolume, Volume};
pub use voxel::{DType, Voxel};
