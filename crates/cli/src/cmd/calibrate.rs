//! `grainbreak calibrate`: scale the bond strengths until the Weibull sigma_0 of the simulated
//! grain strengths matches a target (the paper calibrates to its lab's 50.65 MPa and reaches
//! 51.38 MPa). The work is in `grainbreak_study::calibrate`.

use anyhow::{bail, Context, Result};
use grainbreak_dem::Params;
use grainbreak_study::calibrate::{calibrate, CalibrateOptions};
use grainbreak_volume::units;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folder of closed grain meshes (STL, PLY, OBJ), e.g. the grains of a study.
    #[arg(long)]
    pub grains: PathBuf,
    /// Target Weibull characteristic strength: 51.38MPa, 5.138e7 (Pa), 0.05GPa.
    #[arg(long, value_name = "STRESS")]
    pub target_sigma0: String,
    /// TOML file of crusher parameters to start from (defaults: Table 1 of the paper).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder: calibration.json, crush_calibrated.toml and the per-round cache.
    #[arg(long, default_value = "calibrate-out")]
    pub out: PathBuf,
    /// Number of Voronoi blocks N_c (overrides the configuration).
    #[arg(long)]
    pub blocks: Option<usize>,
    /// Length of one mesh coordinate unit (1mm, 1um, 1m); STL files carry no unit.
    #[arg(long, default_value = "1mm")]
    pub mesh_unit: String,
    /// Rescale every grain to this volume-equivalent diameter, e.g. 1.5mm.
    #[arg(long, value_name = "LENGTH", conflicts_with = "scale_to_range")]
    pub scale_to_d: Option<String>,
    /// Map the grains' sizes onto this range, keeping their relative sizes: 1.2mm,1.8mm
    /// (the smallest grain becomes the lower end, the largest the upper; log-affine).
    #[arg(long, value_name = "LO,HI")]
    pub scale_to_range: Option<String>,
    /// Stop when sigma_0 is within this relative tolerance of the target.
    #[arg(long, default_value_t = 0.02)]
    pub tolerance: f64,
    /// At most this many rounds (each crushes every grain).
    #[arg(long, default_value_t = 6)]
    pub max_rounds: usize,
    /// Diameter in sigma_f = F / d^2: platen-gap (the paper's simulations) or d-eq.
    #[arg(long, default_value = "platen-gap", value_name = "platen-gap|d-eq")]
    pub diameter: String,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    super::study::set_threads(a.threads)?;
    let target = units::parse_stress_pa(&a.target_sigma0).context("--target-sigma0")?;
    let platen_gap = match a.diameter.as_str() {
        "platen-gap" => true,
        "d-eq" => false,
        d => bail!("--diameter `{d}`: use platen-gap or d-eq"),
    };
    let mut params = match &a.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Params::from_toml(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => Params::default(),
    };
    if let Some(n) = a.blocks {
        params.n_blocks = n;
    }
    params.validate().context("crusher parameters")?;
    let unit = units::parse_length_m(&a.mesh_unit).context("--mesh-unit")?;
    let scale = super::common::mesh_scale(a.scale_to_d.as_deref(), a.scale_to_range.as_deref())?;
    let (grains, _, issues) = grainbreak_study::mesh_input::load_meshes(
        &a.grains,
        unit,
        scale,
        None,
        &grainbreak_morph::MeasureOptions {
            boxcount: None,
            convexity: false,
            ..Default::default()
        },
    )
    .map_err(anyhow::Error::msg)?;
    for i in &issues {
        eprintln!("warning: skipped {i}");
    }
    let opts = CalibrateOptions {
        target_sigma0_pa: target,
        tolerance: a.tolerance,
        max_rounds: a.max_rounds,
        platen_gap,
    };
    opts.validate(grains.len(), &params)?;
    crate::cmd::common::prepare_out_dir(&a.out)?;
    let pb = if a.quiet || a.json {
        indicatif::ProgressBar::hidden()
    } else {
        let pb = indicatif::ProgressBar::new_spinner();
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} calibrating: {pos} grain crushes {elapsed_precise}",
            )
            .unwrap(),
        );
        pb
    };
    let tick = || pb.inc(1);
    let cal: Vec<_> = grains.iter().map(|g| (g.label, &g.mesh)).collect();
    let c = calibrate(&cal, &params, &opts, &a.out.join("cache"), &tick)?;
    pb.finish_and_clear();
    let mut calibrated = params.clone();
    calibrated.bond_tensile_strength_pa = c.bond_tensile_strength_pa;
    calibrated.bond_cohesion_pa = c.bond_cohesion_pa;
    let json = serde_json::to_string_pretty(&c)?;
    grainbreak_volume::atomic::write_atomic_bytes(
        &a.out.join("calibration.json"),
        json.as_bytes(),
    )?;
    let toml = format!(
        "# Crusher parameters calibrated by `grainbreak calibrate` to sigma_0 = {:.3} MPa\n\
         # (achieved {:.3} MPa, m = {:.3}, {} grains; bond strengths x {:.4}).\n{}",
        target / 1e6,
        c.achieved_sigma0_pa / 1e6,
        c.achieved_m,
        grains.len(),
        c.factor,
        calibrated.to_toml()
    );
    grainbreak_volume::atomic::write_atomic_bytes(
        &a.out.join("crush_calibrated.toml"),
        toml.as_bytes(),
    )?;
    if a.json {
        println!("{}", serde_json::to_string(&c)?);
    } else {
        for r in &c.rounds {
            println!(
                "round     factor {:.4}: sigma_0 = {:.3} MPa, m = {:.3} (n = {}, {} failed)",
                r.factor,
                r.sigma0_pa / 1e6,
                r.m,
                r.n,
                r.n_failed
            );
        }
        println!(
            "result    {}: sigma_0 = {:.3} MPa for target {:.3} MPa, m = {:.3}",
            if c.converged {
                "converged"
            } else {
                "NOT converged (best round kept)"
            },
            c.achieved_sigma0_pa / 1e6,
            target / 1e6,
            c.achieved_m
        );
        println!(
            "bonds     tensile strength {:.3} MPa, cohesion {:.3} MPa (x {:.4})",
            c.bond_tensile_strength_pa / 1e6,
            c.bond_cohesion_pa / 1e6,
            c.factor
        );
        println!(
            "written   {}",
            a.out.join("crush_calibrated.toml").display()
        );
    }
    if !c.converged {
        bail!(
            "calibration did not reach the target within {} rounds (best {:.3} MPa)",
            a.max_rounds,
            c.achieved_sigma0_pa / 1e6
        );
    }
    Ok(())
}
