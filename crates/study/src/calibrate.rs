//! Calibration of the bond strengths to a target Weibull characteristic strength, as the
//! paper calibrates its PFC model to the lab's sigma_0 (50.65 MPa lab, 51.38 MPa simulated,
//! Section 3.3 / Fig. 9a).
//!
//! The knob is one factor k applied to both bond strengths (tensile strength and cohesion),
//! keeping their ratio, the stiffnesses and the geometry as given. With linear elastic bonds,
//! linear frictional contacts and Coulomb friction, every force in a quasi-static crush is
//! proportional to the platen displacement, and both failure criteria scale with k: the
//! whole force-displacement curve stretches by k in both axes, so sigma_0(k) is close to
//! k sigma_0(1) (inertia and damping break the exact scaling slightly). The search is
//! therefore a secant iteration on log sigma_0 against log k, started with the proportional
//! step (rounds it needs: docs/decisions.md, "Measurements behind code choices").
//!
//! Every round's per-grain results are cached on disk (atomically) under the factor, so an
//! interrupted calibration resumes without crushing a grain twice: the factor sequence is a
//! deterministic function of the results.

use grainbreak_dem::Params;
use grainbreak_morph::TriMesh;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Options of [`calibrate`].
#[derive(Clone, Debug)]
pub struct CalibrateOptions {
    /// Target Weibull characteristic strength sigma_0, Pa.
    pub target_sigma0_pa: f64,
    /// Stop when |sigma_0 / target - 1| is below this (default 0.02).
    pub tolerance: f64,
    /// At most this many rounds (each crushes every grain).
    pub max_rounds: usize,
    /// Diameter in sigma_f = F / d^2: the platen gap (true) or d_eq (false).
    pub platen_gap: bool,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            target_sigma0_pa: 51.38e6,
            tolerance: 0.02,
            max_rounds: 6,
            platen_gap: true,
        }
    }
}

impl CalibrateOptions {
    /// The checks [`calibrate`] makes before any work, for callers that must validate before
    /// they create output folders.
    pub fn validate(&self, n_grains: usize, base: &Params) -> Result<(), CalibrateError> {
        if !(self.target_sigma0_pa.is_finite() && self.target_sigma0_pa > 0.0) {
            return Err(bad(format!(
                "target sigma_0 must be a positive stress, not {} Pa",
                self.target_sigma0_pa
            )));
        }
        if !(self.tolerance > 0.0 && self.tolerance < 0.5) {
            return Err(bad("tolerance must be in (0, 0.5)"));
        }
        if self.max_rounds == 0 || self.max_rounds > 20 {
            return Err(bad("max_rounds must be in 1..=20"));
        }
        if n_grains < 2 {
            return Err(bad(format!(
                "{n_grains} grain(s): a Weibull sigma_0 needs at least 2"
            )));
        }
        base.validate().map_err(|e| bad(e.to_string()))
    }
}

/// One round: the factor tried and the Weibull fit of the strengths it gave.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Round {
    /// Factor applied to both bond strengths.
    pub factor: f64,
    /// Weibull sigma_0 of the strengths (Pa).
    pub sigma0_pa: f64,
    /// Weibull modulus of the strengths.
    pub m: f64,
    /// Grains crushed.
    pub n: usize,
    /// Grains whose crush failed.
    pub n_failed: usize,
    /// The strengths sigma_f (Pa).
    pub strengths_pa: Vec<f64>,
}

/// Result of a calibration.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Calibration {
    /// The sigma_0 aimed at (Pa).
    pub target_sigma0_pa: f64,
    /// The factor found.
    pub factor: f64,
    /// Calibrated bond tensile strength (Pa).
    pub bond_tensile_strength_pa: f64,
    /// Calibrated bond cohesion (Pa).
    pub bond_cohesion_pa: f64,
    /// sigma_0 of the last round (Pa).
    pub achieved_sigma0_pa: f64,
    /// Weibull modulus of the last round.
    pub achieved_m: f64,
    /// Whether the last round was within the tolerance.
    pub converged: bool,
    /// Every round, in order.
    pub rounds: Vec<Round>,
}

/// Why a calibration could not run.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// The calibration could not run or find a factor; the message says why.
    #[error("calibrate: {0}")]
    Bad(String),
}

fn bad(s: impl Into<String>) -> CalibrateError {
    CalibrateError::Bad(s.into())
}

