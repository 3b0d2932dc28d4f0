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
    #[arg(long, default_value_t = 24)]
    pub max_grains: usize,
    /// Platen velocity, m/s each (the paper's 0.04 m/s takes five times longer; the paper
    /// found its peak forces rate-independent from 0.1 to 0.4 m/s, and the demo's own rate
    /// sweep checks that on one grain).
    #[arg(long, default_value_t = 0.2)]
    pub velocity: f64,
    /// Skip the loading-rate sweep (Fig. 5) at 0.1, 0.2 and 0.4 m/s.
    #[arg(long)]
    pub no_rate_sweep: bool,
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
         [select]\nmax_grains = {}\n\n[crush]\nn_blocks = {}\nseed = {}\n\
         # Faster than the paper's 0.04 m/s so the demo takes minutes; the rate sweep below\n\
         # checks that the peak force does not depend on it (paper: 0.2 % from 0.1 to 0.4 m/s).\n\
         platen_velocity_m_s = {}\n\n\
         # Marching-cubes grains have many small concave facets: keep small cut pieces\n\
         # (the crusher's default drops pieces under 15 % of the mean cell volume).\n\
         [crush.cut]\nsliver_volume_ratio = 0.02\n\n\
         [rate_sweep]\nvelocities_m_s = {}\n",
        a.seed,
        a.max_grains,
        a.blocks,
        a.seed,
        a.velocity,
        if a.no_rate_sweep {
            "[]"
        } else {
            "[0.1, 0.2, 0.4]"
        }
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
            ..Default::default()
        },
    )?;
    super::study::print_outcome(&o, &a.out);
    Ok(())
}
