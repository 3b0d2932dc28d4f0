//! `grainbreak fractal`: 3D box-counting dimension of a binary volume, of every label of a
//! label volume, or of a closed mesh.

use super::common::{load, progress, InputArgs, ValueName};
use anyhow::{bail, Context, Result};
use grainbreak_morph::{
    box_count, box_count_labels, box_count_mesh, read_closed_mesh, Anchor, BoxCountOptions,
    BoxCountResult, CountMode, MaxSize, MeshFormat, SizeLadder,
};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Binary volume (non-zero = object), label volume (one result per label) or mesh file.
    pub input: PathBuf,
    /// Count boxes holding object voxels (mass), both phases (boundary) or outline voxels.
    #[arg(long, value_enum, default_value_t = CountMode::Mass)]
    pub mode: CountMode,
    /// Box sizes in voxels: pow2 (1, 2, 4, ...), geom:F (round(F^k)) or a list like 1,3,9,27.
    #[arg(long, default_value = "pow2")]
    pub sizes: String,
    /// Largest box: half the object's largest extent, or N voxels.
    #[arg(long, default_value = "half")]
    pub max_size: String,
    /// Grid offsets per axis and size; the smallest count is kept (1 = aligned grid only).
    #[arg(long, default_value_t = 1)]
    pub offsets: usize,
    /// Fit only box sizes A..=B voxels, e.g. 2:16.
    #[arg(long, value_name = "A:B")]
    pub fit_range: Option<String>,
    /// Re-voxelise each object to N voxels across first (size-normalised F_D). Meshes use 64
    /// when not given.
    #[arg(long, value_name = "N")]
    pub normalise: Option<usize>,
    /// Grid anchored at each object's bounding box (default) or at the array's first voxel.
    #[arg(long, value_enum, default_value_t = Anchor::BoundingBox)]
    pub anchor: Anchor,
    /// Treat an integer volume as binary (all non-zero voxels one object) even if it has
    /// several labels.
    #[arg(long)]
    pub binary: bool,
    #[command(flatten)]
    pub volume: InputArgs,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The library's box-counting options for these arguments.
pub fn options(a: &Args) -> Result<BoxCountOptions> {
    let mode = a.mode;
    let sizes = if a.sizes == "pow2" {
        SizeLadder::Pow2
    } else if let Some(f) = a.sizes.strip_prefix("geom:") {
        SizeLadder::Geometric(
            f.parse()
                .with_context(|| format!("--sizes `{}`: geom:F needs a number F > 1", a.sizes))?,
        )
    } else {
        let v: Result<Vec<usize>, _> = a
            .sizes
            .split(',')
            .map(|s| s.trim().parse::<usize>())
            .collect();
        SizeLadder::List(v.with_context(|| {
            format!(
                "--sizes `{}`: use pow2, geom:F or a list like 1,3,9,27",
                a.sizes
            )
        })?)
    };
    let max_size =
        if a.max_size == "half" {
            MaxSize::Half
        } else {
            MaxSize::Voxels(a.max_size.parse().with_context(|| {
                format!("--max-size `{}`: use half or a voxel count", a.max_size)
            })?)
        };
    let fit_range = match &a.fit_range {
        None => None,
        Some(s) => {
            let (lo, hi) = s
                .split_once(':')
                .with_context(|| format!("--fit-range `{s}`: use A:B in voxels"))?;
            Some((
                lo.trim()
                    .parse()
                    .with_context(|| format!("--fit-range `{s}`"))?,
                hi.trim()
                    .parse()
                    .with_context(|| format!("--fit-range `{s}`"))?,
            ))
        }
    };
    Ok(BoxCountOptions {
        mode,
        sizes,
        max_size,
        anchor: a.anchor,
        offsets: a.offsets,
        fit_range,
    })
}

/// One object's result as `--json` writes it.
pub fn to_json(
    label: Option<u32>,
    n_voxels: Option<usize>,
    r: &Result<BoxCountResult, String>,
) -> serde_json::Value {
    match r {
        Ok(r) => serde_json::json!({
            "label": label, "n_voxels": n_voxels, "fd": r.fd, "r2": r.r2, "n_fit": r.n_fit,
            "n_beyond_object": r.n_beyond_object, "object_extent_vox": r.object_extent_vox,
            "sizes_vox": r.sizes_vox, "counts": r.counts, "local_slopes": r.local_slopes,
        }),
        Err(e) => serde_json::json!({ "label": label, "n_voxels": n_voxels, "error": e }),
    }
}

fn print_one(name: &str, r: &Result<BoxCountResult, String>) {
    match r {
        Ok(r) => {
            println!(
                "{name}: F_D = {:.4}, R^2 = {:.4} ({} sizes fitted)",
                r.fd, r.r2, r.n_fit
            );
            if r.n_beyond_object > 0 {
                println!(
                    "  {} size(s) larger than the object's extent of {} voxels: counted, not fitted",
                    r.n_beyond_object, r.object_extent_vox
                );
            }
            println!("  {:>8} {:>12} {:>12}", "r (vox)", "N(r)", "local slope");
            for (i, (s, n)) in r.sizes_vox.iter().zip(&r.counts).enumerate() {
                let slope = if i == 0 {
                    String::new()
                } else {
                    format!("{:.4}", r.local_slopes[i - 1])
                };
                println!("  {s:>8} {n:>12} {slope:>12}");
            }
        }
        Err(e) => println!("{name}: not counted: {e}"),
    }
}

