//! `grainbreak study --slurm`: a planned study's shards as one Slurm job array. Submits
//! `sbatch --array`, polls `squeue` with a progress bar of finished shards, resubmits the
//! shards that did not finish (up to a limit), then the caller merges. Each task runs
//! `grainbreak study DIR --run-shard $SLURM_ARRAY_TASK_ID`, which marks its shard done in
//! `shards/done_K.json` when it returns.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// How to submit.
#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    pub time: Option<String>,
    /// Extra `sbatch` arguments, split on whitespace.
    pub sbatch_args: Option<String>,
    /// Resubmissions of shards that did not finish.
    pub max_resubmit: usize,
    pub quiet: bool,
}

/// The marker a shard task writes when it returns.
pub fn done_marker(dir: &Path, shard: usize) -> PathBuf {
    dir.join("shards").join(format!("done_{shard}.json"))
}

/// Shards of `0..n` without a done marker.
pub fn unfinished(dir: &Path, n: usize) -> Vec<usize> {
    (0..n).filter(|&k| !done_marker(dir, k).exists()).collect()
}

fn job_script(dir: &Path, exe: &Path, o: &SlurmOptions) -> String {
    let mut s =
        String::from("#!/bin/sh\n# Written by grainbreak study --slurm: one task per shard.\n");
    s.push_str("#SBATCH --job-name=grainbreak\n");
    s.push_str(&format!(
        "#SBATCH --output={}/shards/slurm-%A_%a.out\n",
        dir.display()
    ));
    if let Some(p) = &o.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(t) = &o.time {
        s.push_str(&format!("#SBATCH --time={t}\n"));
    }
    s.push_str(&format!(
        "exec '{}' study '{}' --run-shard \"$SLURM_ARRAY_TASK_ID\" --quiet\n",
        exe.display(),
        dir.display()
    ));
    s
}

/// Submit `shards` of the planned study in `dir` as one array job; returns the job id.
pub fn submit(dir: &Path, shards: &[usize], o: &SlurmOptions) -> Result<String> {
    let dir = dir
        .canonicalize()
        .with_context(|| format!("{}", dir.display()))?;
    let exe = std::env::current_exe().context("locating the grainbreak binary")?;
    let script = dir.join("shards").join("job.sh");
    grainbreak_volume::atomic::write_atomic_bytes(&script, job_script(&dir, &exe, o).as_bytes())?;
    let list: Vec<String> = shards.iter().map(|k| k.to_string()).collect();
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable")
        .arg(format!("--array={}", list.join(",")));
    if let Some(extra) = &o.sbatch_args {
        cmd.args(extra.split_whitespace());
    }
    cmd.arg(&script);
    let out = cmd
        .output()
        .context("running sbatch (is Slurm installed and this a submit host?)")?;
    if !out.status.success() {
        bail!(
            "sbatch failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let id = String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!(
            "sbatch answered {:?}, not a job id",
            String::from_utf8_lossy(&out.stdout)
        );
    }
    Ok(id)
}

/// Whether any task of `job` is still queued or running.
fn in_queue(job: &str) -> Result<bool> {
    let out = Command::new("squeue")
        .args(["-h", "-j", job, "-o", "%i"])
        .output()
        .context("running squeue")?;
    // squeue fails for a job id it no longer knows: the job is over.
    Ok(out.status.success() && !String::from_utf8_lossy(&out.stdout).trim().is_empty())
}

/// Submit the unfinished shards, wait, resubmit what did not finish, until all are done or
/// the resubmissions are spent.
pub fn run_all(dir: &Path, n: usize, o: &SlurmOptions) -> Result<()> {
    let pb = if o.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(n as u64)
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>10} [{bar:40}] {pos}/{len} shards {elapsed_precise}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    for attempt in 0..=o.max_resubmit {
        let todo = unfinished(dir, n);
        if todo.is_empty() {
            break;
        }
        let job = submit(dir, &todo, o)?;
        pb.set_message(format!("job {job}"));
        if attempt > 0 {
            pb.println(format!(
                "resubmitted {} unfinished shard(s) as job {job}",
                todo.len()
            ));
        }
        loop {
            pb.set_position((n - unfinished(dir, n).len()) as u64);
            if !in_queue(&job)? {
                break;
            }
            std::thread::sleep(Duration::from_secs(2));
        }
    }
    pb.finish_and_clear();
    let left = unfinished(dir, n);
    if !left.is_empty() {
        bail!(
            "shards {left:?} did not finish after {} resubmission(s); see {}/shards/slurm-*.out",
            o.max_resubmit,
            dir.display()
        );
    }
    Ok(())
}
