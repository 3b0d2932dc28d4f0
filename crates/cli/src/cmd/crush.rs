//! `grainbreak crush`: numerical single-particle crushing test of one grain (bonded-block DEM,
//! paper section 2.4). Argument parsing and printing only; the work is in `grainbreak_dem`.

use crate::cmd::common::{load, InputArgs};
use anyhow::{bail, Context, Result};
use grainbreak_dem::geometry::pose::scale_to_d_eq;
use grainbreak_dem::model::params::BondSection;
use grainbreak_dem::output::{write_atomic, write_outputs};
use grainbreak_dem::run::Crusher;
use grainbreak_dem::Params;
use grainbreak_morph::{label_to_mesh, read_closed_mesh, MeshFormat, TriMesh};
use grainbreak_volume::units;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Grain geometry: a closed mesh (STL, PLY, OBJ) or a label volume (with --label).
    pub geometry: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// TOML file of crusher parameters (defaults: Table 1 of the paper).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Label of the grain in a label volume.
    #[arg(long)]
    pub label: Option<u32>,
    /// Rescale the grain to this volume-equivalent diameter, e.g. 1.5mm.
    #[arg(long, value_name = "LENGTH")]
    pub scale_to_d: Option<String>,
    /// Length of one mesh coordinate unit (1m, 1mm, 1um, ...); ignored with --scale-to-d.
    #[arg(long, default_value = "1m")]
    pub mesh_unit: String,
    /// Number of Voronoi blocks N_c (overrides the configuration).
    #[arg(long)]
    pub blocks: Option<usize>,
    /// RNG seed of the block model (overrides the configuration).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Bond cross-section: face (default), pfc (PFC 7: minimum-enclosing-sphere disc) or
    /// pfc-area (a disc of the shared face's area).
    #[arg(long, value_name = "face|pfc")]
    pub section: Option<String>,
    /// Rerun at half the platen velocity and half the time step and report the change of the
    /// peak force (a quasi-static check; doubles the run time at least).
    #[arg(long)]
    pub check_rate: bool,
    /// Gaussian smoothing (voxels) of the label surface before meshing.
    #[arg(long, default_value_t = 1.0)]
    pub smooth: f64,
    /// Print one JSON object (the summary) on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

fn load_grain(a: &Args) -> Result<TriMesh> {
    if MeshFormat::from_path(&a.geometry).is_some() {
        if a.label.is_some() {
            bail!("--label applies to label volumes, not to a mesh");
        }
        let unit = units::parse_length_m(&a.mesh_unit)
            .with_context(|| format!("--mesh-unit `{}`", a.mesh_unit))?;
        let m = read_closed_mesh(&a.geometry).with_context(|| {
            format!("{}: cannot use this mesh as a grain", a.geometry.display())
        })?;
        Ok(m.scaled(unit))
    } else {
        let label = a.label.context(
            "GEOMETRY is not a mesh file: pass --label N to crush one grain of a label volume",
        )?;
        let (v, _) = load(&a.geometry, &a.input)?;
        let labels = v
            .into_labels()
            .context("GEOMETRY must be an integer label volume or a mesh")?;
        let m = label_to_mesh(
            labels.data(),
            labels.shape(),
            labels.spacing_m(),
            label,
            a.smooth,
        )
        .with_context(|| format!("meshing label {label}"))?;
        Ok(m)
    }
}

fn params(a: &Args) -> Result<Params> {
    let p = match &a.config {
        Some(path) => {
            let t = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            Params::from_toml(&t).with_context(|| format!("{}", path.display()))?
        }
        None => Params::default(),
    };
    params_from(p, a)
}

/// `base` with this command line's overrides (`--blocks`, `--seed`, `--section`), validated.
/// The Python package builds `base` from its keywords and calls this too.
pub fn params_from(base: Params, a: &Args) -> Result<Params> {
    let mut p = base;
    if let Some(n) = a.blocks {
        p.n_blocks = n;
    }
    if let Some(s) = a.seed {
        p.seed = s;
    }
    if let Some(s) = &a.section {
        p.bond_section = match s.as_str() {
            "face" => BondSection::Face,
            "pfc" => BondSection::Pfc,
            "pfc-area" => BondSection::PfcArea,
            _ => bail!("--section `{s}`: use face, pfc or pfc-area"),
        };
    }
    p.validate()?;
    Ok(p)
}

/// Run a prepared crusher to the end with a progress bar.
fn crush_once(c: Crusher, quiet: bool, label: &str) -> Result<grainbreak_dem::CrushRun> {
    let max_closure = c.p.max_closure_ratio;
    let pb = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(1000)
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix:>8} [{bar:30}] closure {pos}/1000 of max  {msg}  {elapsed_precise}",
        )
        .unwrap()
        .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    let run = grainbreak_dem::crush::run(c, |pr| {
        pb.set_position(((pr.closure_ratio / max_closure) * 1000.0).clamp(0.0, 1000.0) as u64);
        pb.set_message(format!(
            "step {} F {:.2} N peak {:.2} N broken {}",
            pr.step, pr.force_n, pr.peak_n, pr.broken
        ));
    })?;
    pb.finish_and_clear();
    Ok(run)
}

