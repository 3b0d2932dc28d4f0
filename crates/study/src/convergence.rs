//! Convergence of the crusher's answer with the number of Voronoi cells N_c (issue 14 item 3):
//! every grain x bond-section mode x N_c x seed is crushed once; per (grain, mode, N_c) the mean
//! strength sigma_f, its seed-to-seed coefficient of variation and the mean closure at the peak;
//! per (grain, mode) whether N_c = 500 (the paper's) is converged, i.e.
//! |sigma(1000) - sigma(500)| / sigma(500) < 5 %, and otherwise the smallest N_c whose next
//! level moves the mean by less than 5 %.
//!
//! Invariants: each run is a pure function of (mesh, parameters, N_c, seed) and is cached in
//! `runs/` under a fingerprint of exactly those, written atomically, so an interrupted study
//! resumes without redoing finished runs and the tables do not depend on the thread count.

use grainbreak_dem::model::params::BondSection;
use grainbreak_dem::Params;
use grainbreak_morph::TriMesh;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Relative change of the mean strength below which a level counts as converged.
pub const CONVERGED_REL: f64 = 0.05;

/// What to crush: named grains (metres, any pose), the N_c levels, seeds and section modes,
/// and the other crusher parameters (their `n_blocks`, `seed` and `bond_section` are replaced).
#[derive(Clone, Debug)]
pub struct ConvergenceSpec {
    /// Named grain meshes (metres).
    pub grains: Vec<(String, TriMesh)>,
    /// The N_c levels (Voronoi cells per grain).
    pub n_cells: Vec<usize>,
    /// Seeds of the Voronoi seeds, one crush per seed.
    pub seeds: Vec<u64>,
    /// Bond-section modes.
    pub sections: Vec<BondSection>,
    /// The other crusher parameters.
    pub params: Params,
}

/// One crush.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ConvergenceRun {
    /// Grain name.
    pub grain: String,
    /// Bond-section mode.
    pub section: String,
    /// N_c.
    pub n_cells: usize,
    /// Seed.
    pub seed: u64,
    /// Fingerprint of the inputs (resume key).
    pub fingerprint: String,
    /// Blocks of the model.
    pub n_blocks: usize,
    /// Peak force (N).
    pub peak_force_n: f64,
    /// Strength sigma_f (Pa).
    pub sigma_f_pa: f64,
    /// Platen closure at the peak over the initial gap.
    pub peak_closure_ratio: f64,
    /// Primary fragments.
    pub n_primary_fragments: usize,
    /// Steps run.
    pub steps: u64,
    /// Wall time (s).
    pub wall_s: f64,
}

/// Mean over the seeds of one (grain, section, N_c).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ConvergenceCell {
    /// Grain name.
    pub grain: String,
    /// Bond-section mode.
    pub section: String,
    /// N_c.
    pub n_cells: usize,
    /// Seeds that ran.
    pub n_runs: usize,
    /// Mean strength over the seeds (Pa).
    pub mean_sigma_f_pa: f64,
    /// Sample standard deviation over mean (NaN for one run).
    pub cv_sigma_f: f64,
    /// Mean closure at the peak over the initial gap.
    pub mean_peak_closure_ratio: f64,
    /// Mean primary fragments.
    pub mean_primary_fragments: f64,
}

/// The verdict of one (grain, section).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ConvergenceVerdict {
    /// Grain name.
    pub grain: String,
    /// Bond-section mode.
    pub section: String,
    /// |sigma(1000) - sigma(500)| / sigma(500), when both levels were run.
    pub change_500_to_1000: Option<f64>,
    /// Whether `change_500_to_1000` is below [`CONVERGED_REL`].
    pub converged_at_500: Option<bool>,
    /// The smallest N_c from which every further level run changes the mean by less than
    /// [`CONVERGED_REL`] per step; `None` when the last step does not.
    pub converged_n_cells: Option<usize>,
}

