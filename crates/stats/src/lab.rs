//! Laboratory crushing data: force-displacement curves and tables of diameter and peak
//! force, and detection of the catastrophic splitting peak.
//!
//! Accepted files (CSV with a header; units from the column-name suffix, see [`crate::units`]):
//! - a curve per file: `displacement_mm` (or `disp_`, `u_`, `delta_`; units m, cm, mm, um)
//!   and `force_n` (or `load_`, `f_`; units N, kN) columns; the test id is the file stem;
//! - long format: the same plus a test-id column (`test_id`, `test`, `id`, `specimen`,
//!   `grain_id`, `grain`), rows of one test contiguous or not (grouped by id, in order of
//!   first appearance, row order kept within a test);
//! - a peak table: a diameter column (`d_`, `diameter_`, `size_`; a length unit), a force
//!   column (`force_`, `peak_force_`, `f_`, `ff_`, `load_`; a force unit) and an optional
//!   test-id column.
//!
//! Errors are collected per file and per test ([`LabIssue`]) so that one bad file does not
//! stop the import of the others.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Result, StatsError};
use crate::table::Table;
use crate::units::{find_quantity_column, Quantity};

const ID_COLUMNS: [&str; 6] = ["test_id", "test", "id", "specimen", "grain_id", "grain"];
const DISP_STEMS: [&str; 5] = ["displacement", "disp", "u", "delta", "platen_displacement"];
const CURVE_FORCE_STEMS: [&str; 3] = ["force", "load", "f"];
const D_STEMS: [&str; 5] = ["d", "diameter", "size", "d_caliper", "gap"];
const PEAK_FORCE_STEMS: [&str; 6] = ["force", "peak_force", "f", "ff", "f_f", "load"];

/// One force-displacement curve, in SI units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForceCurve {
    /// The file it came from.
    pub source: String,
    /// Test id (the file stem for one-test files).
    pub test_id: String,
    /// Platen displacement, m.
    pub displacement_m: Vec<f64>,
    /// Platen force, N.
    pub force_n: Vec<f64>,
}

/// Rule for the catastrophic splitting peak.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeakRule {
    /// A "major drop" is a fall from a local peak of at least this fraction of the running
    /// maximum force at that peak (default 0.5). Asperity breakage and seating drops are a
    /// few to ~20 % of the running maximum; a catastrophic split unloads the platen almost
    /// completely, so 50 % separates the two with margin on both sides.
    pub drop_fraction: f64,
}

impl Default for PeakRule {
    fn default() -> Self {
        PeakRule { drop_fraction: 0.5 }
    }
}

/// The catastrophic splitting peak of one curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SplittingPeak {
    /// Index of the peak force F_f in the curve (for marking on a plot).
    pub index: usize,
    /// F_f, in the unit of the input force (N for [`ForceCurve`]).
    pub force: f64,
    /// Index of the local peak from which the last major drop starts (equal to `index`
    /// unless a higher force came earlier and the grain reloaded before failing).
    pub drop_start: usize,
    /// First index at which the last major drop reached the threshold.
    pub drop_index: usize,
    /// Number of major drops found (more than one: the fragments were crushed again).
    pub major_drops: usize,
}

