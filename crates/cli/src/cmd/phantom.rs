//! `grainbreak phantom`: synthetic micro-CT sand with exact ground truth.

use anyhow::{bail, Result};
use grainbreak_volume::phantom::{self, Packing, PhantomParams};
use grainbreak_volume::units;
use std::path::PathBuf;

#[derive(clap::Args, Clone)]
pub struct Args {
    /// Output directory (grey.tif, labels.tif, grains.csv).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub p: PhantomArgs,
    /// Touching spheres instead of angular grains, written slab by slab as `grey.zarr` and
    /// `labels.zarr` in --out (for volumes larger than memory: bench/scale). Uses --shape,
    /// --voxel-size, --sizes (diameters), --noise and --seed.
    #[arg(long)]
    pub spheres: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Clone)]
pub struct PhantomArgs {
    /// Volume shape ZxYxX in voxels.
    #[arg(long, default_value = "96x256x256")]
    pub shape: String,
    /// Voxel size (metres or with a unit: 20um).
    #[arg(long, default_value = "20um")]
    pub voxel_size: String,
    /// Number of grains placed (heavily cut ones are dropped).
    #[arg(long, default_value_t = 100)]
    pub grains: usize,
    #[arg(long, value_enum, default_value_t = Packing::Dense)]
    pub packing: Packing,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Point-spread blur sigma, voxels.
    #[arg(long, default_value_t = 1.0)]
    pub blur: f64,
    /// Noise SD as a fraction of the grain-pore contrast.
    #[arg(long, default_value_t = 0.06)]
    pub noise: f64,
    /// Ring-artefact amplitude as a fraction of the contrast.
    #[arg(long, default_value_t = 0.0)]
    pub rings: f64,
    /// Grain size range (volume-equivalent diameter), e.g. 1.2mm:2.0mm; scaled to fit the box.
    #[arg(long, default_value = "1.2mm:2.0mm")]
    pub sizes: String,
    /// Fraction of non-convex (two-lobed) grains.
    #[arg(long, default_value_t = 0.3)]
    pub lobes: f64,
}

impl PhantomArgs {
    pub fn params(&self) -> Result<PhantomParams> {
        let Some((lo, hi)) = self.sizes.split_once(':') else {
            bail!("--sizes `{}`: give MIN:MAX, e.g. 1.2mm:2.0mm", self.sizes)
        };
        Ok(PhantomParams {
            shape: units::parse_shape(&self.shape)?,
            voxel_size_m: units::parse_length_m(&self.voxel_size)?,
            n_grains: self.grains,
            packing: self.packing,
            seed: self.seed,
            d_min_m: units::parse_length_m(lo)?,
            d_max_m: units::parse_length_m(hi)?,
            lobe_probability: self.lobes,
            blur_sigma_vox: self.blur,
            noise_sd: self.noise,
            rings: self.rings,
            ..PhantomParams::default()
        })
    }
}

/// Generate and write a phantom, returning its JSON summary.
pub fn make(
    out: &std::path::Path,
    p: &PhantomParams,
) -> Result<(phantom::Phantom, serde_json::Value)> {
    let t = std::time::Instant::now();
    let ph = phantom::generate(p)?;
    let t_gen = t.elapsed().as_secs_f64();
    phantom::write_dir(&ph, out)?;
    let d: Vec<f64> = ph.grains.iter().map(|g| g.d_eq_m * 1e3).collect();
    let mean_d = d.iter().sum::<f64>() / d.len().max(1) as f64;
    let solid = ph.labels.data().iter().filter(|&&l| l > 0).count() as f64 / ph.labels.len() as f64;
    let j = serde_json::json!({
        "out": out,
        "shape": p.shape,
        "voxel_size_m": p.voxel_size_m,
        "n_grains": ph.grains.len(),
        "n_nonconvex": ph.grains.iter().filter(|g| !g.convex).count(),
        "n_touching_border": ph.grains.iter().filter(|g| g.touches_border).count(),
        "n_contacts": ph.n_contacts,
        "fraction_touching": phantom::touching_fraction(&ph.labels),
        "solid_fraction": solid,
        "size_scale": ph.size_scale,
        "d_eq_mm_mean": mean_d,
        "d_eq_mm_min": d.iter().cloned().fold(f64::INFINITY, f64::min),
        "d_eq_mm_max": d.iter().cloned().fold(0.0, f64::max),
        "seed": p.seed,
        "seconds": t_gen,
    });
    Ok((ph, j))
}