/// Everything a convergence study returns.
#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    /// Every crush.
    pub runs: Vec<ConvergenceRun>,
    /// Means per (grain, section, N_c).
    pub cells: Vec<ConvergenceCell>,
    /// Verdicts per (grain, section).
    pub verdicts: Vec<ConvergenceVerdict>,
}

/// The section mode's name as in crush.toml.
pub fn section_name(s: BondSection) -> &'static str {
    match s {
        BondSection::Face => "face",
        BondSection::Pfc => "pfc",
        BondSection::PfcArea => "pfc-area",
    }
}

fn fingerprint(p: &Params, mesh: &TriMesh) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    serde_json::to_string(p).unwrap_or_default().hash(&mut h);
    for v in &mesh.vertices {
        for c in v {
            c.to_bits().hash(&mut h);
        }
    }
    mesh.triangles.hash(&mut h);
    format!("{:016x}", h.finish())
}

/// Run (or resume from `out_dir/runs/`) every crush of `spec`; `tick` is called once per
/// finished run. Fails on the first run that cannot be done, naming it.
pub fn run_convergence(
    spec: &ConvergenceSpec,
    out_dir: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<Convergence, String> {
    if spec.grains.is_empty() || spec.n_cells.is_empty() || spec.seeds.is_empty() {
        return Err("a convergence study needs at least one grain, N_c and seed".into());
    }
    let runs_dir = out_dir.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(|e| format!("{}: {e}", runs_dir.display()))?;
    let mut jobs = Vec::new();
    for (gi, (name, mesh)) in spec.grains.iter().enumerate() {
        for &sec in &spec.sections {
            for &nc in &spec.n_cells {
                for &seed in &spec.seeds {
                    let p = Params {
                        n_blocks: nc,
                        seed,
                        bond_section: sec,
                        ..spec.params.clone()
                    };
                    p.validate().map_err(|e| format!("N_c {nc}: {e}"))?;
                    jobs.push((gi, name.clone(), mesh, p));
                }
            }
        }
    }
    let runs: Vec<Result<ConvergenceRun, String>> = jobs
        .par_iter()
        .map(|(gi, name, mesh, p)| {
            let sec = section_name(p.bond_section);
            let file = runs_dir.join(format!(
                "g{gi:02}_{sec}_n{:05}_s{}.json",
                p.n_blocks, p.seed
            ));
            let fp = fingerprint(p, mesh);
            let cached = std::fs::read_to_string(&file)
                .ok()
                .and_then(|s| serde_json::from_str::<ConvergenceRun>(&s).ok())
                .filter(|r| r.fingerprint == fp);
            let r = match cached {
                Some(r) => Ok(r),
                None => crush_one(name, mesh, p, fp).and_then(|r| {
                    let s = serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?;
                    grainbreak_volume::atomic::write_atomic_bytes(&file, s.as_bytes())
                        .map_err(|e| e.to_string())?;
                    Ok(r)
                }),
            };
            tick();
            r.map_err(|e| format!("{name}, {sec}, N_c {}, seed {}: {e}", p.n_blocks, p.seed))
        })
        .collect();
    let runs = runs.into_iter().collect::<Result<Vec<_>, _>>()?;
    let cells = summarise(&runs);
    let verdicts = verdicts(&cells);
    Ok(Convergence {
        runs,
        cells,
        verdicts,
    })
}

fn crush_one(name: &str, mesh: &TriMesh, p: &Params, fp: String) -> Result<ConvergenceRun, String> {
    let run = grainbreak_dem::crush(mesh, p, |_| {}).map_err(|e| e.to_string())?;
    let (c, out) = (&run.crusher, &run.outcome);
    let s = &out.summary;
    Ok(ConvergenceRun {
        grain: name.to_string(),
        section: section_name(p.bond_section).into(),
        n_cells: p.n_blocks,
        seed: p.seed,
        fingerprint: fp,
        n_blocks: s.n_blocks,
        peak_force_n: s.peak_force_n,
        sigma_f_pa: s.sigma_f_pa,
        peak_closure_ratio: s.displacement_at_peak_m / c.gap0_m,
        n_primary_fragments: s.n_primary_fragments,
        steps: s.steps,
        wall_s: s.wall_s,
    })
}

/// Per (grain, section, N_c): mean, CV and closure, in the order of first appearance.
pub fn summarise(runs: &[ConvergenceRun]) -> Vec<ConvergenceCell> {
    let mut keys: Vec<(String, String, usize)> = Vec::new();
    for r in runs {
        let k = (r.grain.clone(), r.section.clone(), r.n_cells);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(g, s, n)| {
            let rs: Vec<&ConvergenceRun> = runs
                .iter()
                .filter(|r| r.grain == g && r.section == s && r.n_cells == n)
                .collect();
            let k = rs.len() as f64;
            let mean = rs.iter().map(|r| r.sigma_f_pa).sum::<f64>() / k;
            let var = if rs.len() > 1 {
                rs.iter()
                    .map(|r| (r.sigma_f_pa - mean).powi(2))
                    .sum::<f64>()
                    / (k - 1.0)
            } else {
                f64::NAN
            };
            ConvergenceCell {
                grain: g,
                section: s,
                n_cells: n,
                n_runs: rs.len(),
                mean_sigma_f_pa: mean,
                cv_sigma_f: var.sqrt() / mean,
                mean_peak_closure_ratio: rs.iter().map(|r| r.peak_closure_ratio).sum::<f64>() / k,
                mean_primary_fragments: rs
                    .iter()
                    .map(|r| r.n_primary_fragments as f64)
                    .sum::<f64>()
                    / k,
            }
        })
        .collect()
}

/// Per (grain, section): the 500 -> 1000 change and the first converged level.
pub fn verdicts(cells: &[ConvergenceCell]) -> Vec<ConvergenceVerdict> {
    let mut keys: Vec<(String, String)> = Vec::new();
    for c in cells {
        let k = (c.grain.clone(), c.section.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(g, s)| {
            let mut levels: Vec<&ConvergenceCell> = cells
                .iter()
                .filter(|c| c.grain == g && c.section == s)
                .collect();
            levels.sort_by_key(|c| c.n_cells);
            let at = |n: usize| {
                levels
                    .iter()
                    .find(|c| c.n_cells == n)
                    .map(|c| c.mean_sigma_f_pa)
            };
            let change = match (at(500), at(1000)) {
                (Some(a), Some(b)) => Some((b - a).abs() / a),
                _ => None,
            };
            // The smallest level from which every further step stays within the bar: a level
            // whose next step is small but whose later ones are not (a plateau between two
            // falls) is not converged.
            let mut converged_n_cells = None;
            for w in levels.windows(2).rev() {
                let step =
                    (w[1].mean_sigma_f_pa - w[0].mean_sigma_f_pa).abs() / w[0].mean_sigma_f_pa;
                if step < CONVERGED_REL {
                    converged_n_cells = Some(w[0].n_cells);
                } else {
                    break;
                }
            }
            ConvergenceVerdict {
                grain: g,
                section: s,
                change_500_to_1000: change,
                converged_at_500: change.map(|c| c < CONVERGED_REL),
                converged_n_cells,
            }
        })
        .collect()
}

/// The tables as Markdown (MPa, per cent), for `convergence.md`.
pub fn markdown(c: &Convergence) -> String {
    let mut s = String::from(
        "# N_c convergence\n\nMean strength sigma_f = F_f / d^2 over the seeds, its seed-to-seed \
         coefficient of variation, the mean platen closure at the peak (fraction of the initial \
         gap) and the mean number of primary fragments.\n\n| grain | section | N_c | runs | \
         mean sigma_f MPa | CV % | closure at peak % | primary fragments |\n|---|---|---|---|---|---|---|---|\n",
    );
    for x in &c.cells {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {:.1} | {:.2} | {:.1} |\n",
            x.grain,
            x.section,
            x.n_cells,
            x.n_runs,
            x.mean_sigma_f_pa * 1e-6,
            100.0 * x.cv_sigma_f,
            100.0 * x.mean_peak_closure_ratio,
            x.mean_primary_fragments
        ));
    }
    s.push_str(&format!(
        "\n## Is N_c = 500 converged? (|sigma(1000) - sigma(500)| / sigma(500) < {:.0} %)\n\n| grain | \
         section | change 500 -> 1000 % | converged at 500 | first converged N_c |\n|---|---|---|---|---|\n",
        100.0 * CONVERGED_REL
    ));
    for v in &c.verdicts {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            v.grain,
            v.section,
            v.change_500_to_1000
                .map_or("n/a".into(), |x| format!("{:.1}", 100.0 * x)),
            v.converged_at_500
                .map_or("n/a", |b| if b { "yes" } else { "no" }),
            v.converged_n_cells
                .map_or("none of the levels run".into(), |n| n.to_string()),
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(grain: &str, n: usize, seed: u64, sigma_mpa: f64) -> ConvergenceRun {
        ConvergenceRun {
            grain: grain.into(),
            section: "face".into(),
            n_cells: n,
            seed,
            fingerprint: String::new(),
            n_blocks: n,
            peak_force_n: 1.0,
            sigma_f_pa: sigma_mpa * 1e6,
            peak_closure_ratio: 0.05,
            n_primary_fragments: 3,
            steps: 1,
            wall_s: 0.0,
        }
    }

    #[test]
    fn means_cv_and_the_verdict_by_hand() {
        // 250: 24, 26 (mean 25, sd sqrt(2), CV 5.66 %); 500: 20, 22 (21); 1000: 20, 21 (20.5).
        let runs = vec![
            run("g", 250, 1, 24.0),
            run("g", 250, 2, 26.0),
            run("g", 500, 1, 20.0),
            run("g", 500, 2, 22.0),
            run("g", 1000, 1, 20.0),
            run("g", 1000, 2, 21.0),
        ];
        let cells = summarise(&runs);
        assert_eq!(cells.len(), 3);
        assert!((cells[0].mean_sigma_f_pa - 25e6).abs() < 1e-6);
        assert!((cells[0].cv_sigma_f - 2f64.sqrt() / 25.0).abs() < 1e-12);
        let v = verdicts(&cells);
        // |20.5 - 21| / 21 = 2.4 % < 5 %: converged at 500; 250 -> 500 moves 16 %.
        assert!((v[0].change_500_to_1000.unwrap() - 0.5 / 21.0).abs() < 1e-12);
        assert_eq!(v[0].converged_at_500, Some(true));
        assert_eq!(v[0].converged_n_cells, Some(500));
        let md = markdown(&Convergence {
            runs,
            cells,
            verdicts: v,
        });
        assert!(md.contains("| g | face | 250 | 2 | 25.00 | 5.7 |"), "{md}");
        assert!(md.contains("| g | face | 2.4 | yes | 500 |"), "{md}");
        // A plateau between two falls is not convergence: 125 -> 250 moves 1 %, 250 -> 500
        // 20 %, 500 -> 1000 3 %: converged from 500, not 125.
        let runs = vec![
            run("h", 125, 1, 30.3),
            run("h", 250, 1, 30.0),
            run("h", 500, 1, 24.0),
            run("h", 1000, 1, 23.28),
        ];
        let v = verdicts(&summarise(&runs));
        assert_eq!(v[0].converged_n_cells, Some(500));
        // Still falling at the last step: none.
        let runs = vec![run("k", 500, 1, 30.0), run("k", 1000, 1, 27.0)];
        let v = verdicts(&summarise(&runs));
        assert_eq!(
            (v[0].converged_n_cells, v[0].converged_at_500),
            (None, Some(false))
        );
    }
}
