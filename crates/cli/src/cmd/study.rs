//! `grainbreak study`: a CT scan through segmentation, measurement, crushing, fragment
//! analysis and statistics into tables, figures and a report.

use anyhow::{Context, Result};
use grainbreak_study::config::{default_config_toml, StudyConfig};
use grainbreak_study::runner::{run_study, RunOptions, StudyOutput};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Study configuration (TOML). Every field is optional; see --print-config. With
    /// --run-shard or --merge: the study folder of the planning run (its config.toml is used).
    pub config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, required_unless_present_any = ["print_config", "run_shard", "merge"])]
    pub out: Option<PathBuf>,
    /// Plan a sharded study: run the shared stages (reconstruction, measurement, selection,
    /// calibration) once, write shards.json and stop. Then run `study DIR --run-shard K` for
    /// K = 0..N-1 (any machines sharing DIR, any order) and `study DIR --merge`.
    #[arg(long, value_name = "N", conflicts_with_all = ["run_shard", "merge"])]
    pub shards: Option<usize>,
    /// Crush the grains of shard K (0-based) of a planned study; finished grains are kept.
    #[arg(long, value_name = "K", conflicts_with = "merge")]
    pub run_shard: Option<usize>,
    /// Merge a planned study whose shards have all run: tables, figures and report, the same
    /// as one local run. Refuses while a selected grain is not crushed.
    #[arg(long)]
    pub merge: bool,
    /// Run the study on Slurm: plan, one `sbatch --array` job of --array-size shards, wait
    /// (polling squeue), resubmit unfinished shards, merge. See docs/cluster.md.
    #[arg(long, conflicts_with_all = ["shards", "run_shard", "merge"], requires = "out")]
    pub slurm: bool,
    /// Slurm: shards in the job array (at most one per selected grain).
    #[arg(long, value_name = "N", default_value_t = 32)]
    pub array_size: usize,
    /// Slurm: partition of the job.
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm: time limit of each task (sbatch --time, e.g. 02:00:00).
    #[arg(long)]
    pub time: Option<String>,
    /// Slurm: further sbatch arguments, e.g. "--account=geo --mem=8G".
    #[arg(long, value_name = "ARGS", allow_hyphen_values = true)]
    pub sbatch_args: Option<String>,
    /// Slurm: resubmissions of shards that did not finish.
    #[arg(long, default_value_t = 2)]
    pub max_resubmit: usize,
    /// Slurm: return after submitting; collect later with `study DIR --merge`.
    #[arg(long, requires = "slurm")]
    pub submit_only: bool,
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
    use grainbreak_study::runner::Part;
    let folder_part = a.run_shard.is_some() || a.merge;
    // A shard or a merge reads the planned study's own configuration from its folder.
    let (config_path, out) = if folder_part {
        let dir = a
            .config
            .clone()
            .context("--run-shard / --merge need the study folder: grainbreak study DIR --merge")?;
        if a.out.as_ref().is_some_and(|o| o != &dir) {
            anyhow::bail!(
                "--out differs from the study folder {}; give the folder only",
                dir.display()
            );
        }
        (Some(dir.join("config.toml")), dir)
    } else {
        (
            a.config.clone(),
            a.out.clone().expect("clap requires --out"),
        )
    };
    let shards = if a.slurm {
        Some(a.array_size)
    } else {
        a.shards
    };
    let part = match (shards, a.run_shard, a.merge) {
        (Some(n), _, _) => {
            anyhow::ensure!((1..=100_000).contains(&n), "--shards {n}: use 1..=100000");
            Part::Plan { shards: n }
        }
        (_, Some(k), _) => {
            let plan = out.join("shards.json");
            let text = std::fs::read_to_string(&plan).with_context(|| {
                format!(
                    "reading {}: plan the study first (study CONFIG --out DIR --shards N)",
                    plan.display()
                )
            })?;
            let v: serde_json::Value =
                serde_json::from_str(&text).with_context(|| plan.display().to_string())?;
            let n = v["n_shards"]
                .as_u64()
                .with_context(|| format!("{}: no n_shards", plan.display()))?
                as usize;
            anyhow::ensure!(k < n, "--run-shard {k}: the study has shards 0..{}", n - 1);
            Part::Shard {
                index: k,
                shards: n,
            }
        }
        (_, _, true) => Part::Merge,
        _ => Part::All,
    };
    let text = match &config_path {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => String::new(),
    };
    let cfg = StudyConfig::from_toml(&text).with_context(|| match &config_path {
        Some(p) => format!("in {}", p.display()),
        None => "default configuration".into(),
    })?;
    let o = run_study(
        &cfg,
        &text,
        &RunOptions {
            out: out.clone(),
            resume: a.resume,
            quiet: a.quiet,
            part,
        },
    )?;
    match part {
        Part::Plan { .. } if a.slurm => {
            let plan: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("shards.json"))?)?;
            let n = plan["n_shards"].as_u64().unwrap_or(0) as usize;
            let so = crate::cmd::slurm::SlurmOptions {
                partition: a.partition.clone(),
                time: a.time.clone(),
                sbatch_args: a.sbatch_args.clone(),
                max_resubmit: a.max_resubmit,
                quiet: a.quiet,
            };
            if a.submit_only {
                let todo = crate::cmd::slurm::unfinished(&out, n);
                let job = crate::cmd::slurm::submit(&out, &todo, &so)?;
                println!(
                    "submitted job {job} ({} shards); collect with `grainbreak study {} --merge`",
                    todo.len(),
                    out.display()
                );
                return Ok(());
            }
            crate::cmd::slurm::run_all(&out, n, &so)?;
            let o = run_study(
                &cfg,
                &text,
                &RunOptions {
                    out: out.clone(),
                    resume: false,
                    quiet: a.quiet,
                    part: Part::Merge,
                },
            )?;
            print_outcome(&o, &out);
            return Ok(());
        }
        Part::Plan { .. } => {
            // The plan has at most one shard per selected grain.
            let plan: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("shards.json"))?)?;
            let n = plan["n_shards"].as_u64().unwrap_or(1);
            println!(
                "planned   {} ({n} shards, shards.json); now run `grainbreak study {} --run-shard K` for K = 0..{}, then --merge",
                out.display(),
                out.display(),
                n - 1
            );
            return Ok(());
        }
        Part::Shard { index, .. } => {
            // The shard's completion mark for a scheduler driving the array (--slurm).
            let done = serde_json::json!({
                "shard": index, "n_crushed": o.n_crushed, "n_resumed": o.n_resumed,
                "n_failed": o.n_failed, "wall_s": o.wall_s,
            });
            grainbreak_volume::atomic::write_atomic_bytes(
                &crate::cmd::slurm::done_marker(&out, index),
                done.to_string().as_bytes(),
            )?;
            println!(
                "shard {index}  {} crushed ({} kept from an earlier run), {} failed, {:.1} s",
                o.n_crushed, o.n_resumed, o.n_failed, o.wall_s
            );
            return Ok(());
        }
        _ => {}
    }
    print_outcome(&o, &out);
    Ok(())
}
