//! The study's optional calibration stage (`[calibrate]`): the bond strengths are scaled on
//! part of the selected grains until their Weibull sigma_0 matches a target, as the paper
//! calibrates its PFC model to the lab (Section 3.3), and every selected grain is then crushed
//! with the calibrated strengths; the grains not used for calibration validate it.
//!
//! Invariants: the split is a function of the grains' sizes and labels only (rank by d_eq,
//! then label), so the two halves span the same size range and do not depend on file order
//! or thread count; the calibration crushes each grain with the same seed rule as the crush
//! stage (`crush.seed + label`), so a calibration grain's study strength equals its strength in
//! the round whose factor was kept; the per-round cache carries a fingerprint of what each
//! strength depends on, so `--resume` never reuses a strength of another configuration.

use crate::calibrate::{calibrate, CalGrain, CalibrateOptions, Calibration};
use crate::config::StudyConfig;
use crate::error::StudyError;
use crate::progress::Progress;
use grainbreak_dem::Params;
use grainbreak_morph::TriMesh;
use std::path::Path;

pub use crate::results::StudyCalibration;

/// Split `(label, d_eq)` by size rank (smallest first, ties by label): "odd" gives ranks
/// 1, 3, 5, ... to calibration and the even ranks to validation, "even" the reverse, "all"
/// everything to calibration.
pub fn split_by_size(grains: &[(u32, f64)], rule: &str) -> (Vec<u32>, Vec<u32>) {
    let mut g = grains.to_vec();
    g.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let (mut cal, mut val) = (Vec::new(), Vec::new());
    for (rank0, (label, _)) in g.into_iter().enumerate() {
        let odd_rank = rank0 % 2 == 0;
        let to_cal = match rule {
            "all" => true,
            "even" => !odd_rank,
            _ => odd_rank,
        };
        if to_cal {
            cal.push(label)
        } else {
            val.push(label)
        }
    }
    (cal, val)
}

/// The strengths of `base` scaled by the calibrated factor.
pub fn calibrated_params(base: &Params, c: &Calibration) -> Params {
    let mut p = base.clone();
    p.bond_tensile_strength_pa = c.bond_tensile_strength_pa;
    p.bond_cohesion_pa = c.bond_cohesion_pa;
    p
}

/// Run the calibration of `cfg.calibrate` on `candidates` (label, d_eq m, mesh in metres)
/// when a target is set: `None` without one. Writes `calibration/calibration.json` and
/// `calibration/crush_calibrated.toml` (atomically) and keeps the round cache in
/// `calibration/cache/`. A calibration that does not reach the tolerance keeps its best
/// round and says so (`converged: false`): the study goes on and the report shows it.
pub fn run_calibration(
    cfg: &StudyConfig,
    candidates: &[(u32, f64, &TriMesh)],
    out: &Path,
    progress: &Progress,
) -> Result<Option<(Params, StudyCalibration)>, StudyError> {
    let stage = crate::error::stage::<String>("calibrate");
    let Some(target) = &cfg.calibrate.target_sigma0 else {
        return Ok(None);
    };
    let target = grainbreak_volume::units::parse_stress_pa(target)
        .map_err(|e| stage(format!("target_sigma0: {e}")))?;
    let sizes: Vec<(u32, f64)> = candidates.iter().map(|c| (c.0, c.1)).collect();
    let (cal_labels, val_labels) = split_by_size(&sizes, &cfg.calibrate.grains);
    let cal: Vec<CalGrain> = cal_labels
        .iter()
        .filter_map(|l| candidates.iter().find(|c| c.0 == *l).map(|c| (c.0, c.2)))
        .collect();
    let opts = CalibrateOptions {
        target_sigma0_pa: target,
        tolerance: cfg.calibrate.tolerance,
        max_rounds: cfg.calibrate.max_rounds,
        platen_gap: cfg.strength.diameter == "platen-gap",
    };
    opts.validate(cal.len(), &cfg.crush)
        .map_err(|e| stage(e.to_string()))?;
    let dir = out.join("calibration");
    let pb = progress.stage((cal.len() * opts.max_rounds) as u64, "calibrate");
    let tick = || pb.inc(1);
    let c = calibrate(&cal, &cfg.crush, &opts, &dir.join("cache"), &tick)
        .map_err(|e| stage(e.to_string()))?;
    pb.finish_and_clear();
    let params = calibrated_params(&cfg.crush, &c);
    let json = serde_json::to_string_pretty(&c).map_err(|e| stage(e.to_string()))?;
    grainbreak_volume::atomic::write_atomic_bytes(&dir.join("calibration.json"), json.as_bytes())
        .map_err(|e| stage(e.to_string()))?;
    let toml = format!(
        "# Crusher parameters calibrated by the study to sigma_0 = {:.3} MPa\n\
         # (achieved {:.3} MPa, m = {:.3}, {} calibration grains; bond strengths x {:.4}{}).\n{}",
        target / 1e6,
        c.achieved_sigma0_pa / 1e6,
        c.achieved_m,
        cal.len(),
        c.factor,
        if c.converged { "" } else { "; NOT converged" },
        params.to_toml()
    );
    grainbreak_volume::atomic::write_atomic_bytes(
        &dir.join("crush_calibrated.toml"),
        toml.as_bytes(),
    )
    .map_err(|e| stage(e.to_string()))?;
    Ok(Some((
        params,
        StudyCalibration {
            calibration: c,
            rule: cfg.calibrate.grains.clone(),
            calibration_labels: cal_labels,
            validation_labels: val_labels,
        },
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_alternates_by_size_not_by_label() {
        // Labels in file order with sizes out of order: ranks by size are 4, 2, 1, 3, 5.
        let g = [(1, 3.0), (2, 2.0), (3, 4.0), (4, 1.0), (5, 5.0)];
        assert_eq!(split_by_size(&g, "odd"), (vec![4, 1, 5], vec![2, 3]));
        assert_eq!(split_by_size(&g, "even"), (vec![2, 3], vec![4, 1, 5]));
        assert_eq!(split_by_size(&g, "all").0.len(), 5);
        // Ties in size are ranked by label, so the split does not depend on input order.
        let mut h = [(7, 1.0), (3, 1.0), (5, 1.0)];
        assert_eq!(split_by_size(&h, "odd"), (vec![3, 7], vec![5]));
        h.reverse();
        assert_eq!(split_by_size(&h, "odd"), (vec![3, 7], vec![5]));
    }
}