/// Finds the catastrophic splitting peak of a force series (paper section 2.3: F_f is the
/// force at the catastrophic splitting, the last big drop, not the small asperity drops).
///
/// Rule: scanning the curve, a *major drop* happens when the force falls below its highest
/// value since the previous major drop by at least `rule.drop_fraction` times the running
/// maximum of the whole curve at that peak. F_f is the largest force recorded up to the
/// start of the **last** major drop; `index` is its first occurrence. A curve with no major
/// drop (a test stopped before splitting, a monotonic curve) has no splitting peak and is
/// an error. Needs at least 3 finite values.
pub fn splitting_peak(force: &[f64], rule: PeakRule) -> Result<SplittingPeak> {
    if !(rule.drop_fraction > 0.0 && rule.drop_fraction < 1.0) {
        return Err(StatsError::InvalidParameter {
            name: "drop fraction",
            value: rule.drop_fraction.to_string(),
            reason: "must be strictly between 0 and 1".into(),
        });
    }
    if force.len() < 3 {
        return Err(StatsError::NoPeak {
            test: "curve".into(),
            reason: format!("{} points, need at least 3", force.len()),
        });
    }
    check_finite(force, "force")?;
    let mut prefix_max = Vec::with_capacity(force.len());
    let mut run = f64::NEG_INFINITY;
    for &f in force {
        run = run.max(f);
        prefix_max.push(run);
    }
    let mut cand = 0;
    let mut last: Option<(usize, usize)> = None;
    let mut drops = 0;
    for i in 1..force.len() {
        if force[i] > force[cand] {
            cand = i;
        }
        let reference = prefix_max[cand];
        if reference > 0.0 && force[cand] - force[i] >= rule.drop_fraction * reference {
            last = Some((cand, i));
            drops += 1;
            cand = i;
        }
    }
    let (start, drop_index) = last.ok_or_else(|| StatsError::NoPeak {
        test: "curve".into(),
        reason: format!(
            "the force never falls by {:.0} % of its running maximum (test stopped before splitting?)",
            rule.drop_fraction * 100.0
        ),
    })?;
    let f_f = prefix_max[start];
    let index = force[..=start]
        .iter()
        .position(|&f| f == f_f)
        .unwrap_or(start);
    Ok(SplittingPeak {
        index,
        force: f_f,
        drop_start: start,
        drop_index,
        major_drops: drops,
    })
}

fn missing(table: &Table, what: &str) -> StatsError {
    StatsError::MissingColumn {
        source_name: table.source_name.clone(),
        column: what.to_string(),
        available: table.headers.join(", "),
    }
}

fn id_column(table: &Table) -> Option<usize> {
    ID_COLUMNS.iter().find_map(|c| table.column_index(c))
}

/// Reads one curve file (one test, or long format with a test-id column); see the module
/// docs for accepted columns. Values converted to m and N.
pub fn read_curve_file(path: &Path) -> Result<Vec<ForceCurve>> {
    let table = Table::read(path)?;
    let (di, du) = find_quantity_column(&table.headers, &DISP_STEMS, Quantity::Length)
        .ok_or_else(|| missing(&table, "displacement_mm (or displacement_m / _um)"))?;
    let (fi, fu) = find_quantity_column(&table.headers, &CURVE_FORCE_STEMS, Quantity::Force)
        .ok_or_else(|| missing(&table, "force_n (or force_kn)"))?;
    let disp = table.numeric_column_at(di)?;
    let force = table.numeric_column_at(fi)?;
    let source = path.display().to_string();
    let stem = path
        .file_stem()
        .map_or_else(|| source.clone(), |s| s.to_string_lossy().into_owned());
    let ids: Vec<String> = match id_column(&table) {
        Some(i) => table.rows.iter().map(|r| r[i].clone()).collect(),
        None => vec![stem; table.rows.len()],
    };
    let mut order: Vec<String> = Vec::new();
    let mut groups: BTreeMap<String, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for ((id, d), f) in ids.into_iter().zip(disp).zip(force) {
        let g = groups.entry(id.clone()).or_insert_with(|| {
            order.push(id);
            (Vec::new(), Vec::new())
        });
        g.0.push(d * du.to_si);
        g.1.push(f * fu.to_si);
    }
    if order.is_empty() {
        return Err(StatsError::TooFewValues {
            what: "force-displacement curve rows",
            needed: 3,
            got: 0,
        });
    }
    Ok(order
        .into_iter()
        .map(|id| {
            let (d, f) = groups.remove(&id).unwrap_or_default();
            ForceCurve {
                source: source.clone(),
                test_id: id,
                displacement_m: d,
                force_n: f,
            }
        })
        .collect())
}

