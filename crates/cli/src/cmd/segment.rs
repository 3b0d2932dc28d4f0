//! `grainbreak segment`: classical 3D grain segmentation of a CT volume (no model weights).

use super::common::{self, InputArgs, ValueName};
use anyhow::{bail, Context, Result};
use grainbreak_segment::grey::Grey;
use grainbreak_segment::pipeline::{
    segment_solid, solid, solid_from_model, Denoise, MarkerRule, SaddleMerge, SegmentParams,
    SegmentSummary, StepTime, Threshold,
};
use grainbreak_segment::pixel_classifier::FgModel;
use grainbreak_segment::smooth::Sigma;
use grainbreak_segment::Connectivity;
use grainbreak_volume::{units, AnyVolume, Volume};
use std::path::PathBuf;
use std::time::Instant;

/// `--method`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    Watershed,
    Components,
    Sam,
}

/// `--denoise`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DenoiseFilter {
    Median,
    Gaussian,
    Bilateral,
    None,
}

#[path = "segment_sam.rs"]
mod sam_cli;

#[path = "segment_chunked.rs"]
pub mod chunked_cli;

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Input grey volume (TIFF stack, slice directory, NRRD, NIfTI, raw with --shape/--dtype).
    pub volume: PathBuf,
    /// Output label volume (u32, 0 = pore; .tif or .nrrd), written with the input's voxel size.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub sam: sam_cli::SamArgs,
    /// Segmentation method: `watershed` (EDT + markers + watershed), `components` (connected
    /// components of the solid, the no-splitting baseline) or `sam` (the paper's Segment
    /// Anything slices stitched along z; needs --checkpoint and a build with `--features sam`).
    #[arg(long, value_enum, default_value_t = Method::Watershed)]
    pub method: Method,
    /// Percentile window LOW:HIGH mapped to 0..1 before denoising (e.g. 0.5:99.5); off by default.
    #[arg(long, value_name = "LOW:HIGH")]
    pub normalize: Option<String>,
    /// Denoising filter.
    #[arg(long, value_enum, default_value_t = DenoiseFilter::Median)]
    pub denoise: DenoiseFilter,
    /// Median window edge in voxels (odd).
    #[arg(long, default_value_t = 3)]
    pub median_size: usize,
    /// Gaussian / bilateral spatial sigma: voxels (1.0) or a length with unit (20um).
    #[arg(long, default_value = "1.0")]
    pub sigma: String,
    /// Bilateral range sigma in grey units of the filtered data (0..1 after --normalize).
    #[arg(long)]
    pub range_sigma: Option<f64>,
    /// Threshold: `surface` (the grey value at the grains' surface, from the phases' interior
    /// levels, the blur and the grain size the histogram shows; printed and in the JSON
    /// report), `otsu`, `multiotsu`, or a number (grey units after --normalize, if given).
    #[arg(long, default_value = "surface")]
    pub threshold: String,
    /// Place the threshold at this fraction of the way from the pore's grey level to the
    /// solid's: with `surface`, the medians of the two phases' interiors, instead of the level
    /// computed from the blur; with `otsu`, the means of Otsu's classes (0.5 is Otsu again).
    /// Lower counts more of the blurred grain rim as solid, e.g. to match hand-traced outlines:
    /// see crates/segment/README.md, "Real sand".
    #[arg(long, value_name = "F")]
    pub iso_level: Option<f64>,
    /// Foreground model from `grainbreak fg-train`: a voxel classifier trained on annotated
    /// slices replaces normalisation, denoising and thresholding (the recipe for matching
    /// hand annotations, crates/segment/README.md).
    #[arg(long, value_name = "MODEL", conflicts_with_all = ["iso_level", "normalize", "dark_solid"])]
    pub fg_model: Option<PathBuf>,
    /// Multi-Otsu: number of classes.
    #[arg(long, default_value_t = 3)]
    pub classes: usize,
    /// Multi-Otsu: first class counted as solid (0 = darkest).
    #[arg(long)]
    pub solid_class: Option<usize>,
    /// Solid is darker than pore.
    #[arg(long)]
    pub dark_solid: bool,
    /// Do not fill enclosed pores inside grains.
    #[arg(long)]
    pub no_fill_holes: bool,
    /// Remove solid specks smaller than this many voxels before the distance map.
    #[arg(long, default_value_t = 0)]
    pub min_object: u64,
    /// Binary opening radius (voxels of the finest axis).
    #[arg(long)]
    pub opening: Option<f64>,
    /// Gaussian smoothing of the distance map before the marker search (voxels; SNOW uses 0.4).
    #[arg(long)]
    pub edt_sigma: Option<f64>,
    /// Marker rule: `peak-local-max` (scikit-image's; the default, at --min-distance 2, then
    /// the saddle merge) or `h-maxima` (spam's; `hmaxima` and `peaks` are read too).
    #[arg(long, value_enum, default_value_t = MarkerRule::PeakLocalMax)]
    pub markers: MarkerRule,
    /// h-maxima height in voxels of the finest axis.
    #[arg(long, default_value_t = 1.0)]
    pub h: f64,
    /// peak_local_max minimum distance between peaks, voxels. The default over-seeds on
    /// purpose: the saddle merge joins the pieces of one grain (crates/segment/README.md).
    #[arg(long, default_value_t = grainbreak_segment::pipeline::DEFAULT_MIN_DISTANCE)]
    pub min_distance: usize,
    /// peak_local_max: ignore peaks closer than min_distance to the volume faces.
    #[arg(long)]
    pub exclude_border: bool,
    /// Watershed connectivity: 6, 18 or 26.
    #[arg(long, default_value_t = 26)]
    pub connectivity: u32,
    /// Compact watershed weight (0 = classic).
    #[arg(long, default_value_t = 0.0)]
    pub compactness: f64,
    /// Drop grains touching the volume faces.
    #[arg(long)]
    pub remove_border: bool,
    /// Drop grains smaller than this many voxels.
    #[arg(long, default_value_t = 0)]
    pub min_grain: u64,
    /// Also merge a grain into its largest-contact neighbour when spam's over-segmentation
    /// coefficient (largest contact area x equivalent radius / volume) exceeds this (spam's
    /// chain: `--markers h-maxima --no-merge --merge-over 0.7`, grainbreak's default until
    /// 2026-12-25). Off by default.
    #[arg(long)]
    pub merge_over: Option<f64>,
    /// No default merge: the bare watershed of the markers (with `--markers peak-local-max
    /// --min-distance 10 --connectivity 6`, scikit-image's pipeline). A --merge-saddle or
    /// --merge-over given as well still applies.
    #[arg(long)]
    pub no_merge: bool,
    /// Merge neighbouring pieces whose boundary on the distance map is no neck: the saddle
    /// reaches RATIO (in (0, 1]) of the smaller piece's maximum distance. `auto` (the default)
    /// chooses RATIO from the volume's saddle ratios: 0.75 where contacts are necks, 0.98
    /// where grains meet along flat facets (crates/segment/README.md); `off` = none.
    #[arg(long, value_name = "auto|off|RATIO")]
    pub merge_saddle: Option<String>,
    /// Re-split grains whose spam under-segmentation coefficient (convex / actual volume) exceeds this (e.g. 1.15).
    #[arg(long)]
    pub resplit_under: Option<f64>,
    /// h-maxima height used when re-splitting.
    #[arg(long, default_value_t = 0.5)]
    pub resplit_h: f64,
    /// Segment chunk by chunk with halos (automatic for a Zarr volume that needs more than
    /// --memory-limit in memory; the labels go to a Zarr folder). A run that is interrupted
    /// (killed, out of time) resumes from its finished chunks when the same command is run
    /// again. See docs/cluster.md.
    #[arg(long)]
    pub chunked: bool,
    /// Halo around each chunk, voxels (implies --chunked; default: 4 x the largest inscribed
    /// radius, which the run measures and widens to).
    #[arg(long, value_name = "VOXELS")]
    pub halo: Option<usize>,
    /// Core box of each chunk, ZxYxX voxels (implies --chunked; default: the largest that keeps
    /// a chunk with its halo within --memory-limit).
    #[arg(long, value_name = "ZxYxX")]
    pub chunk: Option<String>,
    /// Also write the JSON summary to this file.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The library's parameters for these arguments (`spacing` resolves sigmas given in metres).
