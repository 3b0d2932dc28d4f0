//! Output files of a crush, all written atomically (temporary file in the same directory, then
//! rename), so an interrupted run never leaves a complete-looking partial file.
//!
//! * `force_displacement.csv`: step, time_s, gap_m, displacement_m, force_top_n,
//!   force_bottom_n, kinetic_j, strain_j, broken_tension, broken_shear
//! * `summary.json`: peak force, displacement at peak, d (platen gap and volume-equivalent),
//!   sigma_f = F_peak / d_platen^2, counts, checks, timings, every parameter and the seed
//! * `bond_breaks.csv`, `fragments.csv` (strict bond graph) and `fragments_loose.csv`
//! * `fragments/fragment_NNN.ply`: each fragment's surface
//! * ParaView, VTK XML ([`vtk`]): `blocks_before.vtu`, `blocks_after.vtu` (block faces as
//!   polygon cells with block id, fragment id as in `fragments.csv`, displacement),
//!   `bonds_after.vtp` (lines with state and stresses), `platens_after.vtp`, and with
//!   `vtk_every > 0` the time series `crush.pvd` over `frames/{blocks,bonds,platens}_*.{vtu,vtp}`
//!   to the last step.

use crate::error::DemError;
use crate::fragments::{fragments, Fragment};
use crate::model::params::Params;
use crate::model::ModelReport;
use crate::run::{Crusher, QuasiStatic, StopReason};
use glam::{DQuat, DVec3};
use grainbreak_morph::TriMesh;
use serde::Serialize;
use std::io::Write;
use std::path::Path;

pub mod vtk;

/// Write `path` atomically through `f` (grainbreak_volume's writer: temp file, sync, rename;
/// the temp file is removed on every error path).
pub fn write_atomic(
    path: &Path,
    f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), DemError> {
    grainbreak_volume::atomic::write_atomic_io(path, |w| f(w)).map_err(|e| DemError::Io {
        path: path.display().to_string(),
        source: e,
    })
}

