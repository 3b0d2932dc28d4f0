//! `grainbreak-study`: from a CT scan (or a folder of grain meshes) to the paper's results:
//! configuration, the resumable parallel runner, the study tables, figures and the report.

pub mod calibrate;
pub mod calibrate_stage;
pub mod config;
pub mod convergence;
pub mod figures;
pub mod grain_crush;
pub mod lab_input;
pub mod mesh_input;
pub mod rate_sweep;
pub mod report;
pub mod report_paper;
pub mod report_view3d;
pub mod results;
pub mod runner;
pub mod tables;
