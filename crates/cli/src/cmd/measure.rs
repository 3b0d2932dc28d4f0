//! `grainbreak measure`: size, shape indexes and fractal dimension of every grain.

use super::common::{load, progress, InputArgs, ValueName};
use anyhow::{bail, Context, Result};
use grainbreak_morph::{
    label_grey_stats, measure_labels_meshes, measure_mesh, read_closed_mesh, write_mesh, AxesMode,
    BoxCountOptions, MeasureOptions, MeshFormat, ParticleMeasures,
};
use grainbreak_volume::units;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Label volume (0 = pore) or one closed mesh file (.stl, .ply, .obj).
    pub labels: PathBuf,
    /// Output table, one row per grain (CSV, lengths in m).
    #[arg(long)]
    pub out: PathBuf,
    /// Grey volume of the same shape: adds mean_grey and std_grey columns.
    #[arg(long)]
    pub grey: Option<PathBuf>,
    /// Write each grain's mesh to this directory (grain_<label>.<mesh-format>).
    #[arg(long)]
    pub meshes: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = MeshFormat::Stl)]
    pub mesh_format: MeshFormat,
    /// Gaussian pre-smoothing of each grain before marching cubes, voxels (0 = none).
    #[arg(long, default_value_t = 0.75)]
    pub smooth: f64,
    /// Taubin lambda|mu smoothing iterations on each mesh (0 = none).
    #[arg(long, default_value_t = 0)]
    pub taubin: usize,
    /// a, b, c as extents along the principal axes or as equivalent-ellipsoid axes.
    #[arg(long, value_enum, default_value_t = AxesMode::Extents)]
    pub axes: AxesMode,
    /// Box counting on each grain re-voxelised to N voxels across (size-normalised F_D).
    #[arg(long, value_name = "N")]
    pub normalise: Option<usize>,
    /// Skip box counting (fd, fd_r2 empty).
    #[arg(long)]
    pub no_fd: bool,
    /// Skip the convex hull (convexity empty).
    #[arg(long)]
    pub no_convexity: bool,
    /// Length unit of a mesh input (STL has none), e.g. 1mm or 1um.
    #[arg(long, default_value = "1m")]
    pub mesh_unit: String,
    #[command(flatten)]
    pub input: InputArgs,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Zarr labels: measure grain by grain from the store (memory: one slab of slices, then
    /// one grain's box per thread) instead of loading the volume. Used by itself when the
    /// volume is larger than --memory-limit. The table is the same as the in-memory one.
    #[arg(long)]
    pub stream: bool,
}

/// The columns of the measurement table, in file order (then [`EXTRA`]).
pub const COLUMNS: [&str; 16] = [
    "label",
    "n_voxels",
    "volume_m3",
    "mesh_volume_m3",
    "area_m2",
    "d_eq_m",
    "a_m",
    "b_m",
    "c_m",
    "ei",
    "fi",
    "si",
    "convexity",
    "fd",
    "fd_r2",
    "touches_border",
];
/// Further columns of the measurement table, after [`COLUMNS`].
pub const EXTRA: [&str; 13] = [
    "extent_a_m",
    "extent_b_m",
    "extent_c_m",
    "ellipsoid_a_m",
    "ellipsoid_b_m",
    "ellipsoid_c_m",
    "centroid_x_m",
    "centroid_y_m",
    "centroid_z_m",
    "euler",
    "smoothed",
    "mean_grey",
    "std_grey",
];

/// The library's measurement options for these arguments.
pub fn options(a: &Args) -> MeasureOptions {
    MeasureOptions {
        smooth_sigma_vox: a.smooth,
        taubin_iterations: a.taubin,
        axes: a.axes,
        boxcount: (!a.no_fd).then(BoxCountOptions::default),
        normalise_vox: a.normalise,
        convexity: !a.no_convexity,
    }
}

/// Every grain of a label volume measured as `run` measures it (meshes kept when asked), with a
/// progress bar unless `quiet`. `name` names the volume in messages. Refuses a volume with no
/// grains. The Python package calls this with the same `Args`.
pub fn measure_labels(
    labels: &grainbreak_volume::Volume<u32>,
    a: &Args,
    keep_meshes: bool,
    quiet: bool,
    name: &str,
) -> Result<Vec<(ParticleMeasures, Option<grainbreak_morph::TriMesh>)>> {
    let shape = labels.shape();
    let n_labels = grainbreak_morph::label_boxes(labels.data(), shape).len();
    if n_labels == 0 {
        bail!("{name}: no grains (every voxel is 0)");
    }
    if let Some(w) = grey_as_labels_warning(labels.data(), n_labels) {
        eprintln!("warning: {name}: {w}");
    }
    let pb = progress(n_labels as u64, "measure", quiet);
    let tick = || pb.inc(1);
    let out = measure_labels_meshes(
        labels.data(),
        shape,
        labels.spacing_m(),
        &options(a),
        keep_meshes,
        Some(&tick),
    )?;
    pb.finish_and_clear();
    Ok(out)
}