pub fn params(a: &Args, spacing: [f64; 3]) -> Result<SegmentParams> {
    let normalize = match &a.normalize {
        None => None,
        Some(s) => {
            let (lo, hi) = s.split_once(':').with_context(|| {
                format!("--normalize `{s}`: give LOW:HIGH percentiles, e.g. 0.5:99.5")
            })?;
            Some((
                lo.trim().parse::<f64>().context("--normalize low")?,
                hi.trim().parse::<f64>().context("--normalize high")?,
            ))
        }
    };
    let sigma_vox = |s: &str| -> Result<Sigma> {
        if let Ok(v) = s.trim().parse::<f64>() {
            Ok(Sigma::Voxels([v, v, v]))
        } else {
            Ok(Sigma::Metres(units::parse_length_m(s)?))
        }
    };
    let denoise = match a.denoise {
        DenoiseFilter::None => Denoise::None,
        DenoiseFilter::Median => Denoise::Median(a.median_size),
        DenoiseFilter::Gaussian => Denoise::Gaussian(sigma_vox(&a.sigma)?),
        DenoiseFilter::Bilateral => {
            let ss = match sigma_vox(&a.sigma)? {
                Sigma::Voxels(v) => v[2],
                Sigma::Metres(m) => m / spacing.iter().cloned().fold(f64::INFINITY, f64::min),
            };
            let Some(r) = a.range_sigma else {
                bail!("--denoise bilateral needs --range-sigma (grey units, e.g. 0.1 after --normalize)")
            };
            Denoise::Bilateral {
                sigma_spatial: ss,
                sigma_range: r,
            }
        }
    };
    let threshold = match a.threshold.as_str() {
        "surface" => Threshold::Surface(a.iso_level),
        "otsu" => match a.iso_level {
            None => Threshold::Otsu,
            Some(f) => Threshold::OtsuLevel(f),
        },
        _ if a.iso_level.is_some() => {
            bail!("--iso-level works with --threshold surface or otsu only")
        }
        "multiotsu" => Threshold::MultiOtsu {
            classes: a.classes,
            solid_from: a.solid_class.unwrap_or(a.classes.saturating_sub(1)),
        },
        t => Threshold::Manual(t.parse::<f64>().with_context(|| {
            format!("--threshold `{t}`: use surface, otsu, multiotsu or a number")
        })?),
    };
    let markers = a.markers.with(a.h, a.min_distance, a.exclude_border);
    Ok(SegmentParams {
        normalize,
        denoise,
        threshold,
        dark_solid: a.dark_solid,
        fill_holes: !a.no_fill_holes,
        min_object_voxels: a.min_object,
        opening_radius: a.opening,
        edt_sigma: a.edt_sigma,
        markers,
        connectivity: Connectivity::from_number(a.connectivity)?,
        compactness: a.compactness,
        remove_border: a.remove_border,
        min_grain_voxels: a.min_grain,
        merge_over: a.merge_over,
        merge_saddle: match a.merge_saddle.as_deref() {
            None if a.no_merge => None,
            None => Some(SaddleMerge::Auto),
            Some(r) => SaddleMerge::parse(r).map_err(|e| anyhow::anyhow!("--merge-saddle {e}"))?,
        },
        resplit_under: a.resplit_under,
        resplit_h: a.resplit_h,
    })
}

