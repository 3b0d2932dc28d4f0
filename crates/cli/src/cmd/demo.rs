//! `grainbreak demo`: the whole study on the built-in phantom, sized to finish in minutes on a
//! laptop: a few dozen grains, of which those in the (scaled) size range and clear of the
//! border are crushed with a reduced block count.

use anyhow::Result;
use grainbreak_study::config::StudyConfig;
use grainbreak_study::runner::{run_study, RunOptions};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Blocks per grain (the paper uses 500; the demo uses fewer to stay fast).
    #[arg(long, default_value_t = 80)]
    pub blocks: usize,
    /// At most this many grains are crushed.
    #[arg(long, default_value_t = 8)]
    pub max_grains: usize,
    /// Keep grains finished by an earlier demo run.
    #[arg(long)]
    pub resume: bool,
    #[arg(long)]
    pub quiet: bool,
}

/// The demo's configuration, written into the output as config.toml.
pub fn demo_config(a: &Args) -> String {
    format!(
        "# grainbreak demo: the built-in phantom through the whole study.\n\
         [input]\nphantom_shape = \"96x256x256\"\nphantom_grains = 100\nphantom_seed = {}\n\n\
         [select]\nmax_grains = {}\n\n[crush]\nn_blocks = {}\nseed = {}\n\n\
         # Marching-cubes grains have many small concave facets: keep small cut pieces\n\
         # (the crusher's default drops pieces under 15 % of the mean cell volume).\n\
         [crush.cut]\nsliver_volume_ratio = 0.02\n",
        a.seed, a.max_grains, a.blocks, a.seed
    )
}

pub fn run(a: Args) -> Result<()> {
    let text = demo_config(&a);
    let cfg = StudyConfig::from_toml(&text)?;
    let o = run_study(
        &cfg,
        &text,
        &RunOptions {
            out: a.out.clone(),
            resume: a.resume,
            quiet: a.quiet,
        },
    )?;
    super::study::print_outcome(&o, &a.out);
    Ok(())
}
