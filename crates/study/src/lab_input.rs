//! Laboratory single-particle crushing data for a study (paper Figs. 6, 8, 9a): the curves
//! with their catastrophic splitting peaks, and the lab Jaeger strengths that the simulated
//! strengths are compared and calibrated against.
//!
//! Sources, from `[lab]` of the configuration:
//! - `curves` only: the curves are plotted with their detected splitting peaks; strengths
//!   need a size per test, so none are computed (an issue says so);
//! - `peaks` only: strengths sigma_f = F_f / d^2 from the table's diameter and peak force;
//! - both: the curves' splitting peaks, each test's diameter from the table by test id (the
//!   table's own peak forces are then ignored: the curve is the primary record).
//!
//! A bad file or test is recorded as an issue and the others are still used: one broken CSV
//! out of thirty must not stop a study.

use crate::config::LabConfig;
use crate::results::Curve;
use std::path::{Path, PathBuf};

/// What the lab data gave.
#[derive(Clone, Debug, Default)]
pub struct LabData {
    /// Jaeger strengths of the lab tests (Pa).
    pub strengths_pa: Vec<f64>,
    /// The lab force-displacement curves.
    pub curves: Vec<Curve>,
    /// One message per file or test that could not be used.
    pub issues: Vec<String>,
}

/// CSV files of a curve folder in natural order (`t2` before `t10`); a file is itself.
fn curve_files(p: &Path) -> Result<Vec<PathBuf>, String> {
    if p.is_file() {
        return Ok(vec![p.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(p)
        .map_err(|e| format!("{}: {e}", p.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|f| {
            f.extension()
                .map(|x| x.eq_ignore_ascii_case("csv"))
                .unwrap_or(false)
        })
        .collect();
    files.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
    if files.is_empty() {
        return Err(format!("{}: no .csv files", p.display()));
    }
    Ok(files)
}

/// Natural order (digit runs compare as numbers): the one definition, shared with slice folders.
pub use grainbreak_volume::io::slices::natural_cmp;

/// Load the lab data named in `cfg` (nothing when neither file is given).
pub fn load_lab(cfg: &LabConfig) -> LabData {
    let mut out = LabData::default();
    let rule = grainbreak_stats::PeakRule {
        drop_fraction: cfg.peak_drop_fraction,
    };
    let table = cfg
        .peaks
        .as_ref()
        .map(|p| grainbreak_stats::Table::read(p).map_err(|e| format!("lab.peaks: {e}")));
    let tests = match &cfg.curves {
        None => Vec::new(),
        Some(p) => match curve_files(p) {
            Err(e) => {
                out.issues.push(format!("lab.curves: {e}"));
                Vec::new()
            }
            Ok(files) => {
                let imp = grainbreak_stats::import_lab_curves(&files, rule);
                for i in imp.issues {
                    out.issues.push(match i.test_id {
                        Some(t) => format!("{} (test {t}): {}", i.source, i.message),
                        None => format!("{}: {}", i.source, i.message),
                    });
                }
                imp.tests
            }
        },
    };
    for t in &tests {
        out.curves.push(Curve {
            displacement_m: t.curve.displacement_m.clone(),
            force_n: t.curve.force_n.clone(),
            peak_index: Some(t.peak.index),
            name: format!("lab {}", t.curve.test_id),
        });
    }
    match (table, cfg.curves.is_some()) {
        (None, false) => {}
        (None, true) => {
            if !tests.is_empty() {
                out.issues.push(
                    "lab.curves: no lab.peaks table gives the tests' diameters, so no lab \
                     strengths were computed (the curves are plotted)"
                        .into(),
                );
            }
        }
        (Some(Err(e)), _) => out.issues.push(e),
        (Some(Ok(t)), true) => match grainbreak_stats::diameters_from(&t) {
            Err(e) => out
                .issues
                .push(format!("lab.peaks (diameters by test id): {e}")),
            Ok(d) => {
                let (ok, issues) = grainbreak_stats::lab_strengths_pa(&tests, &d);
                out.strengths_pa = ok.into_iter().map(|(_, s)| s).collect();
                for i in issues {
                    out.issues.push(format!(
                        "{} (test {}): {}",
                        i.source,
                        i.test_id.unwrap_or_default(),
                        i.message
                    ));
                }
            }
        },
        (Some(Ok(t)), false) => match grainbreak_stats::peak_table_from(&t) {
            Err(e) => out.issues.push(format!("lab.peaks: {e}")),
            Ok(rows) => {
                for r in rows {
                    match grainbreak_stats::jaeger_strength_pa(r.force_n, r.d_m) {
                        Ok(s) => out.strengths_pa.push(s),
                        Err(e) => out
                            .issues
                            .push(format!("lab.peaks test {}: {e}", r.test_id)),
                    }
                }
            }
        },
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(p: &Path, s: &str) {
        std::fs::write(p, s).unwrap();
    }

    #[test]
    fn curves_with_diameters_give_strengths_and_bad_files_are_reported() {
        let d = tempfile::tempdir().unwrap();
        let cdir = d.path().join("curves");
        std::fs::create_dir(&cdir).unwrap();
        // t1: asperity drop at 40 N, split at 80 N. t2: split at 50 N. t10: no force column.
        write(
            &cdir.join("t1.csv"),
            "displacement_mm,force_n\n0,0\n0.01,20\n0.02,40\n0.03,34\n0.04,50\n0.05,80\n0.06,5\n0.07,3\n",
        );
        write(
            &cdir.join("t2.csv"),
            "displacement_mm,force_n\n0,0\n0.01,25\n0.02,50\n0.03,4\n",
        );
        write(&cdir.join("t10.csv"), "displacement_mm,temp_c\n0,20\n");
        let peaks = d.path().join("peaks.csv");
        write(&peaks, "test_id,d_mm,force_n\nt1,1.0,1\nt2,2.0,1\n");
        let lab = load_lab(&LabConfig {
            peaks: Some(peaks.clone()),
            curves: Some(cdir.clone()),
            ..LabConfig::default()
        });
        assert_eq!(lab.curves.len(), 2);
        assert_eq!(lab.curves[0].name, "lab t1");
        assert_eq!(lab.curves[0].peak_index, Some(5));
        // 80 N / (1 mm)^2 = 80 MPa; 50 N / (2 mm)^2 = 12.5 MPa (the table's forces unused).
        assert_eq!(lab.strengths_pa.len(), 2);
        assert!(
            (lab.strengths_pa[0] - 80e6).abs() < 1.0,
            "{:?}",
            lab.strengths_pa
        );
        assert!((lab.strengths_pa[1] - 12.5e6).abs() < 1.0);
        assert_eq!(lab.issues.len(), 1, "{:?}", lab.issues);
        assert!(lab.issues[0].contains("t10.csv"), "{:?}", lab.issues);

        // The table alone: its own forces.
        let lab = load_lab(&LabConfig {
            peaks: Some(peaks),
            ..LabConfig::default()
        });
        assert!((lab.strengths_pa[0] - 1e6).abs() < 1e-3);
        assert!((lab.strengths_pa[1] - 0.25e6).abs() < 1e-3);
        assert!(lab.curves.is_empty() && lab.issues.is_empty());

        // Curves alone: plotted, no strengths, and the report says why.
        let lab = load_lab(&LabConfig {
            curves: Some(cdir),
            ..LabConfig::default()
        });
        assert!(lab.strengths_pa.is_empty());
        assert_eq!(lab.curves.len(), 2);
        assert!(lab.issues.iter().any(|i| i.contains("no lab.peaks")));
    }

    #[test]
    fn a_missing_file_is_an_issue_not_a_failure() {
        let lab = load_lab(&LabConfig {
            peaks: Some("/nonexistent/peaks.csv".into()),
            ..LabConfig::default()
        });
        assert!(lab.strengths_pa.is_empty());
        assert_eq!(lab.issues.len(), 1);
        assert!(lab.issues[0].contains("lab.peaks"));
    }

    #[test]
    fn natural_order() {
        let mut v = vec!["t10", "t2", "t1", "a", "t02b"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["a", "t1", "t2", "t02b", "t10"]);
    }
}
