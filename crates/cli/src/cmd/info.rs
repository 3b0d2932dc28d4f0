//! `grainbreak info`: what a volume file holds.

use super::common::{load, spacing_um, InputArgs};
use anyhow::Result;
use grainbreak_volume::stats::summarize;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Volume file or slice directory.
    pub file: PathBuf,
    #[command(flatten)]
    pub input: InputArgs,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

const PERCENTS: [f64; 7] = [0.5, 1.0, 5.0, 50.0, 95.0, 99.0, 99.5];

pub fn run(a: Args) -> Result<()> {
    let (v, src) = load(&a.file, &a.input)?;
    let s = summarize(&v, &PERCENTS);
    let sp = v.spacing_m();
    let shape = v.shape();
    if a.json {
        let pct: serde_json::Map<String, serde_json::Value> = s
            .percentiles
            .iter()
            .map(|(p, x)| (format!("p{p}"), serde_json::json!(x)))
            .collect();
        let j = serde_json::json!({
            "file": a.file,
            "shape": shape,
            "dtype": v.dtype().name(),
            "spacing_m": sp,
            "spacing_source": src,
            "origin_m": v.origin_m(),
            "extent_m": [shape[0] as f64 * sp[0], shape[1] as f64 * sp[1], shape[2] as f64 * sp[2]],
            "n_voxels": v.len(),
            "min": s.min,
            "max": s.max,
            "mean": s.mean,
            "std": s.std,
            "n_nan": s.n_nan,
            "n_nonzero": s.n_nonzero,
            "percentiles": pct,
        });
        println!("{}", serde_json::to_string(&j)?);
        return Ok(());
    }
    println!("file      {}", a.file.display());
    println!(
        "shape     {} x {} x {} (z, y, x) = {} voxels",
        shape[0],
        shape[1],
        shape[2],
        v.len()
    );
    println!("dtype     {}", v.dtype());
    println!("spacing   {} [{:?}]", spacing_um(sp), src);
    println!(
        "extent    {:.4} x {:.4} x {:.4} mm",
        shape[0] as f64 * sp[0] * 1e3,
        shape[1] as f64 * sp[1] * 1e3,
        shape[2] as f64 * sp[2] * 1e3
    );
    println!("min/max   {} / {}", s.min, s.max);
    println!("mean/std  {:.4} / {:.4}", s.mean, s.std);
    if s.n_nan > 0 {
        println!("NaN       {} voxels (excluded)", s.n_nan);
    }
    println!("nonzero   {} voxels", s.n_nonzero);
    let p: Vec<String> = s
        .percentiles
        .iter()
        .map(|(p, x)| format!("p{p}={x}"))
        .collect();
    println!("percentiles {}", p.join(" "));
    Ok(())
}
