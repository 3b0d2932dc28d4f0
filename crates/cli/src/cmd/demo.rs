//! `grainbreak demo`: the whole chain on the built-in phantom. For now it builds the phantom
//! and summarises it; the study pipeline extends it as its stages land.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: Args) -> Result<()> {
    let p = grainbreak_volume::phantom::PhantomParams {
        seed: a.seed,
        ..Default::default()
    };
    let dir = a.out.join("phantom");
    let (_, j) = super::phantom::make(&dir, &p)?;
    super::phantom::print_summary(&j);
    Ok(())
}
