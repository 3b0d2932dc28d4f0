//! `grainbreak fit`: regressions y = f(x) between two columns of a CSV file.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use grainbreak_stats::{fit_model, Model, Table};

/// Fit y = f(x) between two columns of a CSV file (paper section 4) and report the
/// parameters with R^2 and MSE computed on the original y scale (paper Eqs. 10, 11).
///
/// Models: linear y = a + b*x; exp y = a*exp(b*x) by nonlinear least squares
/// (Levenberg-Marquardt from the log-linear start); exp-loglin, the same curve by least
/// squares of ln y (reported separately: it weights relative errors and gives other a, b);
/// exp-offset y = a*exp(b*x) + c; power y = a*x^b; all (default) fits every one, and a
/// model that cannot be fitted (e.g. power with x <= 0) is reported without stopping
/// the others. Values are used as they are in the file (no unit conversion).
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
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
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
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
    if x.len() < 3 {
        bail!(
            "{}: {} data row(s); a regression needs at least 3 (one more than its parameters)",
            args.file.display(),
            x.len()
        );
    }
    let results: Vec<(
        Model,
        grainbreak_stats::Result<grainbreak_stats::RegressionFit>,
    )> = models.iter().map(|&m| (m, fit_model(m, &x, &y))).collect();
    if results.iter().all(|(_, r)| r.is_err()) {
        let msgs: Vec<String> = results
            .iter()
            .map(|(m, r)| {
                format!(
                    "{m}: {}",
                    r.as_ref().err().map(|e| e.to_string()).unwrap_or_default()
                )
            })
            .collect();
        bail!("no model could be fitted: {}", msgs.join("; "));
    }
    if args.json {
        let fits: Vec<serde_json::Value> = results
            .iter()
            .map(|(m, r)| match r {
                Ok(f) => serde_json::to_value(f).expect("fit serialises"),
                Err(e) => serde_json::json!({ "model": m.name(), "error": e.to_string() }),
            })
            .collect();
        let out = serde_json::json!({
            "source": args.file.display().to_string(),
            "x": args.x,
            "y": args.y,
            "n": x.len(),
            "fits": fits,
        });
        return emit(&(serde_json::to_string_pretty(&out)? + "\n"));
    }
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Fits of {} on {} ({} points, {}); R^2 and MSE on the original y scale",
        args.y,
        args.x,
        x.len(),
        args.file.display()
    );
    for (m, r) in &results {
        match r {
            Ok(f) => {
                let c = f.c.map_or(String::new(), |c| format!("  c = {c:.6}"));
                let r2 =
                    f.r2.map_or("undefined (constant y)".to_string(), |v| format!("{v:.6}"));
                let conv = if f.converged { "" } else { "  (NOT converged)" };
                let _ = writeln!(
                    out,
                    "  {:<10} {:<42} a = {:.6}  b = {:.6}{c}  R^2 = {r2}  MSE = {:.6e}{conv}",
                    m.name(),
                    f.formula,
                    f.a,
                    f.b,
                    f.mse
                );
            }
            Err(e) => {
                let _ = writeln!(out, "  {:<10} not fitted: {e}", m.name());
            }
        }
    }
    emit(&out)
}

/// Writes the whole output at once, so a closed pipe is an error message, not a panic.
fn emit(text: &str) -> Result<()> {
    std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes())
        .context("writing to stdout")
}