pub fn print_summary(j: &serde_json::Value) {
    println!("phantom   {}", j["out"].as_str().unwrap_or(""));
    println!(
        "grains    {} ({} non-convex, {} cut by the border), {:.0} % touch a neighbour",
        j["n_grains"],
        j["n_nonconvex"],
        j["n_touching_border"],
        j["fraction_touching"].as_f64().unwrap_or(0.0) * 100.0
    );
    println!(
        "sizes     d_eq {:.3} .. {:.3} mm (mean {:.3} mm; range scaled by {:.3} to fit)",
        j["d_eq_mm_min"].as_f64().unwrap_or(0.0),
        j["d_eq_mm_max"].as_f64().unwrap_or(0.0),
        j["d_eq_mm_mean"].as_f64().unwrap_or(0.0),
        j["size_scale"].as_f64().unwrap_or(0.0)
    );
    println!(
        "solid     {:.1} % of the volume",
        j["solid_fraction"].as_f64().unwrap_or(0.0) * 100.0
    );
    println!("files     grey.tif (u16), labels.tif (u32 ground truth), grains.csv (exact geometry, SI units)");
}

pub fn run(a: Args) -> Result<()> {
    if a.spheres {
        return run_spheres(&a);
    }
    let p = a.p.params()?;
    let (_, j) = make(&a.out, &p)?;
    if a.json {
        println!("{}", serde_json::to_string(&j)?);
    } else {
        print_summary(&j);
    }
    Ok(())
}

/// Slabs of a sphere packing for the streamed Zarr writer.
struct SphereSlabs<'a> {
    pack: &'a phantom::spheres::SpherePack,
    pb: indicatif::ProgressBar,
}

impl grainbreak_volume::io::zarr::SliceSource for SphereSlabs<'_> {
    fn fill_u16(
        &mut self,
        z0: usize,
        buf: &mut [u16],
    ) -> Result<(), grainbreak_volume::VolumeError> {
        self.pack.render(z0, None, Some(buf));
        self.pb
            .inc((buf.len() / (self.pack.shape[1] * self.pack.shape[2])) as u64);
        Ok(())
    }
    fn fill_u32(
        &mut self,
        z0: usize,
        buf: &mut [u32],
    ) -> Result<(), grainbreak_volume::VolumeError> {
        self.pack.render(z0, Some(buf), None);
        self.pb
            .inc((buf.len() / (self.pack.shape[1] * self.pack.shape[2])) as u64);
        Ok(())
    }
}

fn run_spheres(a: &Args) -> Result<()> {
    use grainbreak_volume::io::zarr::write_zarr_from_slices;
    let t = std::time::Instant::now();
    let shape = units::parse_shape(&a.p.shape)?;
    let vox = units::parse_length_m(&a.p.voxel_size)?;
    let Some((lo, hi)) = a.p.sizes.split_once(':') else {
        bail!(
            "--sizes `{}`: give MIN:MAX diameters, e.g. 0.36mm:0.44mm",
            a.p.sizes
        )
    };
    let (dlo, dhi) = (units::parse_length_m(lo)?, units::parse_length_m(hi)?);
    let sp = phantom::spheres::SphereParams {
        shape,
        r_min: dlo / vox / 2.0,
        r_max: dhi / vox / 2.0,
        contact: 0.9,
        solid_fraction: 0.45,
        noise: a.p.noise,
        seed: a.p.seed,
    };
    let pack = phantom::spheres::pack(&sp)?;
    std::fs::create_dir_all(&a.out)?;
    for (name, dtype) in [
        ("grey.zarr", grainbreak_volume::DType::U16),
        ("labels.zarr", grainbreak_volume::DType::U32),
    ] {
        let pb = super::common::progress(shape[0] as u64, name, a.json);
        let mut src = SphereSlabs { pack: &pack, pb };
        write_zarr_from_slices(&a.out.join(name), shape, dtype, [vox; 3], &mut src)?;
        src.pb.finish_and_clear();
    }
    let j = serde_json::json!({
        "out": a.out,
        "shape": shape,
        "voxel_size_m": vox,
        "n_grains": pack.centres.len(),
        "r_vox_min": sp.r_min,
        "r_vox_max": sp.r_max,
        "contact": sp.contact,
        "seed": sp.seed,
        "seconds": t.elapsed().as_secs_f64(),
    });
    if a.json {
        println!("{}", serde_json::to_string(&j)?);
    } else {
        println!(
            "{} touching spheres (d {} .. {}) in {}/grey.zarr (u16) and labels.zarr (u32 truth)",
            pack.centres.len(),
            lo,
            hi,
            a.out.display()
        );
    }
    Ok(())
}