/// Fragment counts of one definition.
#[derive(Clone, Debug, Serialize)]
pub struct FragmentCounts {
    /// Fragments.
    pub n_fragments: usize,
    /// Primary fragments (at least `primary_fragment_ratio` of the grain).
    pub n_primary_fragments: usize,
    /// Fragments of a single block with no intact bond.
    pub n_isolated_blocks: usize,
    /// Volumes of the primary fragments, largest first (m^3).
    pub primary_volumes_m3: Vec<f64>,
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct CrushSummary {
    /// Peak platen force F_f (N).
    pub peak_force_n: f64,
    /// Platen closure at the peak (m).
    pub displacement_at_peak_m: f64,
    /// Initial platen gap (the d of sigma_f, as in the paper).
    pub d_platen_m: f64,
    /// Volume-equivalent diameter of the block assembly.
    pub d_eq_m: f64,
    /// F_peak / d_platen^2.
    pub sigma_f_pa: f64,
    /// Blocks of the model.
    pub n_blocks: usize,
    /// Bonds of the model.
    pub n_bonds: usize,
    /// Bonds broken at the end.
    pub n_broken: usize,
    /// Of them, broken in tension.
    pub n_broken_tension: usize,
    /// Of them, broken in shear.
    pub n_broken_shear: usize,
    /// Fragments by the strict intact-bond graph (PFC's definition).
    pub n_fragments: usize,
    /// Primary fragments by the strict definition.
    pub n_primary_fragments: usize,
    /// Fragment counts by the strict intact-bond graph.
    pub fragments_strict: FragmentCounts,
    /// Fragments ignoring intact bonds that carry negligible stress.
    pub fragments_loose: FragmentCounts,
    /// Why the run stopped.
    pub stop_reason: StopReason,
    /// Which rule declared the failure (`force_drop` or `split`), null without failure.
    pub failure_rule: Option<crate::run::FailureRule>,
    /// Smallest time step used (s); the step follows the platen contacts (see
    /// `Crusher::dt_bonds_crit_s`).
    pub dt_s: f64,
    /// Mean time step (simulated time / steps).
    pub dt_mean_s: f64,
    /// Critical step with a platen contact on every block (s).
    pub dt_crit_s: f64,
    /// Critical step of the bonded assembly without platens (s).
    pub dt_bonds_crit_s: f64,
    /// Steps run.
    pub steps: u64,
    /// Simulated time (s).
    pub simulated_time_s: f64,
    /// Wall time of the run (s).
    pub wall_s: f64,
    /// Steps per wall-clock second.
    pub steps_per_s: f64,
    /// Bond and contact evaluations per wall-clock second.
    pub interaction_updates_per_s: f64,
    /// Threads the run used.
    pub threads: usize,
    /// Rebuilds of the Verlet neighbour list.
    pub verlet_rebuilds: u64,
    /// Wall time of each stage of the step, s (profiling; varies from run to run).
    pub stage_seconds: crate::run::StageSeconds,
    /// Quasi-static checks (energy ratios, platen force balance).
    pub quasi_static: QuasiStatic,
    /// The block model's consistency figures.
    pub model: ModelReport,
    /// Seed of the Voronoi seeds.
    pub seed: u64,
    /// The parameters of the run.
    pub params: Params,
}

/// Everything a finished crush produced.
pub struct CrushOutcome {
    /// The summary (`summary.json`).
    pub summary: CrushSummary,
    /// Fragments by the strict definition, largest first.
    pub fragments: Vec<Fragment>,
    /// Fragment index of each block.
    pub block_fragment: Vec<usize>,
    /// Fragments ignoring intact bonds with negligible stress.
    pub fragments_loose: Vec<Fragment>,
}

fn counts(fr: &[Fragment]) -> FragmentCounts {
    FragmentCounts {
        n_fragments: fr.len(),
        n_primary_fragments: fr.iter().filter(|f| f.primary).count(),
        n_isolated_blocks: fr.iter().filter(|f| f.blocks.len() == 1).count(),
        primary_volumes_m3: fr
            .iter()
            .filter(|f| f.primary)
            .map(|f| f.volume_m3)
            .collect(),
    }
}

/// Assemble the summary and fragments of a finished run.
pub fn finish(c: &Crusher, stop: StopReason, wall_s: f64, threads: usize) -> CrushOutcome {
    let (pos, rot) = c.poses();
    let gv = c.model.report.block_volume_m3;
    let pr = c.p.primary_fragment_ratio;
    let (frs, bf) = fragments(&c.model.blocks, &pos, &rot, &c.intact_edges(false), gv, pr);
    let (frl, _) = fragments(&c.model.blocks, &pos, &rot, &c.intact_edges(true), gv, pr);
    let strict = counts(&frs);
    let summary = CrushSummary {
        peak_force_n: c.monitor.peak_force_n,
        displacement_at_peak_m: c.monitor.peak_closure_m,
        d_platen_m: c.gap0_m,
        d_eq_m: crate::geometry::pose::d_eq(gv),
        sigma_f_pa: c.monitor.peak_force_n / (c.gap0_m * c.gap0_m),
        n_blocks: c.model.blocks.len(),
        n_bonds: c.model.bonds.len(),
        n_broken: c.n_tension + c.n_shear,
        n_broken_tension: c.n_tension,
        n_broken_shear: c.n_shear,
        n_fragments: strict.n_fragments,
        n_primary_fragments: strict.n_primary_fragments,
        fragments_strict: strict,
        fragments_loose: counts(&frl),
        stop_reason: stop,
        failure_rule: c.monitor.failure_rule,
        dt_s: if c.dt_min_s.is_finite() {
            c.dt_min_s
        } else {
            c.dt_s
        },
        dt_mean_s: c.time_s / (c.step_count.max(1) as f64),
        dt_crit_s: c.dt_crit_s,
        dt_bonds_crit_s: c.dt_bonds_crit_s,
        steps: c.step_count,
        simulated_time_s: c.time_s,
        wall_s,
        steps_per_s: c.step_count as f64 / wall_s.max(1e-9),
        interaction_updates_per_s: c.counters.interaction_updates as f64 / wall_s.max(1e-9),
        threads,
        verlet_rebuilds: c.counters.rebuilds,
        stage_seconds: c.counters.stage_seconds,
        quasi_static: c.quasi_static(),
        model: c.model.report.clone(),
        seed: c.p.seed,
        params: c.p.clone(),
    };
    CrushOutcome {
        summary,
        fragments: frs,
        block_fragment: bf,
        fragments_loose: frl,
    }
}

fn csv_err(path: &Path) -> impl Fn(csv::Error) -> DemError + '_ {
    move |e| DemError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
}

fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<(), DemError> {
    let mut buf = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut buf);
        for r in rows {
            w.serialize(r).map_err(csv_err(path))?;
        }
        w.flush().map_err(|e| DemError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
    }
    write_atomic(path, |w| w.write_all(&buf))
}

/// One row of `fragments.csv`.
#[derive(Serialize)]
pub struct FragmentRow {
    /// Fragment index.
    pub id: usize,
    /// Blocks in it.
    pub blocks: usize,
    /// Volume (m³).
    pub volume_m3: f64,
    /// Volume-equivalent diameter (m).
    pub d_eq_m: f64,
    /// Centroid x (m).
    pub centroid_x_m: f64,
    /// Centroid y (m).
    pub centroid_y_m: f64,
    /// Centroid z (m).
    pub centroid_z_m: f64,
    /// Largest principal extent (m).
    pub a_m: f64,
    /// Intermediate extent (m).
    pub b_m: f64,
    /// Smallest extent (m).
    pub c_m: f64,
    /// Surface area (m²).
    pub area_m2: f64,
    /// Wadell sphericity.
    pub si: f64,
    /// Whether it is a primary fragment.
    pub primary: bool,
}

