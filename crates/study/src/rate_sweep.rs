//! The loading-rate sweep (paper Fig. 5): one grain crushed again at several platen
//! velocities, to show that the chosen velocity is slow enough for the peak force to be
//! rate-independent (the paper found 0.2 % between 0.1 and 0.4 m/s and used 0.04 m/s).
//!
//! Every run uses the grain's own block model (same seed as its study crush), so the
//! velocity is the only difference between curves. Runs are written to
//! `rate_sweep/v_<velocity>/` with the same atomic result file and fingerprint as a study
//! grain, so `--resume` keeps finished velocities.

use crate::config::StudyConfig;
use crate::grain_crush::{crush_grain, previous_result, write_result, GrainJobResult};
use crate::results::Curve;
use grainbreak_morph::{BoxCountOptions, TriMesh};
use rayon::prelude::*;
use std::path::Path;

/// Curves of a sweep, sorted by velocity, and the runs that failed.
#[derive(Clone, Debug, Default)]
pub struct SweepOutcome {
    /// (platen velocity m/s, curve), by velocity.
    pub curves: Vec<(f64, Curve)>,
    /// Runs that failed, one message each.
    pub errors: Vec<String>,
    /// The grain swept, if any.
    pub label: Option<u32>,
}

/// Pick the swept grain among `candidates` (label, d_eq, mesh): the configured label, or the
/// smallest grain (cheapest: the critical time step and the displacement to failure both
/// scale with size).
fn pick<'a>(
    cfg: &StudyConfig,
    candidates: &[(u32, f64, &'a TriMesh)],
) -> Option<(u32, &'a TriMesh)> {
    if cfg.rate_sweep.label > 0 {
        return candidates
            .iter()
            .find(|c| c.0 == cfg.rate_sweep.label)
            .map(|c| (c.0, c.2));
    }
    candidates
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
        .map(|c| (c.0, c.2))
}

/// Run the sweep of `cfg.rate_sweep` (nothing when no velocities are given).
pub fn run_rate_sweep(
    cfg: &StudyConfig,
    candidates: &[(u32, f64, &TriMesh)],
    pitch_m: f64,
    bc: &BoxCountOptions,
    out: &Path,
    resume: bool,
    progress: &crate::progress::Progress,
) -> SweepOutcome {
    let mut o = SweepOutcome::default();
    let v = &cfg.rate_sweep.velocities_m_s;
    if v.is_empty() {
        return o;
    }
    let Some((label, mesh)) = pick(cfg, candidates) else {
        o.errors.push(if cfg.rate_sweep.label > 0 {
            format!(
                "rate_sweep.label = {} is not among the selected grains",
                cfg.rate_sweep.label
            )
        } else {
            "no grain was selected for crushing, so there is no grain to sweep".into()
        });
        return o;
    };
    o.label = Some(label);
    let pb = progress.stage(v.len() as u64, "rate sweep");
    let runs: Vec<(f64, Result<Curve, String>)> = v
        .par_iter()
        .map(|&vel| {
            let mut params = cfg.crush.clone();
            params.platen_velocity_m_s = vel;
            params.seed = cfg.crush.seed.wrapping_add(label as u64);
            let dir = out.join("rate_sweep").join(format!("v_{vel:.4}_m_s"));
            let fp = crate::grain_crush::fingerprint_of(&params, cfg, mesh, label);
            let path = dir.join("result.json");
            if let Some(prev) = resume.then(|| previous_result(&path, &fp)).flatten() {
                pb.inc(1);
                return (vel, Ok(prev.crush.curve));
            }
            let r = std::fs::create_dir_all(&dir)
                .map_err(|e| e.to_string())
                .and_then(|_| {
                    crush_grain(
                        label,
                        mesh,
                        &params,
                        crate::reconstruct::fd_grid(cfg, pitch_m),
                        bc,
                        false,
                        cfg.strength.diameter == "d-eq",
                        &dir,
                    )
                })
                .and_then(|(crush, fragments, _, _)| {
                    let res = GrainJobResult {
                        label,
                        fingerprint: fp,
                        crush,
                        fragments,
                        rendering: None,
                        view: None,
                    };
                    write_result(&path, &res)?;
                    Ok(res.crush.curve)
                });
            pb.inc(1);
            (vel, r)
        })
        .collect();
    pb.finish_and_clear();
    for (vel, r) in runs {
        match r {
            Ok(mut c) => {
                c.name = format!("grain {label}, {vel} m/s");
                o.curves.push((vel, c));
            }
            Err(e) => o.errors.push(format!("grain {label} at {vel} m/s: {e}")),
        }
    }
    o.curves.sort_by(|a, b| a.0.total_cmp(&b.0));
    o
}