/// One grain's cached strength; `fingerprint` covers everything the strength depends on
/// (parameters after scaling, mesh, label, diameter rule), so a cache left by another
/// configuration in the same folder is recomputed, never reused.
#[derive(Serialize, Deserialize)]
struct Cached {
    sigma_f_pa: f64,
    fingerprint: String,
}

fn fingerprint(p: &Params, mesh: &TriMesh, label: u32, platen_gap: bool) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    serde_json::to_string(p).unwrap_or_default().hash(&mut h);
    label.hash(&mut h);
    platen_gap.hash(&mut h);
    for v in &mesh.vertices {
        for c in v {
            c.to_bits().hash(&mut h);
        }
    }
    mesh.triangles.hash(&mut h);
    format!("{:016x}", h.finish())
}

/// Crush one grain with `params` and return its strength, Pa.
fn strength(mesh: &TriMesh, params: &Params, platen_gap: bool) -> Result<f64, String> {
    let run = grainbreak_dem::crush(mesh, params, |_| {}).map_err(|e| e.to_string())?;
    let s = run.outcome.summary;
    let d = if platen_gap { s.d_platen_m } else { s.d_eq_m };
    let sf = s.peak_force_n / (d * d);
    if sf.is_finite() && sf > 0.0 {
        Ok(sf)
    } else {
        Err(format!("no usable peak force ({} N)", s.peak_force_n))
    }
}

/// A grain to calibrate on: its label (which fixes its block seed, as in a study) and its
/// mesh in metres.
pub type CalGrain<'a> = (u32, &'a TriMesh);