/// The rows of `fragments.csv` for these fragments.
pub fn fragment_rows(fr: &[Fragment]) -> Vec<FragmentRow> {
    fr.iter()
        .map(|f| FragmentRow {
            id: f.id,
            blocks: f.blocks.len(),
            volume_m3: f.volume_m3,
            d_eq_m: f.d_eq_m,
            centroid_x_m: f.centroid_m[0],
            centroid_y_m: f.centroid_m[1],
            centroid_z_m: f.centroid_m[2],
            a_m: f.a_m,
            b_m: f.b_m,
            c_m: f.c_m,
            area_m2: f.area_m2,
            si: f.si,
            primary: f.primary,
        })
        .collect()
}

/// ASCII PLY of a triangle mesh.
pub fn write_ply(path: &Path, m: &TriMesh) -> Result<(), DemError> {
    write_atomic(path, |w| {
        writeln!(
            w,
            "ply\nformat ascii 1.0\ncomment grainbreak fragment surface (m)"
        )?;
        writeln!(
            w,
            "element vertex {}\nproperty double x\nproperty double y\nproperty double z",
            m.vertices.len()
        )?;
        writeln!(
            w,
            "element face {}\nproperty list uchar int vertex_indices\nend_header",
            m.triangles.len()
        )?;
        for v in &m.vertices {
            writeln!(w, "{:.9e} {:.9e} {:.9e}", v[0], v[1], v[2])?;
        }
        for t in &m.triangles {
            writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?;
        }
        Ok(())
    })
}

/// Write every output of a finished crush into `dir` (created if missing).
pub fn write_outputs(dir: &Path, c: &Crusher, out: &CrushOutcome) -> Result<(), DemError> {
    let io = |e: std::io::Error| DemError::Io {
        path: dir.display().to_string(),
        source: e,
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    // summary.json is the run's completion mark: an older one is removed first and the new
    // one written last, so a folder whose files are from a crashed write has none.
    match std::fs::remove_file(dir.join("summary.json")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io(e)),
        _ => {}
    }
    write_csv(&dir.join("force_displacement.csv"), &c.recorder.rows)?;
    write_csv(&dir.join("bond_breaks.csv"), &c.recorder.breaks)?;
    write_csv(&dir.join("fragments.csv"), &fragment_rows(&out.fragments))?;
    write_csv(
        &dir.join("fragments_loose.csv"),
        &fragment_rows(&out.fragments_loose),
    )?;
    // Fragment surfaces: the closed union of each fragment's blocks (area = fragments.csv).
    let (pos, rot) = c.poses();
    let fdir = dir.join("fragments");
    std::fs::create_dir_all(&fdir).map_err(io)?;
    for f in &out.fragments {
        write_ply(&fdir.join(format!("fragment_{:03}.ply", f.id)), &f.surface)?;
    }
    // ParaView (VTK XML): before and after, then the time series if recorded.
    let (p0, q0): (Vec<DVec3>, Vec<DQuat>) = c.model.blocks.iter().map(|b| (b.x0_m, b.q0)).unzip();
    let zeros = vec![0u32; c.model.blocks.len()];
    vtk::write_blocks_vtu(&dir.join("blocks_before.vtu"), c, &p0, &q0, &zeros)?;
    // After: fragment ids as in fragments.csv (by decreasing volume).
    let frag: Vec<u32> = out.block_fragment.iter().map(|&f| f as u32).collect();
    vtk::write_blocks_vtu(&dir.join("blocks_after.vtu"), c, &pos, &rot, &frag)?;
    let now = c.frame_now();
    let bf = vtk::BondFrame {
        state: &now.bond_state,
        sigma_pa: &now.bond_sigma_pa,
        tau_pa: &now.bond_tau_pa,
    };
    vtk::write_bonds_vtp(&dir.join("bonds_after.vtp"), c, &pos, &bf)?;
    vtk::write_platens_vtp(
        &dir.join("platens_after.vtp"),
        c,
        [now.z_bot_m, now.z_top_m],
        [now.force_bottom_n, now.force_top_n],
    )?;
    if !c.recorder.frames.is_empty() {
        vtk::write_time_series(dir, c, &c.recorder.frames)?;
    }
    let json =
        serde_json::to_string_pretty(&out.summary).map_err(|e| DemError::Config(e.to_string()))?;
    write_atomic(&dir.join("summary.json"), |w| w.write_all(json.as_bytes()))
}
