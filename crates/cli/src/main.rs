//! `grainbreak`: the command-line front end. Argument parsing and printing only; every
//! computation lives in the library crates.

use grainbreak::cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "grainbreak",
    version,
    about = "Micro-CT sand grains: reconstruct, measure, crush, analyse"
)]
struct Cli {
    /// Most memory one volume's voxels may take (e.g. 8GiB, 500MB); a file declaring more is
    /// refused before anything is allocated. Default: three quarters of physical memory.
    #[arg(long, global = true, value_parser = parse_memory_limit)]
    memory_limit: Option<u64>,
    #[command(subcommand)]
    command: Command,
}

fn parse_memory_limit(s: &str) -> Result<u64, String> {
    grainbreak_volume::budget::parse_bytes(s)
}

// The variants are parsed once per process; boxing the large ones would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    // Each variant: one subcommand, implemented in cmd/<name>.rs as `Args` + `run`.
    /// Shape, type, voxel size and grey-value statistics of a volume.
    Info(cmd::info::Args),
    /// Convert a volume between TIFF, NRRD, NIfTI and raw.
    Convert(cmd::convert::Args),
    /// Synthetic micro-CT sand with exact ground truth.
    Phantom(cmd::phantom::Args),
    /// Classical 3D grain segmentation: denoise, threshold, distance map, markers, watershed.
    Segment(cmd::segment::Args),
    /// Train a grain/pore voxel classifier on annotated slices (for `segment --fg-model`).
    FgTrain(cmd::fg_train::Args),
    /// Stitch independently labelled z-slices (e.g. SAM mask maps) into 3D grains.
    Stitch(cmd::stitch::Args),
    /// Compare a label volume with ground truth (ARI, IoU, SA, VI, split/merge counts).
    Score(cmd::score::Args),
    /// A whole study: segmentation, measurement, crushing, statistics, figures, report.
    Study(cmd::study::Args),
    /// The whole study on the built-in phantom.
    Demo(cmd::demo::Args),
    /// Weibull fit of grain strengths (MLE or least squares) with confidence intervals.
    Weibull(cmd::weibull::Args),
    /// Regressions y = f(x) (linear, exponential, power) with R^2 and MSE.
    Fit(cmd::fit::Args),
    /// Size, shape indexes (EI, FI, SI, convexity) and F_D of every grain, with meshes.
    Measure(cmd::measure::Args),
    /// 3D box-counting fractal dimension of a binary volume, each label, or a mesh.
    Fractal(cmd::fractal::Args),
    /// Numerical single-particle crushing test (bonded-block DEM) of one grain.
    Crush(cmd::crush::Args),
    /// Scale the bond strengths until the simulated Weibull sigma_0 matches a target.
    Calibrate(cmd::calibrate::Args),
    /// Convergence of the crush strength with N_c over seeds, grains and section modes.
    Convergence(cmd::convergence::Args),
}

fn main() {
    let cli = Cli::parse();
    if let Some(b) = cli.memory_limit {
        grainbreak_volume::budget::set_memory_limit(b);
    }
    let result: anyhow::Result<()> = match cli.command {
        Command::Info(a) => cmd::info::run(a),
        Command::Crush(a) => cmd::crush::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Convergence(a) => cmd::convergence::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Phantom(a) => cmd::phantom::run(a),
        Command::Segment(a) => cmd::segment::run(a),
        Command::FgTrain(a) => cmd::fg_train::run(a),
        Command::Stitch(a) => cmd::stitch::run(a),
        Command::Score(a) => cmd::score::run(a),
        Command::Study(a) => cmd::study::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Weibull(a) => cmd::weibull::run(a),
        Command::Fit(a) => cmd::fit::run(a),
        Command::Measure(a) => cmd::measure::run(a),
        Command::Fractal(a) => cmd::fractal::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
