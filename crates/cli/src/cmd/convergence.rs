//! `grainbreak convergence`: how the crusher's strength converges with the number of Voronoi
//! cells N_c, over seeds, grains and bond-section modes. Argument parsing and printing only;
//! the work is `grainbreak_study::convergence`.

use anyhow::{bail, Context, Result};
use grainbreak_dem::geometry::pose::scale_to_d_eq;
use grainbreak_dem::model::params::BondSection;
use grainbreak_dem::Params;
use grainbreak_morph::read_closed_mesh;
use grainbreak_study::convergence::{markdown, run_convergence, ConvergenceSpec};
use grainbreak_volume::units;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Grain meshes (STL, PLY, OBJ), one or more.
    #[arg(required = true)]
    pub grains: Vec<PathBuf>,
    /// Output directory: convergence.csv (every run), convergence_summary.csv, convergence.md, convergence_figure.png/.svg (mean sigma_f against N_c),
    /// runs/ (the resumable cache).
    #[arg(long)]
    pub out: PathBuf,
    /// N_c levels, comma-separated.
    #[arg(long, default_value = "125,250,500,1000,2000", value_delimiter = ',')]
    pub blocks: Vec<usize>,
    /// Seeds of the block models, comma-separated.
    #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Bond-section modes, comma-separated (face, pfc, pfc-area).
    #[arg(long, default_value = "face,pfc,pfc-area", value_delimiter = ',')]
    pub sections: Vec<String>,
    /// Rescale every grain to this volume-equivalent diameter (the paper's grains: 1.2-1.8 mm).
    #[arg(long, value_name = "LENGTH", default_value = "1.5mm")]
    pub scale_to_d: String,
    /// TOML file of the other crusher parameters (defaults: Table 1 of the paper).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let params = match &a.config {
        Some(p) => {
            let t =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Params::from_toml(&t).with_context(|| format!("{}", p.display()))?
        }
        None => Params::default(),
    };
    let sections = a
        .sections
        .iter()
        .map(|s| match s.as_str() {
            "face" => Ok(BondSection::Face),
            "pfc" => Ok(BondSection::Pfc),
            "pfc-area" => Ok(BondSection::PfcArea),
            _ => bail!("--sections `{s}`: use face, pfc or pfc-area"),
        })
        .collect::<Result<Vec<_>>>()?;
    if a.blocks.iter().any(|&n| !(10..=100_000).contains(&n)) {
        bail!("--blocks: each N_c must be in 10..=100000");
    }
    if a.seeds.len() > 100 || a.blocks.len() > 20 || a.grains.len() > 1000 {
        bail!("at most 1000 grains, 20 N_c levels and 100 seeds");
    }
    let d = units::parse_length_m(&a.scale_to_d)
        .with_context(|| format!("--scale-to-d `{}`", a.scale_to_d))?;
    let mut grains = Vec::new();
    for g in &a.grains {
        let m = read_closed_mesh(g)
            .with_context(|| format!("{}: cannot use this mesh as a grain", g.display()))?;
        let name = g
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| g.display().to_string());
        grains.push((name, scale_to_d_eq(&m, d)?));
    }
    let spec = ConvergenceSpec {
        grains,
        n_cells: a.blocks.clone(),
        seeds: a.seeds.clone(),
        sections,
        params,
    };
    let n =
        (spec.grains.len() * spec.sections.len() * spec.n_cells.len() * spec.seeds.len()) as u64;
    let pb = crate::cmd::common::progress(n, "crushes", a.quiet);
    if let Some(t) = a.threads {
        crate::cmd::common::check_threads(t)?;
    }
    let threads = a.threads.unwrap_or(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting worker threads")?;
    let tick = || pb.inc(1);
    let c = pool
        .install(|| run_convergence(&spec, &a.out, &tick))
        .map_err(|e| anyhow::anyhow!(e))?;
    pb.finish_and_clear();
    let write = |name: &str, text: &str| {
        grainbreak_volume::atomic::write_atomic_bytes(&a.out.join(name), text.as_bytes())
            .with_context(|| format!("writing {name}"))
    };
    let mut runs = String::from(
        "grain,section,n_cells,seed,n_blocks,peak_force_n,sigma_f_pa,peak_closure_ratio,n_primary_fragments,steps,wall_s\n",
    );
    for r in &c.runs {
        runs.push_str(&format!(
            "{},{},{},{},{},{:e},{:e},{:e},{},{},{:.3}\n",
            r.grain,
            r.section,
            r.n_cells,
            r.seed,
            r.n_blocks,
            r.peak_force_n,
            r.sigma_f_pa,
            r.peak_closure_ratio,
            r.n_primary_fragments,
            r.steps,
            r.wall_s
        ));
    }
    write("convergence.csv", &runs)?;
    let mut cells = String::from(
        "grain,section,n_cells,n_runs,mean_sigma_f_pa,cv_sigma_f,mean_peak_closure_ratio,mean_primary_fragments\n",
    );
    for x in &c.cells {
        cells.push_str(&format!(
            "{},{},{},{},{:e},{:e},{:e},{}\n",
            x.grain,
            x.section,
            x.n_cells,
            x.n_runs,
            x.mean_sigma_f_pa,
            x.cv_sigma_f,
            x.mean_peak_closure_ratio,
            x.mean_primary_fragments
        ));
    }
    write("convergence_summary.csv", &cells)?;
    let md = markdown(&c);
    write("convergence.md", &md)?;
    grainbreak_study::figures::convergence::write_convergence_figure(&c, &a.out)
        .context("drawing convergence_figure.png")?;
    println!("{md}");
    Ok(())
}