/// The Zarr label store to stream from: with --stream, or when the volume declares more
/// voxel data than the memory limit.
fn stream_source(a: &Args) -> Result<Option<grainbreak_volume::io::zarr::ZarrLabels>> {
    use grainbreak_volume::io::zarr::{is_zarr, ZarrLabels};
    if !is_zarr(&a.labels) {
        if a.stream {
            bail!(
                "--stream reads Zarr label volumes; {} is not one",
                a.labels.display()
            );
        }
        return Ok(None);
    }
    let z = ZarrLabels::open(&a.labels)?;
    let bytes = z.shape.iter().map(|&d| d as u128).product::<u128>() * 4;
    let over = bytes > u128::from(grainbreak_volume::budget::memory_limit());
    if over && !a.stream {
        eprintln!(
            "note: {} is larger than the memory limit; measuring grain by grain (--stream)",
            a.labels.display()
        );
    }
    Ok((a.stream || over).then_some(z))
}

type Streamed = (Vec<ParticleMeasures>, [f64; 3]);

/// Every grain of a Zarr label store measured from its own box (see
/// `grainbreak_morph::measure_label_crop`): one pass over slabs for the boxes, then the boxes.
fn measure_streamed(
    a: &Args,
    z: &grainbreak_volume::io::zarr::ZarrLabels,
    opts: &grainbreak_morph::MeasureOptions,
) -> Result<Streamed> {
    use rayon::prelude::*;
    let shape = z.shape;
    let sp = match &a.input.voxel_size {
        Some(s) => units::parse_voxel_size(s)?,
        None => z.spacing_m.unwrap_or_else(|| {
            eprintln!(
                "warning: {} carries no voxel size; using 1 m per voxel. Pass --voxel-size (e.g. 20um) for physical results.",
                a.labels.display()
            );
            [1.0; 3]
        }),
    };
    let h = z.slab_height();
    // Reads go in pieces of 1/16 of the limit: a read holds its decoded bytes and their copy.
    let piece = (grainbreak_volume::budget::memory_limit() / 16) as usize;
    let mut boxes: std::collections::BTreeMap<u32, grainbreak_morph::LabelBox> = Default::default();
    let mut z0 = 0;
    while z0 < shape[0] {
        let z1 = (z0 + h).min(shape[0]) - 1;
        let slab = z.read_box_in_pieces([z0, 0, 0], [z1, shape[1] - 1, shape[2] - 1], piece)?;
        for b in grainbreak_morph::label_boxes(&slab, [z1 - z0 + 1, shape[1], shape[2]]) {
            let e = boxes.entry(b.label).or_insert(grainbreak_morph::LabelBox {
                label: b.label,
                lo: [b.lo[0] + z0, b.lo[1], b.lo[2]],
                hi: [b.hi[0] + z0, b.hi[1], b.hi[2]],
                n_voxels: 0,
            });
            for k in 0..3 {
                let off = if k == 0 { z0 } else { 0 };
                e.lo[k] = e.lo[k].min(b.lo[k] + off);
                e.hi[k] = e.hi[k].max(b.hi[k] + off);
            }
            e.n_voxels += b.n_voxels;
        }
        z0 = z1 + 1;
    }
    if boxes.is_empty() {
        bail!("{}: no grains (every voxel is 0)", a.labels.display());
    }
    let boxes: Vec<grainbreak_morph::LabelBox> = boxes.into_values().collect();
    let pb = progress(boxes.len() as u64, "measure", a.json);
    if let Some(dir) = &a.meshes {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // Each mesh is written (with --meshes) and dropped as soon as it is made: holding the
    // meshes of every grain of a large volume would take more memory than its labels.
    let measure_one = |b: &grainbreak_morph::LabelBox, crop: &[u32]| -> Result<ParticleMeasures> {
        let (m, mesh) = grainbreak_morph::measure_label_crop(crop, b, shape, sp, opts)
            .with_context(|| format!("label {}", b.label))?;
        if let Some(dir) = &a.meshes {
            write_mesh(
                dir.join(format!("grain_{}.{}", m.label, a.mesh_format.name())),
                &mesh,
            )?;
        }
        pb.inc(1);
        Ok(m)
    };
    // Grains are measured band by band: the grains whose boxes start in the same slab are cut
    // from one read of the slices they span. Reading each grain's box from the store instead
    // decompresses every stored chunk it touches once per grain (several chunks of 8 MB for
    // a grain of 25 voxels): 18 min for 176,728 grains on bench/scale. Where a band's slices
    // would take more than half the memory limit, its grains are read one box at a time.
    let plane = shape[1] * shape[2];
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by_key(|&i| (boxes[i].lo[0], boxes[i].label));
    let mut out: Vec<ParticleMeasures> = Vec::with_capacity(boxes.len());
    let mut k = 0;
    while k < order.len() {
        let z0 = boxes[order[k]].lo[0];
        let mut end = k;
        let mut z1 = z0;
        while end < order.len() && boxes[order[end]].lo[0] < z0 + h {
            z1 = z1.max(boxes[order[end]].hi[0]);
            end += 1;
        }
        let band: Vec<&grainbreak_morph::LabelBox> =
            order[k..end].iter().map(|&i| &boxes[i]).collect();
        let bytes = ((z1 - z0 + 1) * plane * 4) as u64;
        let part: Result<Vec<ParticleMeasures>> = if bytes
            <= grainbreak_volume::budget::memory_limit() / 2
        {
            let win = z.read_box_in_pieces([z0, 0, 0], [z1, shape[1] - 1, shape[2] - 1], piece)?;
            band.par_iter()
                .map(|b| {
                    let mut crop = Vec::with_capacity(
                        (b.hi[0] - b.lo[0] + 1) * (b.hi[1] - b.lo[1] + 1) * (b.hi[2] - b.lo[2] + 1),
                    );
                    for zz in b.lo[0]..=b.hi[0] {
                        for y in b.lo[1]..=b.hi[1] {
                            let i = (zz - z0) * plane + y * shape[2];
                            crop.extend_from_slice(&win[i + b.lo[2]..=i + b.hi[2]]);
                        }
                    }
                    measure_one(b, &crop)
                })
                .collect()
        } else {
            band.par_iter()
                .map(|b| measure_one(b, &z.read_box(b.lo, b.hi)?))
                .collect()
        };
        out.extend(part?);
        k = end;
    }
    out.sort_by_key(|m| m.label);
    let out: Result<Vec<ParticleMeasures>> = Ok(out);
    pb.finish_and_clear();
    Ok((out?, sp))
}

pub fn run(a: Args) -> Result<()> {
    let mut inputs: Vec<&std::path::Path> = vec![&a.labels];
    inputs.extend(a.grey.as_deref());
    let mut outputs: Vec<&std::path::Path> = vec![&a.out];
    outputs.extend(a.meshes.as_deref());
    crate::cmd::common::refuse_overwrite(&inputs, &outputs)?;
    if let Some(m) = &a.meshes {
        crate::cmd::common::refuse_inputs_inside(&inputs, m, "--meshes")?;
    }
    let opts = options(&a);
    let is_mesh = MeshFormat::from_path(&a.labels).is_some();
    let mut grey_stats: Option<Vec<(u32, usize, f64, f64)>> = None;
    // Seconds spent measuring (reading and writing excluded), reported in --json.
    let mut compute_s = f64::NAN;
    let (rows, spacing, source): (Vec<ParticleMeasures>, Option<[f64; 3]>, &str) = if is_mesh {
        if a.grey.is_some() {
            bail!("--grey needs a label volume, not a mesh");
        }
        let unit = units::parse_length_m(&a.mesh_unit)
            .with_context(|| format!("--mesh-unit `{}`", a.mesh_unit))?;
        let mesh = read_closed_mesh(&a.labels)
            .with_context(|| format!("{}: cannot measure this mesh", a.labels.display()))?
            .scaled(unit);
        // A mesh file may hold several grains: each closed body is measured as its own grain,
        // numbered 1.. in file order (measuring the pair as one grain gave meaningless axes).
        let bodies = mesh.bodies();
        if bodies.len() > 1 {
            eprintln!(
                "note: {} holds {} disjoint bodies; measuring each as a grain (labels 1..{})",
                a.labels.display(),
                bodies.len(),
                bodies.len()
            );
        }
        let mut rows = Vec::with_capacity(bodies.len());
        for (k, body) in bodies.iter().enumerate() {
            let mut m = measure_mesh(body, &opts)
                .with_context(|| format!("body {} of {}", k + 1, a.labels.display()))?;
            m.label = k as u32 + 1;
            rows.push(m);
        }
        if let Some(dir) = &a.meshes {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            for (k, body) in bodies.iter().enumerate() {
                write_mesh(
                    dir.join(format!("grain_{}.{}", k + 1, a.mesh_format.name())),
                    body,
                )?;
            }
        }
        (rows, None, "mesh")
    } else if let Some(z) = stream_source(&a)? {
        if a.grey.is_some() {
            bail!("--grey is not read in streamed measurement; leave it out or load the volume (no --stream)");
        }
        let t0 = std::time::Instant::now();
        let (out, sp) = measure_streamed(&a, &z, &opts)?;
        compute_s = t0.elapsed().as_secs_f64();
        (out, Some(sp), "zarr-streamed")
    } else {
        let (v, _) = load(&a.labels, &a.input)?;
        let origin = v.origin_m();
        let labels = v
            .into_labels()
            .context("LABELS must be an integer label volume (or a mesh file)")?;
        let (shape, sp) = (labels.shape(), labels.spacing_m());
        if let Some(g) = &a.grey {
            let (gv, _) = load(g, &a.input)?;
            if gv.shape() != shape {
                bail!(
                    "--grey shape {:?} differs from the labels' {:?}",
                    gv.shape(),
                    shape
                );
            }
            grey_stats = Some(label_grey_stats(labels.data(), gv.to_f32().data())?);
        }
        let t0 = std::time::Instant::now();
        let out = measure_labels(
            &labels,
            &a,
            a.meshes.is_some(),
            a.json,
            &a.labels.display().to_string(),
        )?;
        compute_s = t0.elapsed().as_secs_f64();
        // Vertices are relative to voxel (0, 0, 0); the volume's origin (z, y, x) moves them
        // into scanner coordinates.
        let shift = [origin[2], origin[1], origin[0]];
        if let Some(dir) = &a.meshes {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            for (m, mesh) in &out {
                let mesh = mesh.as_ref().expect("meshes kept");
                let moved = mesh.transformed(
                    &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                    [0.0; 3],
                    shift,
                );
                write_mesh(
                    dir.join(format!("grain_{}.{}", m.label, a.mesh_format.name())),
                    &moved,
                )?;
            }
        }
        let rows = out
            .into_iter()
            .map(|(mut m, _)| {
                for k in 0..3 {
                    m.centroid_m[k] += shift[k];
                }
                m
            })
            .collect();
        (rows, Some(sp), "labels")
    };
    write_table(&a.out, &rows, grey_stats.as_deref())?;

    let med = |f: &dyn Fn(&ParticleMeasures) -> f64| -> f64 {
        let mut v: Vec<f64> = rows.iter().map(f).filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return f64::NAN;
        }
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let n_border = rows.iter().filter(|m| m.touches_border).count();
    if a.json {
        let j = serde_json::json!({
            "input": a.labels,
            "input_kind": source,
            "out": a.out,
            "n_grains": rows.len(),
            "n_touching_border": n_border,
            "compute_seconds": compute_s,
            "spacing_m": spacing,
            "smooth_sigma_vox": a.smooth,
            "taubin_iterations": a.taubin,
            "axes": a.axes,
            "normalise_vox": a.normalise,
            "median": {
                "d_eq_m": med(&|m| m.d_eq_m), "ei": med(&|m| m.ei), "fi": med(&|m| m.fi),
                "si": med(&|m| m.si), "fd": med(&|m| m.fd),
            },
            "particles": rows,
        });
        println!("{}", serde_json::to_string(&j)?);
        return Ok(());
    }
    println!(
        "grains    {} ({} touching the volume border)",
        rows.len(),
        n_border
    );
    if is_mesh {
        println!("input     closed mesh (V, A and axes from the polyhedron; F_D on {} voxels across), axes {}", a.normalise.unwrap_or(64), a.axes.name());
    } else {
        println!(
            "smoothing sigma {} voxels, Taubin {} iterations, axes {}",
            a.smooth,
            a.taubin,
            a.axes.name()
        );
    }
    println!(
        "median    d_eq {:.4} mm, EI {:.3}, FI {:.3}, SI {:.3}, F_D {:.3}",
        med(&|m| m.d_eq_m) * 1e3,
        med(&|m| m.ei),
        med(&|m| m.fi),
        med(&|m| m.si),
        med(&|m| m.fd)
    );
    println!(
        "wrote     {} (lengths in m, areas m^2, volumes m^3)",
        a.out.display()
    );
    if let Some(d) = &a.meshes {
        println!("meshes    {}", d.display());
    }
    Ok(())
}

/// One cell of the measurement table, typed: `Num` is written in full precision, `Ratio`
/// to 6 decimals, a non-finite number as an empty cell.
#[derive(Clone, Copy, Debug)]
pub enum Cell {
    Int(i64),
    Num(f64),
    Ratio(f64),
    Bool(bool),
}

/// The cells of one grain's row, in the order of [`COLUMNS`] then [`EXTRA`]; `grey` is the
/// grain's (label, voxels, mean, std) of the grey volume, if one was given.
pub fn row_cells(m: &ParticleMeasures, grey: Option<(u32, usize, f64, f64)>) -> Vec<Cell> {
    use Cell::*;
    vec![
        Int(i64::from(m.label)),
        Int(m.n_voxels as i64),
        Num(m.volume_m3),
        Num(m.mesh_volume_m3),
        Num(m.area_m2),
        Num(m.d_eq_m),
        Num(m.a_m),
        Num(m.b_m),
        Num(m.c_m),
        Ratio(m.ei),
        Ratio(m.fi),
        Ratio(m.si),
        Ratio(m.convexity),
        Ratio(m.fd),
        Ratio(m.fd_r2),
        Bool(m.touches_border),
        Num(m.extent_a_m),
        Num(m.extent_b_m),
        Num(m.extent_c_m),
        Num(m.ellipsoid_a_m),
        Num(m.ellipsoid_b_m),
        Num(m.ellipsoid_c_m),
        Num(m.centroid_m[0]),
        Num(m.centroid_m[1]),
        Num(m.centroid_m[2]),
        Int(m.euler),
        Bool(m.smoothed),
        Ratio(grey.map_or(f64::NAN, |g| g.2)),
        Ratio(grey.map_or(f64::NAN, |g| g.3)),
    ]
}

fn write_table(
    path: &Path,
    rows: &[ParticleMeasures],
    grey: Option<&[(u32, usize, f64, f64)]>,
) -> Result<()> {
    let text = |c: &Cell| match *c {
        Cell::Int(i) => i.to_string(),
        Cell::Bool(b) => b.to_string(),
        Cell::Num(x) if x.is_finite() => format!("{x:e}"),
        Cell::Ratio(x) if x.is_finite() => format!("{x:.6}"),
        _ => String::new(),
    };
    grainbreak_volume::atomic::write_atomic(path, |w| {
        let mut c = csv::Writer::from_writer(w);
        let header: Vec<&str> = COLUMNS.iter().chain(EXTRA.iter()).copied().collect();
        c.write_record(&header)?;
        for m in rows {
            let g = grey.and_then(|g| g.binary_search_by_key(&m.label, |r| r.0).ok().map(|i| g[i]));
            let rec: Vec<String> = row_cells(m, g).iter().map(text).collect();
            c.write_record(&rec)?;
        }
        c.flush()?;
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))
}

fn grey_as_labels_warning(labels: &[u32], n_labels: usize) -> Option<String> {
    let zeros = labels.iter().filter(|&&l| l == 0).count();
    let frac = zeros as f64 / labels.len().max(1) as f64;
    (frac < 0.01 && n_labels > 1000).then(|| {
        format!(
            "{n_labels} labels and only {:.2} % background voxels: this looks like a grey-value \
             image, not a label volume (segment it first: grainbreak segment)",
            100.0 * frac
        )
    })
}

#[cfg(test)]
mod tests {
    use super::grey_as_labels_warning;

    #[test]
    fn grey_images_are_told_apart_from_labels() {
        let grey: Vec<u32> = (0..100_000u32).map(|i| 1 + (i * 7919) % 20_000).collect();
        assert!(grey_as_labels_warning(&grey, 20_000).is_some());
        let mut labels = vec![0u32; 100_000];
        for (i, l) in labels.iter_mut().enumerate().skip(50_000) {
            *l = 1 + (i as u32 / 40);
        }
        assert!(grey_as_labels_warning(&labels, 1250).is_none());
    }
}
