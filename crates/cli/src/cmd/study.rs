//! `grainbreak study`: a CT scan through segmentation, measurement, crushing, fragment
//! analysis and statistics into tables, figures and a report.

use anyhow::{Context, Result};
use grainbreak_study::config::{default_config_toml, StudyConfig};
use grainbreak_study::runner::{run_study, RunOptions, StudyOutput};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Study configuration (TOML). Every field is optional; see --print-config.
    pub config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, required_unless_present = "print_config")]
    pub out: Option<PathBuf>,
    /// Keep grains already finished by an earlier run of the same study.
    #[arg(long)]
    pub resume: bool,
    /// Print the default configuration, every field commented, and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

pub fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(t) = threads {
        crate::cmd::common::check_threads(t)?;
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global();
    }
    Ok(())
}

pub fn print_outcome(o: &StudyOutput, out: &std::path::Path) {
    let r = &o.results;
    println!("study     {}", out.display());
    println!(
        "grains    {} measured, {} selected, {} crushed ({} resumed), {} failed",
        r.grains.len(),
        r.grains.iter().filter(|g| g.selected).count(),
        o.n_crushed,
        o.n_resumed,
        o.n_failed
    );
    if !r.grains.is_empty() && !r.grains.iter().any(|g| g.selected) {
        println!(
            "warning   no grain passed the selection (select.d_min_mm / d_max_mm, drop_border): \
             see d_eq_m in particles.csv"
        );
    }
    println!("fragments {}", r.fragments.len());
    for w in &r.weibull {
        println!(
            "weibull   {}: m = {:.3} [{:.3}, {:.3}], sigma_0 = {:.3} MPa [{:.3}, {:.3}] (n = {}, {})",
            w.source,
            w.m,
            w.m_ci[0],
            w.m_ci[1],
            w.sigma0_pa / 1e6,
            w.sigma0_ci_pa[0] / 1e6,
            w.sigma0_ci_pa[1] / 1e6,
            w.n,
            w.method
        );
    }
    if let (Some((v0, c0)), Some((v1, c1))) = (r.rate_sweep.first(), r.rate_sweep.last()) {
        let peak = |c: &grainbreak_study::results::Curve| {
            c.peak_index
                .and_then(|i| c.force_n.get(i).copied())
                .unwrap_or(f64::NAN)
        };
        println!(
            "rate      {} velocities: peak {:.3} N at {} m/s, {:.3} N at {} m/s",
            r.rate_sweep.len(),
            peak(c0),
            v0,
            peak(c1),
            v1
        );
    }
    let issues = r.input_issues.len() + r.lab_issues.len() + r.rate_sweep_errors.len();
    if issues > 0 {
        println!("issues    {issues} input/lab/sweep items not used (see the report)");
    }
    println!("wall time {:.1} s", o.wall_s);
    if let Some(p) = &o.report {
        println!("report    {}", p.display());
    }
}

pub fn run(a: Args) -> Result<()> {
    if a.print_config {
        print!("{}", default_config_toml());
        return Ok(());
    }
    set_threads(a.threads)?;
    let text = match &a.config {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => String::new(),
    };
    let cfg = StudyConfig::from_toml(&text).with_context(|| match &a.config {
        Some(p) => format!("in {}", p.display()),
        None => "default configuration".into(),
    })?;
    let out = a.out.expect("clap requires --out");
    let o = run_study(
        &cfg,
        &text,
        &RunOptions {
            out: out.clone(),
            resume: a.resume,
            quiet: a.quiet,
        },
    )?;
    print_outcome(&o, &out);
    Ok(())
}