pub fn run(a: Args) -> Result<()> {
    let opts = options(&a)?;
    type Object = (Option<u32>, Option<usize>, Result<BoxCountResult, String>);
    let mut objects: Vec<Object> = Vec::new();
    let kind;
    let t0 = std::time::Instant::now();
    let mut t_start = t0;
    if MeshFormat::from_path(&a.input).is_some() {
        kind = "mesh";
        let mesh = read_closed_mesh(&a.input)
            .with_context(|| format!("{}: cannot box-count this mesh", a.input.display()))?;
        let r = box_count_mesh(&mesh, a.normalise.unwrap_or(64), &opts)?;
        objects.push((None, None, Ok(r)));
    } else {
        let (v, _) = load(&a.input, &a.volume)?;
        // Counting time excludes reading the file.
        t_start = std::time::Instant::now();
        let (shape, sp) = (v.shape(), v.spacing_m());
        let aniso = sp.iter().any(|s| (s / sp[0] - 1.0).abs() > 1e-6);
        if aniso && a.normalise.is_none() && !a.json {
            eprintln!("warning: anisotropic voxels {sp:?} m: box sizes are in voxels; --normalise N resamples to cubic voxels");
        }
        // A binary u8 mask is counted in place: widening it to u32 labels first would cost
        // more than the counting (4 bytes per voxel written, twice).
        let binary_u8 = match &v {
            grainbreak_volume::AnyVolume::U8(m) if a.normalise.is_none() => {
                let max = m.data().iter().copied().max().unwrap_or(0);
                if max == 0 {
                    bail!("{}: empty volume (every voxel is 0)", a.input.display());
                }
                (max == 1 || a.binary).then_some(m)
            }
            _ => None,
        };
        if let Some(m) = binary_u8 {
            kind = "binary";
            let r = box_count(m.data(), shape, &opts)?;
            // Byte counters over runs of 255 voxels: a vectorised count, not a branch per voxel.
            let n: usize = m
                .data()
                .chunks(255)
                .map(|c| c.iter().fold(0u8, |a, &x| a + (x != 0) as u8) as usize)
                .sum();
            objects.push((None, Some(n), Ok(r)));
        } else {
            let labels = v.into_labels().context(
                "fractal needs an integer volume (binary mask or labels), or a mesh file",
            )?;
            let max = labels.data().iter().copied().max().unwrap_or(0);
            if max == 0 {
                bail!("{}: empty volume (every voxel is 0)", a.input.display());
            }
            if max == 1 || a.binary {
                kind = "binary";
                // A single object that cannot be counted is an error, not a row.
                let r = if a.normalise.is_some() {
                    let mask: Vec<u32> = labels.data().iter().map(|&l| (l != 0) as u32).collect();
                    let mut all = box_count_labels(&mask, shape, sp, &opts, a.normalise, None)?;
                    all.remove(0).result.map_err(anyhow::Error::msg)?
                } else {
                    let m8: Vec<u8> = labels.data().iter().map(|&l| (l != 0) as u8).collect();
                    box_count(&m8, shape, &opts)?
                };
                let n = labels.data().iter().filter(|&&m| m != 0).count();
                objects.push((None, Some(n), Ok(r)));
            } else {
                kind = "labels";
                let n_labels = grainbreak_morph::label_boxes(labels.data(), shape).len();
                let pb = progress(n_labels as u64, "fractal", a.json);
                let tick = || pb.inc(1);
                let all =
                    box_count_labels(labels.data(), shape, sp, &opts, a.normalise, Some(&tick))?;
                pb.finish_and_clear();
                for o in all {
                    objects.push((Some(o.label), Some(o.n_voxels), o.result));
                }
            }
        }
    }
    let compute_s = t_start.elapsed().as_secs_f64();
    // Nothing counted at all is an error (each label's reason is the same option problem).
    if !objects.is_empty() && objects.iter().all(|(_, _, r)| r.is_err()) {
        let (l, _, r) = &objects[0];
        bail!(
            "{}: no object could be box-counted ({} of them); the first{}: {}",
            a.input.display(),
            objects.len(),
            l.map_or(String::new(), |l| format!(" (label {l})")),
            r.as_ref().err().map_or("", |e| e.as_str())
        );
    }
    // One object without a dimension is an error, not a NaN printed as a result.
    if let [(_, _, Ok(r))] = objects.as_slice() {
        if !r.fd.is_finite() {
            bail!(
                "{}: fewer than two box sizes to fit ({} of {} are larger than the object's \
                 extent of {} voxels); give sizes up to {}",
                a.input.display(),
                r.n_beyond_object,
                r.sizes_vox.len(),
                r.object_extent_vox,
                r.object_extent_vox
            );
        }
    }
    if a.json {
        let objs: Vec<serde_json::Value> =
            objects.iter().map(|(l, n, r)| to_json(*l, *n, r)).collect();
        let j = serde_json::json!({
            "input": a.input, "input_kind": kind, "mode": a.mode, "sizes": a.sizes, "max_size": a.max_size,
            "offsets": a.offsets, "fit_range": a.fit_range, "normalise_vox": a.normalise, "anchor": a.anchor,
            "compute_seconds": compute_s, "objects": objs,
        });
        println!("{}", serde_json::to_string(&j)?);
        return Ok(());
    }
    println!(
        "box counting: mode {}, sizes {}, max {}, offsets {}, anchor {} (sizes in voxels)",
        a.mode.name(),
        a.sizes,
        a.max_size,
        a.offsets,
        a.anchor.name()
    );
    for (l, n, r) in &objects {
        let name = match (l, n) {
            (Some(l), Some(n)) => format!("label {l} ({n} voxels)"),
            (None, Some(n)) => format!("object ({n} voxels)"),
            _ => "mesh".to_string(),
        };
        print_one(&name, r);
    }
    Ok(())
}
