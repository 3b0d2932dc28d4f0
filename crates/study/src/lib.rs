//! `grainbreak-study`: from a CT scan (or a folder of grain meshes) to the paper's results:
//! configuration, the resumable parallel runner, the study tables, figures and the report.

#![warn(missing_docs)]

mod analyse;
pub mod calibrate;
pub mod calibrate_stage;
pub mod config;
pub mod convergence;
pub mod error;
pub mod figures;
pub mod grain_crush;
pub mod lab_input;
pub mod mesh_input;
mod plan;
pub mod progress;
pub mod rate_sweep;
mod reconstruct;
pub mod report;
pub mod report_view3d;
pub mod results;
pub mod runner;
pub mod tables;

pub use analyse::analyse;
pub use error::StudyError;
