//! `grainbreak weibull`: two-parameter Weibull fit of grain strengths from a CSV file.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use grainbreak_stats::lab::{
    diameters_from, import_lab_curves, lab_strengths_pa, peak_table_from, LabIssue, PeakRule,
};
use grainbreak_stats::units::{unit_from_column, Quantity, Unit};
use grainbreak_stats::{
    jaeger_strengths_pa, survival_probabilities, weibull_fit, CiMethod, SurvivalEstimator, Table,
    WeibullMethod, WeibullOptions,
};

const INPUT_HELP: &str = "\
Input: FILE is a CSV with a header row, either
 (a) a column of strengths. Unit rule: the unit is the column-name suffix after the last
     '_': _pa, _kpa, _mpa or _gpa (e.g. strength_mpa). A column without one of these
     suffixes is used as it stands and reported as 'unit not given'. Column used: --column,
     else the first column with a stress unit, else (b), else the first numeric column;
 (b) diameters and peak forces (d_mm / d_m / d_um / diameter_mm and force_n / force_kn):
     Jaeger strengths sigma_f = F_f / d^2 are computed (paper Eq. 2);
 (c) with --curves: FILE is a table of test id and size (test_id, d_mm) and each curve CSV
     holds displacement_mm (or _m/_um) and force_n (or force_kn), one test per file (id =
     file stem) or several with a test_id column. F_f is the catastrophic splitting peak:
     the largest force before the last drop of at least --drop-fraction of the running
     maximum (asperity drops are smaller). Files or tests that cannot be used are listed as
     warnings on stderr (and under `lab.issues` in JSON) and the others are fitted.
