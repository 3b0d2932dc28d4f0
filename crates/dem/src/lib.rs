//! Bonded-block DEM: numerical single-particle crushing of a reconstructed grain.
//!
//! The pipeline follows section 2.4 of the paper (PFC3D 7 rblocks with the linear parallel bond
//! model) and `shared/design/dem.md`:
//!
//! 1. [`geometry`]: pose the grain (centroid at the origin, major axis on x, minor on z), spread
//!    `N_c` seeds in it, build 3D Voronoi cells by clipping a box with bisector planes, cut the
//!    cells by the grain surface into convex blocks.
//! 2. [`model`]: blocks (exact mass, centroid, inertia), bonds on shared faces, platens and the
//!    parameter set ([`Params`], Table 1 of the paper as defaults).
//! 3. [`law`]: the linear parallel bond and the linear frictional contact, each a pure function
//!    from kinematics to force and moment.
//! 4. [`contact`]: broad phase and the convex-convex / block-platen narrow phase for unbonded
//!    pairs.
//! 5. [`motion`]: leapfrog (velocity Verlet) integration with quaternions, local damping and the
//!    critical time step.
//! 6. [`run`]: the crusher, one [`run::Crusher::step`] that reads like the algorithm.
//! 7. [`fragments`] and [`output`]: fragments by union-find over intact bonds, tables, summary,
//!    meshes and ParaView files.
//!
//! Units are SI throughout (m, kg, s, N, Pa); names carry their unit where it is not obvious.

#![warn(missing_docs)]

mod bonds;
pub mod contact;
pub mod cpu;
pub mod crush;
pub mod error;
pub mod force_filter;
pub mod fragment_surface;
pub mod fragments;
pub mod geometry;
pub mod law;
pub mod model;
pub mod motion;
pub mod output;
pub mod run;
#[cfg(target_arch = "x86_64")]
mod simd;

pub use crush::{crush, CrushError, CrushRun};
pub use error::DemError;
pub use model::params::Params;