/// Crush every grain with the bond strengths scaled by `k`; per-grain results are cached in
/// `cache/k_<k>/label_<l>.json`.
fn round(
    grains: &[CalGrain],
    base: &Params,
    k: f64,
    opts: &CalibrateOptions,
    cache: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<Round, CalibrateError> {
    let mut p = base.clone();
    p.bond_tensile_strength_pa *= k;
    p.bond_cohesion_pa *= k;
    let dir = cache.join(format!("k_{k:.9}"));
    std::fs::create_dir_all(&dir).map_err(|e| bad(format!("{}: {e}", dir.display())))?;
    let results: Vec<Result<f64, String>> = grains
        .par_iter()
        .map(|&(label, mesh)| {
            let mut gp = p.clone();
            // Each grain its own blocks, fixed by its label, identical in every round.
            gp.seed = base.seed.wrapping_add(label as u64);
            let fp = fingerprint(&gp, mesh, label, opts.platen_gap);
            let f = dir.join(format!("label_{label:05}.json"));
            if let Some(c) = std::fs::read_to_string(&f)
                .ok()
                .and_then(|s| serde_json::from_str::<Cached>(&s).ok())
                .filter(|c| c.fingerprint == fp)
            {
                tick();
                return Ok(c.sigma_f_pa);
            }
            let r = strength(mesh, &gp, opts.platen_gap);
            if let Ok(s) = r {
                let c = Cached {
                    sigma_f_pa: s,
                    fingerprint: fp,
                };
                let text = serde_json::to_string(&c).unwrap_or_default();
                let _ = grainbreak_volume::atomic::write_atomic_bytes(&f, text.as_bytes());
            }
            tick();
            r
        })
        .collect();
    let strengths: Vec<f64> = results
        .iter()
        .filter_map(|r| r.as_ref().ok().copied())
        .collect();
    let n_failed = results.len() - strengths.len();
    if strengths.len() < 2 {
        return Err(bad(format!(
            "only {} of {} grains crushed at factor {k}: a Weibull fit needs 2 ({})",
            strengths.len(),
            results.len(),
            results
                .iter()
                .filter_map(|r| r.as_ref().err().cloned())
                .collect::<Vec<_>>()
                .join("; ")
        )));
    }
    let w = grainbreak_stats::weibull_fit(&strengths, &grainbreak_stats::WeibullOptions::default())
        .map_err(|e| bad(format!("Weibull fit at factor {k}: {e}")))?;
    Ok(Round {
        factor: k,
        sigma0_pa: w.sigma0,
        m: w.m,
        n: w.n,
        n_failed,
        strengths_pa: strengths,
    })
}

/// The next factor to try. Once the target is bracketed (one round below it, one above),
/// interpolate in (ln k, ln sigma_0) between the closest bracketing rounds, which keeps the
/// bracket (regula falsi) even though sigma_0(k) is noisy; before that, step from the last
/// round along the secant of the last two (the proportional step, slope 1, when there is
/// one round or no usable slope).
fn next_factor(rounds: &[Round], target: f64) -> f64 {
    let lt = target.ln();
    let below = rounds
        .iter()
        .filter(|r| r.sigma0_pa < target)
        .max_by(|a, b| a.sigma0_pa.total_cmp(&b.sigma0_pa));
    let above = rounds
        .iter()
        .filter(|r| r.sigma0_pa > target)
        .min_by(|a, b| a.sigma0_pa.total_cmp(&b.sigma0_pa));
    if let (Some(lo), Some(hi)) = (below, above) {
        let (x0, y0) = (lo.factor.ln(), lo.sigma0_pa.ln());
        let (x1, y1) = (hi.factor.ln(), hi.sigma0_pa.ln());
        let t = ((lt - y0) / (y1 - y0)).clamp(0.1, 0.9);
        return (x0 + t * (x1 - x0)).exp();
    }
    let n = rounds.len();
    let last = &rounds[n - 1];
    let slope = if n >= 2 {
        let prev = &rounds[n - 2];
        let s = (last.sigma0_pa.ln() - prev.sigma0_pa.ln()) / (last.factor.ln() - prev.factor.ln());
        if s.is_finite() && s > 0.2 && s < 5.0 {
            s
        } else {
            1.0
        }
    } else {
        1.0
    };
    let step = ((lt - last.sigma0_pa.ln()) / slope).clamp(-3.0, 3.0);
    (last.factor.ln() + step).exp()
}

/// Scale the bond strengths of `base` until the Weibull sigma_0 (maximum likelihood) of the
/// simulated strengths of `grains` is within `opts.tolerance` of the target. `work` holds
/// the per-round cache (resumable). `tick` is called once per grain crushed or read back.
pub fn calibrate(
    grains: &[CalGrain],
    base: &Params,
    opts: &CalibrateOptions,
    work: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<Calibration, CalibrateError> {
    opts.validate(grains.len(), base)?;
    let target = opts.target_sigma0_pa;
    let mut rounds: Vec<Round> = Vec::new();
    let mut k = 1.0;
    for _ in 0..opts.max_rounds {
        let r = round(grains, base, k, opts, work, tick)?;
        let done = (r.sigma0_pa / target - 1.0).abs() < opts.tolerance;
        rounds.push(r);
        if done {
            break;
        }
        k = next_factor(&rounds, target);
        // Rounded so the cache folder name is reproducible.
        k = (k * 1e9).round() / 1e9;
    }
    let best = rounds
        .iter()
        .min_by(|a, b| {
            (a.sigma0_pa / target - 1.0)
                .abs()
                .total_cmp(&(b.sigma0_pa / target - 1.0).abs())
        })
        .cloned()
        .ok_or_else(|| bad("no round ran"))?;
    Ok(Calibration {
        target_sigma0_pa: target,
        factor: best.factor,
        bond_tensile_strength_pa: base.bond_tensile_strength_pa * best.factor,
        bond_cohesion_pa: base.bond_cohesion_pa * best.factor,
        achieved_sigma0_pa: best.sigma0_pa,
        achieved_m: best.m,
        converged: (best.sigma0_pa / target - 1.0).abs() < opts.tolerance,
        rounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(factor: f64, sigma0_pa: f64) -> Round {
        Round {
            factor,
            sigma0_pa,
            m: 3.0,
            n: 3,
            n_failed: 0,
            strengths_pa: vec![],
        }
    }

    #[test]
    fn proportional_step_then_secant_then_bracket() {
        // One round: sigma_0 taken as proportional to k.
        assert!((next_factor(&[r(1.0, 10e6)], 5e6) - 0.5).abs() < 1e-12);
        // Two rounds both above: the secant of sigma_0 ~ k^2 lands exactly on the target.
        // sigma_0 = 10 MPa k^2 at k = 1 and 0.5; the target 10 MPa (0.25)^2 gives k = 0.25.
        let k = next_factor(&[r(1.0, 10e6), r(0.5, 2.5e6)], 0.625e6);
        assert!((k - 0.25).abs() < 1e-12, "{k}");
        // Bracketed: interpolation stays between the bracketing factors.
        let k = next_factor(&[r(1.0, 10e6), r(0.5, 4e6), r(0.8, 9e6)], 6e6);
        assert!(k > 0.5 && k < 0.8, "{k}");
    }
}