Output: text in MPa (or in the file's own unit when the column names none). With --json:
m, sigma0 and their intervals, sigma0 in the unit of the input column (`unit` key), MPa
for Jaeger strengths computed from (b), `unit` null when the column names none; plus the
sorted strengths and their P_s under --ps (`points`) for plotting.";

/// Fit a two-parameter Weibull distribution P_s = exp(-(sigma/sigma0)^m) to strengths
/// (`--help` describes the input columns and the unit rule).
#[derive(clap::Args, Debug)]
#[command(after_long_help = INPUT_HELP)]
pub struct Args {
    /// CSV file of strengths, or of diameters and peak forces.
    pub file: PathBuf,
    /// Strength column (default: see above).
    #[arg(long)]
    pub column: Option<String>,
    /// Fit: maximum likelihood (mle) or least squares on the Weibull plot (lsq).
    #[arg(long, default_value = "mle", value_parser = parse_method)]
    pub method: WeibullMethod,
    /// Survival-probability estimator for lsq and for the plotted points: paper (Eq. 3,
    /// P_s = #(sigma >= sigma_c)/N, the P_s = 1 point left out of the fit), paper-rank,
    /// mean-rank (1 - i/(N+1)), hazen (1 - (i-0.5)/N, least biased m at N = 30),
    /// bernard (1 - (i-0.3)/(N+0.4)).
    #[arg(long = "ps", default_value = "hazen", value_parser = parse_estimator)]
    pub estimator: SurvivalEstimator,
    /// Multiply the MLE modulus by the small-sample factor (N-2)/(N-0.68) (Ross 1996;
    /// ASTM C1239's 0.955 at N = 30).
    #[arg(long)]
    pub unbiased: bool,
    /// Confidence level of the intervals of m and sigma0.
    #[arg(long, default_value_t = 0.95)]
    pub ci: f64,
    /// Do not compute confidence intervals.
    #[arg(long, conflicts_with = "ci")]
    pub no_ci: bool,
    /// Interval method: likelihood-ratio (default for mle) or bootstrap (default for lsq).
    #[arg(long, value_parser = parse_ci_method)]
    pub ci_method: Option<CiMethod>,
    /// Bootstrap replicates.
    #[arg(long, default_value_t = 2000)]
    pub bootstrap: usize,
    /// Bootstrap seed (same seed, same interval).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Force-displacement curve CSV files (FILE is then the test-id / size table).
    #[arg(long, num_args = 1.., value_name = "CURVE_CSV")]
    pub curves: Vec<PathBuf>,
    /// Splitting-peak rule: a major drop falls by at least this fraction of the running
    /// maximum force.
    #[arg(long, default_value_t = 0.5)]
    pub drop_fraction: f64,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

fn parse_method(s: &str) -> std::result::Result<WeibullMethod, String> {
    s.parse()
        .map_err(|e: grainbreak_stats::StatsError| e.to_string())
}
fn parse_estimator(s: &str) -> std::result::Result<SurvivalEstimator, String> {
    s.parse()
        .map_err(|e: grainbreak_stats::StatsError| e.to_string())
}
fn parse_ci_method(s: &str) -> std::result::Result<CiMethod, String> {
    s.parse()
        .map_err(|e: grainbreak_stats::StatsError| e.to_string())
}

/// Strengths read from the file, in the unit reported to the user.
struct Strengths {
    values: Vec<f64>,
    /// Unit of `values`, `None` when the column names none.
    unit: Option<Unit>,
    /// How they were obtained, for the report.
    origin: String,
    /// Per-test details and issues of lab curves (--curves).
    lab: Option<serde_json::Value>,
}

fn stress_column(table: &Table, idx: usize) -> Result<Strengths> {
    let name = &table.headers[idx];
    let unit = unit_from_column(name);
    if let Some(u) = unit {
        if u.quantity != Quantity::Stress {
            bail!(
                "{}: column {name:?} holds a {} ({}), not a strength; give a strength column \
                 (e.g. strength_mpa) or the d_mm and force_n columns",
                table.source_name,
                if u.quantity == Quantity::Length {
                    "length"
                } else {
                    "force"
                },
                u.name
            );
        }
    }
    let values = table.numeric_column_at(idx)?;
    for (v, line) in values.iter().zip(&table.lines) {
        if *v <= 0.0 {
            bail!(
                "{}: line {line}, column {name:?}: strength {v} must be > 0",
                table.source_name
            );
        }
    }
    Ok(Strengths {
        values,
        unit,
        origin: format!("column {name:?}"),
        lab: None,
    })
}

fn issue_json(i: &LabIssue) -> serde_json::Value {
    serde_json::json!({ "source": i.source, "test_id": i.test_id, "message": i.message })
}

/// Strengths (MPa) from lab curves: splitting peak of each curve / d^2 from the size table.
fn lab_strengths(args: &Args, table: &Table) -> Result<Strengths> {
    if !(args.drop_fraction > 0.0 && args.drop_fraction < 1.0) {
        bail!(
            "--drop-fraction must be strictly between 0 and 1, got {}",
            args.drop_fraction
        );
    }
    let diameters = diameters_from(table)?;
    let rule = PeakRule {
        drop_fraction: args.drop_fraction,
    };
    let import = import_lab_curves(&args.curves, rule);
    let (strengths, join_issues) = lab_strengths_pa(&import.tests, &diameters);
    let issues: Vec<&LabIssue> = import.issues.iter().chain(&join_issues).collect();
    for i in &issues {
        let test = i
            .test_id
            .as_deref()
            .map_or(String::new(), |t| format!(" test {t}:"));
        eprintln!("warning: {}:{test} {} (skipped)", i.source, i.message);
    }
    let by_id: std::collections::BTreeMap<&str, f64> =
        strengths.iter().map(|(id, s)| (id.as_str(), *s)).collect();
    let tests: Vec<serde_json::Value> = import
        .tests
        .iter()
        .filter_map(|t| {
            let id = t.curve.test_id.as_str();
            by_id.get(id).map(|s| {
                serde_json::json!({
                    "test_id": id,
                    "source": t.curve.source,
                    "peak_index": t.peak.index,
                    "peak_force_n": t.peak.force,
                    "peak_displacement_mm": t.curve.displacement_m[t.peak.index] * 1e3,
                    "major_drops": t.peak.major_drops,
                    "d_mm": diameters[id] * 1e3,
                    "strength_mpa": s / 1e6,
                })
            })
        })
        .collect();
    Ok(Strengths {
        values: strengths.iter().map(|(_, s)| s / 1e6).collect(),
        unit: unit_from_column("x_mpa"),
        origin: format!(
            "splitting peaks of {} curve file(s) / d^2 from the size table ({} test(s) skipped)",
            args.curves.len(),
            issues.len()
        ),
        lab: Some(serde_json::json!({
            "drop_fraction": args.drop_fraction,
            "tests": tests,
            "issues": issues.iter().map(|i| issue_json(i)).collect::<Vec<_>>(),
        })),
    })
}

fn read_strengths(args: &Args) -> Result<Strengths> {
    let table = Table::read(&args.file)?;
    if !args.curves.is_empty() {
        return lab_strengths(args, &table);
    }
    if let Some(col) = &args.column {
        let idx =
            table
                .column_index(col)
                .ok_or_else(|| grainbreak_stats::StatsError::MissingColumn {
                    source_name: table.source_name.clone(),
                    column: col.clone(),
                    available: table.headers.join(", "),
                })?;
        return stress_column(&table, idx);
    }
    let stress = table
        .headers
        .iter()
        .position(|h| unit_from_column(h).is_some_and(|u| u.quantity == Quantity::Stress));
    if let Some(idx) = stress {
        return stress_column(&table, idx);
    }
    let has = |q: Quantity| {
        table
            .headers
            .iter()
            .any(|h| unit_from_column(h).is_some_and(|u| u.quantity == q))
    };
    if has(Quantity::Length) && has(Quantity::Force) {
        let recs = peak_table_from(&table)?;
        let f: Vec<f64> = recs.iter().map(|r| r.force_n).collect();
        let d: Vec<f64> = recs.iter().map(|r| r.d_m).collect();
        let pa = jaeger_strengths_pa(&f, &d)?;
        return Ok(Strengths {
            values: pa.iter().map(|s| s / 1e6).collect(),
            unit: unit_from_column("x_mpa"),
            origin: "Jaeger strength F/d^2 from the diameter and force columns".into(),
            lab: None,
        });
    }
    let idx = table.first_numeric_column().ok_or_else(|| {
        anyhow::anyhow!(
            "{}: no numeric column found (columns: {})",
            table.source_name,
            table.headers.join(", ")
        )
    })?;
    stress_column(&table, idx)
}

/// Runs the command.
/// The fit `run` makes of `values` under these arguments, as its `--json` object without the
/// input's description: m, sigma0 and their intervals, the options used, and the sorted
/// strengths with their P_s under `--ps` (`points`). The Python package returns the same.
pub fn fit_json(
    args: &Args,
    values: &[f64],
) -> Result<(grainbreak_stats::WeibullFit, serde_json::Value)> {
    if !(args.no_ci || (args.ci > 0.0 && args.ci < 1.0)) {
        bail!(
            "--ci must be strictly between 0 and 1 (e.g. 0.95), got {}",
            args.ci
        );
    }
    if values.len() < 2 {
        bail!(
            "{} strength value(s); a Weibull fit needs at least 2",
            values.len()
        );
    }
    let ci_method = args.ci_method.unwrap_or(match args.method {
        WeibullMethod::Mle => CiMethod::LikelihoodRatio,
        WeibullMethod::Lsq => CiMethod::Bootstrap,
    });
    let opts = WeibullOptions {
        method: args.method,
        estimator: args.estimator,
        unbiased: args.unbiased,
        confidence: (!args.no_ci).then_some(args.ci),
        ci_method,
        bootstrap_replicates: args.bootstrap,
        seed: args.seed,
    };
    let fit = weibull_fit(values, &opts).context("Weibull fit")?;
    let (sorted, ps) = survival_probabilities(values, args.estimator)?;
    let mut v = serde_json::to_value(&fit)?;
    let o = v.as_object_mut().expect("a struct serialises to an object");
    o.insert("points_estimator".into(), args.estimator.name().into());
    o.insert(
        "points".into(),
        serde_json::json!({ "strength": sorted, "ps": ps }),
    );
    Ok((fit, v))
}

pub fn run(args: Args) -> Result<()> {
    if !(args.no_ci || (args.ci > 0.0 && args.ci < 1.0)) {
        bail!(
            "--ci must be strictly between 0 and 1 (e.g. 0.95), got {}",
            args.ci
        );
    }
    let s = read_strengths(&args)
        .with_context(|| format!("reading strengths from {}", args.file.display()))?;
    if s.values.len() < 2 {
        bail!(
            "{}: {} strength value(s) in {}; a Weibull fit needs at least 2",
            args.file.display(),
            s.values.len(),
            s.origin
        );
    }
    let (fit, v) = fit_json(&args, &s.values)?;
    let text = if args.json {
        let mut v = v;
        let o = v.as_object_mut().expect("a struct serialises to an object");
        o.insert("unit".into(), s.unit.map(|u| u.name).into());
        o.insert("source".into(), args.file.display().to_string().into());
        o.insert("input".into(), s.origin.clone().into());
        if let Some(lab) = &s.lab {
            o.insert("lab".into(), lab.clone());
        }
        serde_json::to_string_pretty(&v)? + "\n"
    } else {
        human(&args, &s, &fit)
    };
    // Written in one go, so a closed pipe is an error message, not a panic.
    std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes())
        .context("writing to stdout")
}

fn human(args: &Args, s: &Strengths, fit: &grainbreak_stats::WeibullFit) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    // MPa when the unit is known; the file's own numbers otherwise.
    let (scale, unit) = match s.unit {
        Some(u) => (u.to_si / 1e6, " MPa"),
        None => (1.0, ""),
    };
    let method = match fit.method {
        WeibullMethod::Mle => "maximum likelihood".to_string(),
        WeibullMethod::Lsq => format!(
            "least squares on the Weibull plot, P_s estimator {}",
            args.estimator
        ),
    };
    let _ = writeln!(
        out,
        "Weibull fit ({method}) of {} strengths from {}, {}",
        fit.n,
        args.file.display(),
        s.origin
    );
    if s.unit.is_none() {
        let _ = writeln!(
            out,
            "  (unit not given in the column name: sigma0 is in the file's own unit)"
        );
    }
    if fit.n_used != fit.n {
        let _ = writeln!(
            out,
            "  {} points used (P_s = 1 left out of the linearised fit)",
            fit.n_used
        );
    }
    let ci = |c: Option<[f64; 2]>, k: f64, u: &str| {
        c.map_or(String::new(), |c| {
            format!(
                "   {:.0} % CI [{:.4}, {:.4}]{u}",
                fit.confidence.unwrap_or(0.0) * 100.0,
                c[0] * k,
                c[1] * k
            )
        })
    };
    let _ = writeln!(out, "  m      = {:.4}{}", fit.m, ci(fit.m_ci, 1.0, ""));
    if fit.unbiased {
        let _ = writeln!(
            out,
            "           (unbiased: raw MLE {:.4} x factor {:.4}; the interval is that of the raw fit)",
            fit.m_raw, fit.unbiasing_factor
        );
    }
    let _ = writeln!(
        out,
        "  sigma0 = {:.4}{unit}{}",
        fit.sigma0 * scale,
        ci(fit.sigma0_ci, scale, unit)
    );
    match fit.ci_method {
        Some(CiMethod::Bootstrap) => {
            let _ = writeln!(
                out,
                "  intervals: percentile bootstrap, {} resamples, seed {}",
                args.bootstrap, args.seed
            );
        }
        Some(CiMethod::LikelihoodRatio) => {
            let _ = writeln!(out, "  intervals: profile likelihood ratio");
        }
        None => {}
    }
    if let Some(r2) = fit.r2 {
        let _ = writeln!(out, "  R^2 of the Weibull-plot line = {r2:.4}");
    }
    out
}