/// One row of a peak table, in SI units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeakRecord {
    /// Test id (the 1-based row number when the table has no id column).
    pub test_id: String,
    /// Grain size used for the strength, m.
    pub d_m: f64,
    /// Peak (splitting) force, N.
    pub force_n: f64,
}

/// Reads a table of diameter and peak force (see the module docs for column names).
/// Diameter and force must be finite and > 0 (the row number is named otherwise).
pub fn read_peak_table(path: &Path) -> Result<Vec<PeakRecord>> {
    let table = Table::read(path)?;
    peak_table_from(&table)
}

/// [`read_peak_table`] on an already parsed [`Table`].
pub fn peak_table_from(table: &Table) -> Result<Vec<PeakRecord>> {
    let (di, du) = find_quantity_column(&table.headers, &D_STEMS, Quantity::Length)
        .ok_or_else(|| missing(table, "d_mm (or d_m / d_um / diameter_mm)"))?;
    let (fi, fu) = find_quantity_column(&table.headers, &PEAK_FORCE_STEMS, Quantity::Force)
        .ok_or_else(|| missing(table, "force_n (or force_kn / peak_force_n)"))?;
    let d = table.numeric_column_at(di)?;
    let f = table.numeric_column_at(fi)?;
    crate::error::check_positive(&d, "diameter")?;
    crate::error::check_positive(&f, "peak force")?;
    let idc = id_column(table);
    Ok((0..table.rows.len())
        .map(|r| PeakRecord {
            test_id: idc.map_or_else(|| (r + 1).to_string(), |i| table.rows[r][i].clone()),
            d_m: d[r] * du.to_si,
            force_n: f[r] * fu.to_si,
        })
        .collect())
}

/// Reads a table of test id and grain size (for curves whose file carries no size): an id
/// column (see the module docs) and a diameter column with a length unit. Returns
/// test id -> d in m. A repeated id or a size <= 0 is an error naming the line.
pub fn diameters_from(table: &Table) -> Result<BTreeMap<String, f64>> {
    let idc = id_column(table)
        .ok_or_else(|| missing(table, "test_id (or test / id / specimen / grain)"))?;
    let (di, du) = find_quantity_column(&table.headers, &D_STEMS, Quantity::Length)
        .ok_or_else(|| missing(table, "d_mm (or d_m / d_um / diameter_mm)"))?;
    let d = table.numeric_column_at(di)?;
    let mut out = BTreeMap::new();
    for ((row, &line), &dv) in table.rows.iter().zip(&table.lines).zip(&d) {
        if dv <= 0.0 {
            return Err(StatsError::InvalidParameter {
                name: "diameter",
                value: dv.to_string(),
                reason: format!("{}: line {line}: a size must be > 0", table.source_name),
            });
        }
        if out.insert(row[idc].clone(), dv * du.to_si).is_some() {
            return Err(StatsError::InvalidParameter {
                name: "test id",
                value: row[idc].clone(),
                reason: format!("{}: line {line}: repeated test id", table.source_name),
            });
        }
    }
    Ok(out)
}

/// A problem with one file or one test, reported without stopping the import.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabIssue {
    /// The file.
    pub source: String,
    /// The test, when the problem is specific to one test of a file.
    pub test_id: Option<String>,
    /// What went wrong.
    pub message: String,
}

/// A curve with its splitting peak.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabTest {
    /// The curve (SI units).
    pub curve: ForceCurve,
    /// Its catastrophic splitting peak (force in N).
    pub peak: SplittingPeak,
}

/// Result of [`import_lab_curves`]: the tests that could be analysed and the issues of
/// the others.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LabImport {
    /// Analysed tests, in file order then test order.
    pub tests: Vec<LabTest>,
    /// Files or tests that could not be used.
    pub issues: Vec<LabIssue>,
}