/// The grey-level half of the pipeline (normalise, denoise, threshold, binary clean-up); the
/// caller frees the grey volume afterwards, before the distance map and the flood.
fn solid_typed<T: Grey + grainbreak_volume::Voxel>(
    v: &Volume<T>,
    p: &SegmentParams,
    model: Option<&FgModel>,
    cb: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<bool>, SegmentSummary)> {
    Ok(match model {
        Some(m) => solid_from_model(v.data(), v.shape(), v.spacing_m(), m, p, cb)?,
        None => solid(v.data(), v.shape(), v.spacing_m(), p, cb)?,
    })
}

/// The segmentation `run` performs, on a volume in memory: the solid (threshold or `--fg-model`),
/// then components or markers and watershed. `params` is `params(a, spacing)`; `cb` is told each
/// step's name. Consumes the grey volume so that it is freed before the memory-heavy steps.
/// The Python package calls this with the same `Args`, so both give the same labels.
pub fn segment_volume(
    vol: AnyVolume,
    a: &Args,
    p: &SegmentParams,
    cb: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<u32>, SegmentSummary)> {
    if a.method == Method::Sam {
        bail!("--method sam runs through the command line (`grainbreak segment --method sam`)");
    }
    let shape = vol.shape();
    let spacing = vol.spacing_m();
    let model = match &a.fg_model {
        Some(path) => Some(FgModel::load(path).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let (mask, summary) = match &vol {
        AnyVolume::U8(v) => solid_typed(v, p, model.as_ref(), cb)?,
        AnyVolume::U16(v) => solid_typed(v, p, model.as_ref(), cb)?,
        AnyVolume::U32(v) => solid_typed(v, p, model.as_ref(), cb)?,
        AnyVolume::F32(v) => solid_typed(v, p, model.as_ref(), cb)?,
    };
    // The grey volume is not needed any more: free it before the memory-heavy steps.
    drop(vol);
    if a.method == Method::Components {
        // The no-splitting baseline: one label per connected component of the solid.
        let mut s = summary;
        cb("components");
        let t = Instant::now();
        let (cc, n) = grainbreak_segment::label::label(&mask, shape, p.connectivity)?;
        s.n_grains = n;
        s.n_markers = n;
        s.timings.push(StepTime {
            step: "components".into(),
            seconds: t.elapsed().as_secs_f64(),
        });
        Ok((cc, s))
    } else {
        Ok(segment_solid(mask, shape, spacing, p, summary, cb)?)
    }
}

/// What the segmentation decided and found (grain count, thresholds, markers, removals,
/// warnings, step timings), as `--json` and the Python package report it.
pub fn summary_json(summary: &SegmentSummary, p: &SegmentParams) -> serde_json::Value {
    serde_json::json!({
        "n_grains": summary.n_grains,
        "solid_fraction": summary.solid_fraction,
        "threshold": summary.thresholds.first(),
        "thresholds": summary.thresholds,
        "class_means": summary.class_means,
        "surface": summary.surface,
        "window": summary.window,
        "n_markers": summary.n_markers,
        "holes_filled": summary.holes_filled,
        "small_objects_removed": summary.small_objects_removed,
        "border_grains_removed": summary.border_grains_removed,
        "small_grains_removed": summary.small_grains_removed,
        "merge_over": p.merge_over,
        "merge_saddle": match p.merge_saddle {
            None => serde_json::Value::Null,
            Some(SaddleMerge::Auto) => "auto".into(),
            Some(SaddleMerge::Ratio(r)) => r.into(),
        },
        "saddle": summary.saddle,
        "merged": summary.merged,
        "resplit": summary.resplit,
        "warnings": summary.warnings,
        "timings_s": summary.timings.iter().map(|t| serde_json::json!({"step": t.step, "seconds": t.seconds})).collect::<Vec<_>>(),
    })
}

pub fn run(a: Args) -> Result<()> {
    let mut outputs: Vec<&std::path::Path> = vec![&a.out];
    outputs.extend(a.summary.as_deref());
    crate::cmd::common::refuse_overwrite(&[&a.volume], &outputs)?;
    if a.summary
        .as_deref()
        .is_some_and(|s| crate::cmd::common::same_path(s, &a.out))
    {
        bail!("--summary and --out are the same file");
    }
    if a.method == Method::Sam {
        if a.fg_model.is_some() {
            bail!("--fg-model replaces the threshold of --method watershed or components; SAM does not use it");
        }
        return sam_cli::run(&a);
    }
    let t0 = Instant::now();
    if let Some(()) = run_chunked(&a, t0)? {
        return Ok(());
    }
    let (vol, _) = common::load(&a.volume, &a.input)?;
    let t_read = t0.elapsed().as_secs_f64();
    let shape = vol.shape();
    let spacing = vol.spacing_m();
    let origin = vol.origin_m();
    let p = params(&a, spacing)?;
    let pb = common::progress(12, "segment", a.json);
    let cb = |step: &str| {
        pb.set_message(step.to_string());
        pb.inc(1);
    };
    let (labels, mut summary) = segment_volume(vol, &a, &p, &cb)?;
    pb.finish_and_clear();
    let tw = Instant::now();
    let out = Volume::new(shape, spacing, labels)?.with_origin(origin);
    grainbreak_volume::write_labels(&a.out, &out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    summary.timings.insert(
        0,
        StepTime {
            step: "read".into(),
            seconds: t_read,
        },
    );
    summary.timings.push(StepTime {
        step: "write".into(),
        seconds: tw.elapsed().as_secs_f64(),
    });
    report(&a, &p, shape, spacing, &summary, t0, None)
}

/// The summary (JSON file, stdout) of a finished segmentation.
fn report(
    a: &Args,
    p: &SegmentParams,
    shape: [usize; 3],
    spacing: [f64; 3],
    summary: &SegmentSummary,
    t0: Instant,
    chunked: Option<&grainbreak_segment::chunked::ChunkedSummary>,
) -> Result<()> {
    let total = t0.elapsed().as_secs_f64();
    let mut json = serde_json::json!({
        "input": a.volume.display().to_string(),
        "output": a.out.display().to_string(),
        "method": a.method,
        "fg_model": a.fg_model.as_ref().map(|p| p.display().to_string()),
        "shape": shape,
        "voxel_size_um": spacing.map(|s| s * 1e6),
        "total_s": total,
        "threads": rayon::current_num_threads(),
    });
    if let (Some(c), Some(j)) = (chunked, json.as_object_mut()) {
        j.insert(
            "chunked".into(),
            serde_json::json!({
                "core": c.plan.core,
                "halo": c.plan.halo,
                "grid": c.plan.grid,
                "chunk_bytes": c.plan.chunk_bytes,
                "memory_limit_bytes": grainbreak_volume::budget::memory_limit(),
                "max_inscribed_radius_vox": c.max_inscribed_radius,
                "halo_restarts": c.halo_restarts,
                "resumed_chunks": c.resumed_chunks,
            }),
        );
    }
    if let (Some(j), serde_json::Value::Object(f)) =
        (json.as_object_mut(), summary_json(summary, p))
    {
        j.extend(f);
    }
    if let Some(path) = &a.summary {
        let text = serde_json::to_string_pretty(&json)?;
        grainbreak_volume::atomic::write_atomic_bytes(path, text.as_bytes())?;
    }
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    if a.json {
        println!("{json}");
    } else {
        println!(
            "{} grains in {} ({}x{}x{} voxels, {})",
            summary.n_grains,
            a.out.display(),
            shape[0],
            shape[1],
            shape[2],
            common::spacing_um(spacing)
        );
        println!(
            "solid fraction {:.2} %, threshold(s) {:?} (input grey units), {} markers",
            summary.solid_fraction * 100.0,
            summary.thresholds,
            summary.n_markers
        );
        if let Some(sl) = &summary.surface {
            println!(
                "threshold {:.2} = pore level {:.2} + {:.3} x (solid level {:.2} - pore level){}; \
                 rim band {:.4} of the solid{}; Otsu {:.2}",
                sl.threshold,
                sl.pore_level,
                sl.level,
                sl.solid_level,
                if sl.level_given {
                    " (--iso-level)"
                } else {
                    " (level from the blur and the grain size)"
                },
                sl.band_fraction,
                if sl.levels_from_class_means {
                    ", phase levels from Otsu's class means (no interior voxels)"
                } else {
                    ""
                },
                sl.otsu
            );
        }
        if let Some(c) = &summary.saddle {
            println!(
                "saddle merge at ratio {:.3}{}: {} of {} touching pairs merged ({} below {}, {} in the band to {}, {} of them >= {} voxel below the maximum{})",
                c.ratio,
                if c.given {
                    " (--merge-saddle)"
                } else {
                    " (from the saddle ratios)"
                },
                c.merged,
                c.pairs,
                c.contact_pairs,
                grainbreak_segment::saddle::SADDLE_BAND_LO,
                c.band_pairs,
                grainbreak_segment::saddle::SADDLE_BAND_HI,
                c.band_pairs_resolved,
                grainbreak_segment::saddle::SADDLE_MIN_DYNAMIC,
                match c.band_density {
                    Some(q) => format!(", band density {q:.2} of the contacts'"),
                    None => ", too few pairs to read the packing".into(),
                }
            );
        }
        for t in &summary.timings {
            println!("  {:<26} {:>8.3} s", t.step, t.seconds);
        }
        println!(
            "  {:<26} {:>8.3} s ({} threads)",
            "total",
            total,
            rayon::current_num_threads()
        );
    }
    Ok(())
}

/// Chunk-by-chunk segmentation when asked for (--chunked, --halo, --chunk) or when a Zarr
/// input needs more memory than the limit; `None` when the volume is segmented in memory.
fn run_chunked(a: &Args, t0: Instant) -> Result<Option<()>> {
    use grainbreak_volume::io::zarr::is_zarr;
    use grainbreak_volume::io::zarr_box::ZarrBoxReader;
    let asked = a.chunked || a.halo.is_some() || a.chunk.is_some();
    let zarr = is_zarr(&a.volume);
    let over = if zarr {
        let r = ZarrBoxReader::open(&a.volume)?;
        let voxels = r.shape.iter().map(|&d| d as u128).product::<u128>();
        let need = chunked_cli::in_memory_bytes(voxels, r.dtype.size());
        let over = need > u128::from(grainbreak_volume::budget::memory_limit());
        if over && !asked {
            eprintln!(
                "note: {} needs about {} in memory, more than the limit of {}; segmenting chunk by chunk",
                a.volume.display(),
                grainbreak_volume::budget::format_bytes(need.min(u64::MAX as u128) as u64),
                grainbreak_volume::budget::format_bytes(grainbreak_volume::budget::memory_limit())
            );
        }
        over
    } else {
        false
    };
    if !(asked || over) {
        return Ok(None);
    }
    if a.method != Method::Watershed {
        bail!(
            "chunk-by-chunk segmentation runs the watershed method only (--method {})",
            a.method.name()
        );
    }
    if a.fg_model.is_some() {
        bail!("--fg-model is not available chunk by chunk");
    }
    let c = chunked_cli::Chunking {
        halo: a.halo,
        core: a
            .chunk
            .as_deref()
            .map(chunked_cli::parse_core)
            .transpose()?,
    };
    if zarr {
        if !is_zarr_out(&a.out) {
            bail!(
                "a Zarr volume segmented chunk by chunk is written as Zarr: give --out LABELS.zarr (not {})",
                a.out.display()
            );
        }
        // The parameters need the voxel size; the reader gives it before any voxel is read.
        let r = ZarrBoxReader::open(&a.volume)?;
        let sp = match &a.input.voxel_size {
            Some(s) => units::parse_voxel_size(s)?,
            None => r.spacing_m.unwrap_or([1.0; 3]),
        };
        let p = params(a, sp)?;
        let (s, shape, spacing) = chunked_cli::run_zarr(
            &a.volume,
            &a.out,
            a.input.voxel_size.as_deref(),
            &p,
            &c,
            a.json,
        )?;
        report(a, &p, shape, spacing, &s.summary, t0, Some(&s))?;
    } else {
        let (vol, _) = common::load(&a.volume, &a.input)?;
        let (shape, spacing) = (vol.shape(), vol.spacing_m());
        let p = params(a, spacing)?;
        let (s, labels) = chunked_cli::run_in_memory(&vol, &p, &c, a.json)?;
        drop(vol);
        grainbreak_volume::write_labels(&a.out, &labels)
            .with_context(|| format!("writing {}", a.out.display()))?;
        report(a, &p, shape, spacing, &s.summary, t0, Some(&s))?;
    }
    Ok(Some(()))
}

fn is_zarr_out(p: &std::path::Path) -> bool {
    p.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("zarr"))
}
