//! `grainbreak fit`: regressions y = f(x) between two columns of a CSV file.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use grainbreak_stats::{compare_two_groups, fit_model, Model, RegressionFit, Table};

const MODELS_HELP: &str = "\
Models (R^2 = 1 - SS_res/SS_tot and MSE = SS_res/n on the original y scale, paper Eqs. 10-11):
  linear      y = a + b*x
  exp         y = a*exp(b*x), nonlinear least squares (Levenberg-Marquardt from the
              log-linear start)
  exp-loglin  the same curve by least squares of ln y: reported separately, it weights
              relative errors and gives other a, b
  exp-offset  y = a*exp(b*x) + c
  power       y = a*x^b (x > 0)
  all         every model (default); one that cannot be fitted is reported, the others go on
Standard errors (se) are sqrt(diag(s^2 (J^T J)^-1)), s^2 = SS_res/(n-p), as scipy's curve_fit.
--group COL fits each group (e.g. before/after breakage) separately; with exactly two groups
each model also gets the F test of one curve for both (Chow 1960; extra sum of squares for
the nonlinear models; not for exp-loglin). Values are used as in the file (no unit conversion).";

/// Fit y = f(x) between two columns of a CSV file and report parameters, R^2 and MSE
/// (`--help` lists the models).
#[derive(clap::Args, Debug)]
#[command(after_long_help = MODELS_HELP)]
pub struct Args {
    /// CSV file with a header row.
    pub file: PathBuf,
    /// Column of x.
    #[arg(long)]
    pub x: String,
    /// Column of y.
    #[arg(long)]
    pub y: String,
    /// linear, exp, exp-loglin, exp-offset, power or all.
    #[arg(long, default_value = "all")]
    pub model: String,
    /// Column whose values split the rows into groups fitted separately.
    #[arg(long)]
    pub group: Option<String>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

type Fits = Vec<(Model, grainbreak_stats::Result<RegressionFit>)>;

fn fits_json(results: &Fits) -> Vec<serde_json::Value> {
    results
        .iter()
        .map(|(m, r)| match r {
            Ok(f) => serde_json::to_value(f).expect("fit serialises"),
            Err(e) => serde_json::json!({ "model": m.name(), "error": e.to_string() }),
        })
        .collect()
}

fn fits_text(out: &mut String, results: &Fits) {
    for (m, r) in results {
        match r {
            Ok(f) => {
                let se = |i: usize| {
                    f.se.as_ref()
                        .map_or(String::new(), |s| format!(" +- {:.4}", s[i]))
                };
                let c =
                    f.c.map_or(String::new(), |c| format!("  c = {c:.6}{}", se(2)));
                let r2 =
                    f.r2.map_or("undefined (constant y)".to_string(), |v| format!("{v:.6}"));
                let conv = if f.converged { "" } else { "  (NOT converged)" };
                let _ = writeln!(
                    out,
                    "  {:<10} {:<20} a = {:.6}{}  b = {:.6}{}{c}  R^2 = {r2}  MSE = {:.6e}{conv}",
                    m.name(),
                    f.formula.split(" (").next().unwrap_or(&f.formula),
                    f.a,
                    se(0),
                    f.b,
                    se(1),
                    f.mse
                );
            }
            Err(e) => {
                let _ = writeln!(out, "  {:<10} not fitted: {e}", m.name());
            }
        }
    }
}

fn fit_all_of(models: &[Model], x: &[f64], y: &[f64]) -> Fits {
    models.iter().map(|&m| (m, fit_model(m, x, y))).collect()
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let models: Vec<Model> = if args.model.eq_ignore_ascii_case("all") {
        Model::ALL.to_vec()
    } else {
        vec![args
            .model
            .parse::<Model>()
            .map_err(|e| anyhow::anyhow!("--model: {e} (or all)"))?]
    };
    let table = Table::read(&args.file)?;
    let x = table
        .numeric_column(&args.x)
        .with_context(|| format!("--x {}", args.x))?;
    let y = table
        .numeric_column(&args.y)
        .with_context(|| format!("--y {}", args.y))?;
    let groups: Vec<(String, Vec<f64>, Vec<f64>)> = match &args.group {
        None => vec![(String::new(), x.clone(), y.clone())],
        Some(col) => {
            let labels = table
                .text_column(col)
                .with_context(|| format!("--group {col}"))?;
            let mut g: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
            for ((l, xi), yi) in labels.iter().zip(&x).zip(&y) {
                match g.iter_mut().find(|(n, _, _)| n == l) {
                    Some(e) => {
                        e.1.push(*xi);
                        e.2.push(*yi);
                    }
                    None => g.push((l.clone(), vec![*xi], vec![*yi])),
                }
            }
            g
        }
    };
    for (name, gx, _) in &groups {
        if gx.len() < 3 {
            let which = if args.group.is_some() {
                format!("group {name:?}")
            } else {
                args.file.display().to_string()
            };
            bail!("{which}: {} data row(s); a regression needs at least 3 (one more than its parameters)", gx.len());
        }
    }
    let results: Vec<Fits> = groups
        .iter()
        .map(|(_, gx, gy)| fit_all_of(&models, gx, gy))
        .collect();
    if results.iter().flatten().all(|(_, r)| r.is_err()) {
        let msgs: Vec<String> = results
            .iter()
            .flatten()
            .filter_map(|(m, r)| r.as_ref().err().map(|e| format!("{m}: {e}")))
            .collect();
        bail!("no model could be fitted: {}", msgs.join("; "));
    }
    // The F test of one curve for both groups, per model (two groups only).
    let comparisons: Vec<(
        Model,
        grainbreak_stats::Result<grainbreak_stats::GroupComparison>,
    )> = if groups.len() == 2 {
        models
            .iter()
            .filter(|&&m| m != Model::ExpLoglin)
            .map(|&m| {
                let (a, b) = (&groups[0], &groups[1]);
                (m, compare_two_groups(m, (&a.1, &a.2), (&b.1, &b.2)))
            })
            .collect()
    } else {
        Vec::new()
    };
    if args.json {
        let mut out = serde_json::json!({
            "source": args.file.display().to_string(),
            "x": args.x,
            "y": args.y,
            "n": x.len(),
        });
        let o = out.as_object_mut().expect("object");
        match &args.group {
            None => {
                o.insert("fits".into(), fits_json(&results[0]).into());
            }
            Some(col) => {
                o.insert("group_column".into(), col.clone().into());
                let g: Vec<serde_json::Value> = groups
                    .iter()
                    .zip(&results)
                    .map(|((name, gx, _), r)| {
                        serde_json::json!({ "group": name, "n": gx.len(), "fits": fits_json(r) })
                    })
                    .collect();
                o.insert("groups".into(), g.into());
                let c: Vec<serde_json::Value> = comparisons
                    .iter()
                    .map(|(m, r)| match r {
                        Ok(c) => serde_json::json!({
                            "model": m.name(),
                            "first": groups[0].0,
                            "second": groups[1].0,
                            "f_statistic": c.f_statistic,
                            "df_num": c.df_num,
                            "df_den": c.df_den,
                            "p_value": c.p_value,
                            "pooled": c.pooled,
                        }),
                        Err(e) => serde_json::json!({ "model": m.name(), "error": e.to_string() }),
                    })
                    .collect();
                o.insert("comparisons".into(), c.into());
            }
        }
        return emit(&(serde_json::to_string_pretty(&out)? + "\n"));
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Fits of {} on {} ({} points, {}); R^2 and MSE on the original y scale, a +- standard error",
        args.y,
        args.x,
        x.len(),
        args.file.display()
    );
    for ((name, gx, _), r) in groups.iter().zip(&results) {
        if args.group.is_some() {
            let _ = writeln!(out, "group {name:?} ({} points):", gx.len());
        }
        fits_text(&mut out, r);
    }
    if !comparisons.is_empty() {
        let _ = writeln!(
            out,
            "one curve for groups {:?} and {:?}? (F test; small p: the groups differ)",
            groups[0].0, groups[1].0
        );
        for (m, r) in &comparisons {
            match r {
                Ok(c) => {
                    let _ = writeln!(
                        out,
                        "  {:<10} F({}, {}) = {:.4}  p = {:.4e}",
                        m.name(),
                        c.df_num,
                        c.df_den,
                        c.f_statistic,
                        c.p_value
                    );
                }
                Err(e) => {
                    let _ = writeln!(out, "  {:<10} not compared: {e}", m.name());
                }
            }
        }
    } else if groups.len() > 2 {
        let _ = writeln!(
            out,
            "({} groups: the F test compares exactly two)",
            groups.len()
        );
    }
    emit(&out)
}

/// Writes the whole output at once, so a closed pipe is an error message, not a panic.
fn emit(text: &str) -> Result<()> {
    std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes())
        .context("writing to stdout")
}
