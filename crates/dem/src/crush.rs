//! The crush of one grain as one call: pose the grain, check its size, build the bonded-block
//! model, set the crusher up, run it to the end, collect the outcome. The CLI, the study, the
//! calibration and the convergence study all go through [`prepare`] and [`crush`], so a grain
//! is crushed the same way everywhere.
//!
//! # Examples
//!
//! ```
//! use grainbreak_dem::{crush, Params};
//! use grainbreak_morph::TriMesh;
//! // A 1 mm octahedron (a point-loaded grain), 12 blocks.
//! let r = 0.5e-3;
//! let v = vec![[r, 0., 0.], [-r, 0., 0.], [0., r, 0.], [0., -r, 0.], [0., 0., r], [0., 0., -r]];
//! let t = vec![[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
//! let mesh = TriMesh { vertices: v, triangles: t };
//! let p = Params { n_blocks: 12, ..Params::default() };
//! let run = crush::crush(&mesh, &p, |_| {}).unwrap();
//! // sigma_f = F / d^2 with d the platen gap at first contact.
//! let s = &run.outcome.summary;
//! assert!((s.sigma_f_pa - s.peak_force_n / (s.d_platen_m * s.d_platen_m)).abs() < 1e-6 * s.sigma_f_pa);
//! ```

use crate::error::DemError;
use crate::geometry::pose::{check_grain_size, pose_grain};
use crate::model::build_block_model;
use crate::output::{finish, CrushOutcome};
use crate::run::{Crusher, Progress, StopReason};
use crate::Params;
use grainbreak_morph::TriMesh;

/// What went wrong, by stage (each keeps the crusher's own error as its source).
#[derive(Debug, thiserror::Error)]
pub enum CrushError {
    /// The grain mesh was refused.
    #[error("grain: {0}")]
    Grain(#[source] DemError),
    /// The block model could not be built.
    #[error("block model: {0}")]
    Model(#[source] DemError),
    /// The crusher could not be set up (parameters, time step).
    #[error("crusher: {0}")]
    Setup(#[source] DemError),
    /// The run failed (instability, interruption).
    #[error("crush: {0}")]
    Run(#[source] DemError),
}

/// A finished crush: the crusher in its final state (rows, breaks, frames), why it stopped,
/// the outcome (summary and fragments) and the wall time of the run itself, s.
pub struct CrushRun {
    /// The crusher in its final state.
    pub crusher: Crusher,
    /// Why the run stopped.
    pub stop: StopReason,
    /// Peak force, strength, fragments.
    pub outcome: CrushOutcome,
    /// Wall time of the run itself (s).
    pub wall_s: f64,
}

/// Pose `mesh` (metres, any pose), check its size and build a crusher ready to run.
pub fn prepare(mesh: &TriMesh, p: &Params) -> Result<Crusher, CrushError> {
    let (posed, _) = pose_grain(mesh);
    check_grain_size(&posed).map_err(CrushError::Grain)?;
    let model = build_block_model(&posed, p).map_err(CrushError::Model)?;
    Crusher::new(model, p.clone()).map_err(CrushError::Setup)
}

/// Run a prepared crusher to its end and collect the outcome; `progress` is called at every
/// recorded row.
pub fn run(c: Crusher, mut progress: impl FnMut(&Progress)) -> Result<CrushRun, CrushError> {
    run_until(c, |p| {
        progress(p);
        true
    })
}

/// [`run`] with a callback that may stop the crush by returning `false`
/// ([`DemError::Interrupted`] inside [`CrushError::Run`]).
pub fn run_until(
    mut c: Crusher,
    progress: impl FnMut(&Progress) -> bool,
) -> Result<CrushRun, CrushError> {
    let t = std::time::Instant::now();
    let stop = c.run_until(progress).map_err(CrushError::Run)?;
    let wall_s = t.elapsed().as_secs_f64();
    let outcome = finish(&c, stop, wall_s, rayon::current_num_threads());
    Ok(CrushRun {
        crusher: c,
        stop,
        outcome,
        wall_s,
    })
}

/// [`prepare`] then [`run`]: the whole crush of `mesh` with `p`.
pub fn crush(
    mesh: &TriMesh,
    p: &Params,
    progress: impl FnMut(&Progress),
) -> Result<CrushRun, CrushError> {
    run(prepare(mesh, p)?, progress)
}