/// Reads every curve file and finds each test's splitting peak with `rule`. A missing
/// column, a non-numeric cell or a curve without a peak becomes a [`LabIssue`] for that
/// file or test; the other files and tests are still imported.
pub fn import_lab_curves(paths: &[PathBuf], rule: PeakRule) -> LabImport {
    let mut out = LabImport::default();
    for path in paths {
        let source = path.display().to_string();
        match read_curve_file(path) {
            Err(e) => out.issues.push(LabIssue {
                source,
                test_id: None,
                message: e.to_string(),
            }),
            Ok(curves) => {
                for curve in curves {
                    match splitting_peak(&curve.force_n, rule) {
                        Ok(peak) => out.tests.push(LabTest { curve, peak }),
                        Err(e) => out.issues.push(LabIssue {
                            source: source.clone(),
                            test_id: Some(curve.test_id.clone()),
                            message: match e {
                                StatsError::NoPeak { reason, .. } => {
                                    format!("no splitting peak: {reason}")
                                }
                                e => e.to_string(),
                            },
                        }),
                    }
                }
            }
        }
    }
    out
}

/// Jaeger strengths (Pa) of analysed tests, taking each test's size from `diameters`
/// (test id -> d in m, e.g. from [`read_peak_table`]). Tests without a size become issues.
/// Returns (test id, strength in Pa) pairs in test order.
pub fn lab_strengths_pa(
    tests: &[LabTest],
    diameters: &BTreeMap<String, f64>,
) -> (Vec<(String, f64)>, Vec<LabIssue>) {
    let mut ok = Vec::new();
    let mut issues = Vec::new();
    for t in tests {
        let id = &t.curve.test_id;
        match diameters.get(id) {
            Some(&d) => match crate::strength::jaeger_strength_pa(t.peak.force, d) {
                Ok(s) => ok.push((id.clone(), s)),
                Err(e) => issues.push(LabIssue {
                    source: t.curve.source.clone(),
                    test_id: Some(id.clone()),
                    message: e.to_string(),
                }),
            },
            None => issues.push(LabIssue {
                source: t.curve.source.clone(),
                test_id: Some(id.clone()),
                message: "no diameter for this test in the diameter table".into(),
            }),
        }
    }
    (ok, issues)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn asperity_drops_are_not_the_peak() {
        // Rise, asperity drop 40 -> 34 (15 %), rise to 80, split to 5, tail of fragments.
        let f = [0.0, 20.0, 40.0, 34.0, 50.0, 80.0, 5.0, 8.0, 12.0, 3.0];
        let p = splitting_peak(&f, PeakRule::default()).unwrap();
        assert_eq!(
            (p.index, p.force, p.drop_index, p.major_drops),
            (5, 80.0, 6, 1)
        );
    }

    #[test]
    fn last_major_drop_after_reloading() {
        // Partial split 100 -> 45 (55 % of 100), reload to 90, final split to 0: the last major
        // drop starts at 90, but F_f is the largest force before it (100, index 2).
        let f = [0.0, 60.0, 100.0, 45.0, 70.0, 90.0, 0.0];
        let p = splitting_peak(&f, PeakRule::default()).unwrap();
        assert_eq!(
            (p.index, p.force, p.drop_start, p.major_drops),
            (2, 100.0, 5, 2)
        );
        // With a 60 % threshold the first fall (55 %) is an asperity drop, same peak.
        let p = splitting_peak(&f, PeakRule { drop_fraction: 0.6 }).unwrap();
        assert_eq!((p.index, p.major_drops), (2, 1));
    }

    #[test]
    fn no_peak() {
        assert!(matches!(
            splitting_peak(&[0.0, 1.0, 2.0, 3.0], PeakRule::default()),
            Err(StatsError::NoPeak { .. })
        ));
        assert!(splitting_peak(&[0.0, 1.0], PeakRule::default()).is_err());
        assert!(splitting_peak(&[0.0, f64::NAN, 1.0], PeakRule::default()).is_err());
        assert!(splitting_peak(&[0.0, 0.0, 0.0], PeakRule::default()).is_err());
        assert!(splitting_peak(&[0.0, 2.0, 0.0], PeakRule { drop_fraction: 1.0 }).is_err());
    }
}