pub fn run(a: Args) -> Result<()> {
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    crate::cmd::common::check_threads(threads)?;
    // Running inside the pool keeps every per-step parallel loop on the pool's own workers
    // (no cross-thread hand-off per loop; that cost ~30 % at one thread).
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting worker threads")?;
    pool.install(|| run_in_pool(a))
}

fn run_in_pool(a: Args) -> Result<()> {
    let mut inputs: Vec<&std::path::Path> = vec![&a.geometry];
    inputs.extend(a.config.as_deref());
    crate::cmd::common::refuse_inputs_inside(&inputs, &a.out, "--out")?;
    let p = params(&a)?;
    let mut mesh = load_grain(&a)?;
    if let Some(d) = &a.scale_to_d {
        let d_m = units::parse_length_m(d).with_context(|| format!("--scale-to-d `{d}`"))?;
        mesh = scale_to_d_eq(&mesh, d_m)?;
    }
    grainbreak_dem::geometry::pose::check_grain_size(&mesh)?;
    crate::cmd::common::prepare_out_dir(&a.out)?;
    let t = Instant::now();
    let c = grainbreak_dem::crush::prepare(&mesh, &p)?;
    let build_s = t.elapsed().as_secs_f64();
    if !a.json {
        let r = &c.model.report;
        eprintln!(
            "block model: {} blocks, {} bonds from {} cells in {:.2} s; volume error {:+.3} %; unmatched face area {:.3} %",
            r.n_blocks,
            r.n_bonds,
            r.n_cells,
            build_s,
            100.0 * r.volume_error_rel,
            100.0 * r.unmatched_face_area_ratio
        );
    }
    let run = crush_once(c, a.json, "crush")?;
    let (c, out) = (&run.crusher, &run.outcome);
    write_outputs(&a.out, c, out)?;
    let mut rate = None;
    if a.check_rate {
        // The same block model (built again: deterministic) at half the speed and half the
        // smallest step of the first run.
        let p2 = Params {
            platen_velocity_m_s: 0.5 * p.platen_velocity_m_s,
            ramp_time_s: 2.0 * p.ramp_time_s,
            dt_s: Some(0.5 * c.dt_min_s),
            ..p.clone()
        };
        let run2 = crush_once(
            grainbreak_dem::crush::prepare(&mesh, &p2)?,
            a.json,
            "half-rate",
        )?;
        let c2 = &run2.crusher;
        let change = (c2.monitor.peak_force_n - c.monitor.peak_force_n) / c.monitor.peak_force_n;
        let j = serde_json::json!({
            "peak_force_n": c.monitor.peak_force_n,
            "peak_force_half_rate_n": c2.monitor.peak_force_n,
            "relative_change": change,
            "velocity_m_s": [p.platen_velocity_m_s, 0.5 * p.platen_velocity_m_s],
            "dt_s": [c.dt_min_s, 0.5 * c.dt_min_s],
        });
        write_atomic(&a.out.join("rate_check.json"), |w| {
            w.write_all(serde_json::to_string_pretty(&j).unwrap().as_bytes())
        })?;
        rate = Some(j);
    }
    let s = &out.summary;
    if a.json {
        let mut v = serde_json::to_value(s)?;
        if let Some(r) = rate {
            v["rate_check"] = r;
        }
        println!("{}", serde_json::to_string(&v)?);
        return Ok(());
    }
    println!(
        "crush of {} ({} blocks, {} bonds), stopped by {:?}",
        a.geometry.display(),
        s.n_blocks,
        s.n_bonds,
        s.stop_reason
    );
    println!(
        "  platen gap d          {:.4} mm   (volume-equivalent d {:.4} mm)",
        s.d_platen_m * 1e3,
        s.d_eq_m * 1e3
    );
    println!(
        "  peak force            {:.3} N at {:.4} mm closure",
        s.peak_force_n,
        s.displacement_at_peak_m * 1e3
    );
    println!("  sigma_f = F / d^2     {:.3} MPa", s.sigma_f_pa / 1e6);
    println!(
        "  broken bonds          {} ({} tension, {} shear)",
        s.n_broken, s.n_broken_tension, s.n_broken_shear
    );
    println!(
        "  fragments             {} ({} primary, {} isolated blocks); ignoring unloaded bonds: {} ({} primary)",
        s.n_fragments,
        s.n_primary_fragments,
        s.fragments_strict.n_isolated_blocks,
        s.fragments_loose.n_fragments,
        s.fragments_loose.n_primary_fragments
    );
    println!(
        "  quasi-static          top/bottom force mismatch {:.2} %, kinetic/strain {:.2e} (before the peak)",
        100.0 * s.quasi_static.max_force_mismatch,
        s.quasi_static.max_kinetic_strain_ratio
    );
    if let Some(r) = rate {
        println!(
            "  rate check            peak at half rate {:.3} N ({:+.2} %)",
            r["peak_force_half_rate_n"].as_f64().unwrap_or(0.0),
            100.0 * r["relative_change"].as_f64().unwrap_or(0.0)
        );
    }
    println!(
        "  run                   {} steps of {:.3e} s in {:.1} s ({:.0} steps/s, {:.2e} interaction updates/s, {} threads)",
        s.steps, s.dt_s, s.wall_s, s.steps_per_s, s.interaction_updates_per_s, s.threads
    );
    println!("  outputs in            {}", display(&a.out));
    Ok(())
}

fn display(p: &Path) -> String {
    p.display().to_string()
}
