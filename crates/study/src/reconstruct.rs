//! The shared stages of a study: read or make the volume, segment it (or read grain meshes),
//! measure every grain. Their result, [`Grains`], is what selection and crushing start from.

use crate::config::StudyConfig;
use crate::error::{stage, StudyError};
use crate::progress::Progress;
use crate::results::write_json;
use crate::results::{morph_of, Morphology};
use grainbreak_morph::{measure_labels_meshes, BoxCountOptions, MeasureOptions, TriMesh};
use grainbreak_volume::{units, AnyVolume, Volume};
use std::path::Path;
use std::time::Instant;

/// The built-in phantom's parameters from `[input]`, validated.
pub(crate) fn phantom_params(
    cfg: &StudyConfig,
) -> Result<grainbreak_volume::phantom::PhantomParams, StudyError> {
    let p = grainbreak_volume::phantom::PhantomParams {
        shape: units::parse_shape(&cfg.input.phantom_shape)
            .map_err(stage("input.phantom_shape"))?,
        voxel_size_m: units::parse_length_m(&cfg.input.phantom_voxel_size)
            .map_err(stage("input.phantom_voxel_size"))?,
        n_grains: cfg.input.phantom_grains,
        seed: cfg.input.phantom_seed,
        ..Default::default()
    };
    grainbreak_volume::phantom::validate(&p).map_err(stage("input.phantom"))?;
    Ok(p)
}

/// Checks made before anything is written: the input paths exist and the phantom (when it is
/// the input) is valid, so a bad configuration leaves no output folder behind.
pub fn check_inputs(cfg: &StudyConfig) -> Result<(), StudyError> {
    if cfg.input.volume.is_none() && cfg.input.labels.is_none() && cfg.input.meshes.is_none() {
        phantom_params(cfg)?;
    }
    for (name, p) in [
        ("input.volume", &cfg.input.volume),
        ("input.labels", &cfg.input.labels),
        ("input.meshes", &cfg.input.meshes),
    ] {
        if let Some(p) = p {
            if let Err(e) = std::fs::metadata(p) {
                // The system's error kind stays with the message, so callers can tell missing
                // input from a failed computation.
                return Err(stage("input")(std::io::Error::new(
                    e.kind(),
                    format!("{name} = {} does not exist or cannot be read", p.display()),
                )));
            }
        }
    }
    Ok(())
}

#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct Grains {
    /// (label, morphology, touches_border, mesh)
    pub(crate) items: Vec<(u32, Morphology, bool, TriMesh)>,
    pub(crate) spacing_m: [f64; 3],
    /// Factor by which the selection range is scaled (the phantom's size scale; 1 otherwise).
    pub(crate) size_scale: f64,
    /// Box-counting pitch of fragments (and of mesh grains), m.
    pub(crate) pitch_m: f64,
    /// Input files that could not be used (mesh folders), one message each.
    pub(crate) issues: Vec<String>,
    /// Where `spacing_m` came from: "file", "config" (input.voxel_size), "phantom"
    /// (input.phantom_voxel_size) or, for meshes, "config" / "median-d/40" for the pitch.
    pub(crate) voxel_source: String,
    /// Slices of the grey volume and its labels for the segmentation check (None without a
    /// grey volume).
    pub(crate) slices: Option<crate::results::SegmentationSlices>,
}

pub(crate) fn measure_opts(cfg: &StudyConfig) -> MeasureOptions {
    MeasureOptions {
        smooth_sigma_vox: cfg.measure.smooth_sigma_vox,
        boxcount: Some(box_opts(cfg)),
        normalise_vox: cfg.fractal.normalise_vox,
        ..MeasureOptions::default()
    }
}

/// The fragments' box-counting grid: size-normalised when `[fractal] normalise_vox` is set,
/// else the grains' pitch `pitch_m`.
pub(crate) fn fd_grid(cfg: &StudyConfig, pitch_m: f64) -> crate::grain_crush::FdGrid {
    use crate::grain_crush::FdGrid;
    cfg.fractal
        .normalise_vox
        .map_or(FdGrid::Pitch(pitch_m), FdGrid::VoxelsAcross)
}

pub(crate) fn box_opts(cfg: &StudyConfig) -> BoxCountOptions {
    BoxCountOptions {
        mode: cfg.fractal.mode,
        ..BoxCountOptions::default()
    }
}

/// The segmentation parameters of `cfg`; a threshold that is neither `otsu` nor a number is an
/// error (never a silent Otsu).
pub(crate) fn segment_params(
    cfg: &StudyConfig,
) -> Result<grainbreak_segment::pipeline::SegmentParams, StudyError> {
    use grainbreak_segment::pipeline::{Denoise, SaddleMerge, SegmentParams, Threshold};
    let s = &cfg.segment;
    let threshold = if s.threshold == "surface" {
        Threshold::Surface(None)
    } else if s.threshold == "otsu" {
        Threshold::Otsu
    } else {
        Threshold::Manual(s.threshold.parse::<f64>().map_err(|_| {
            stage("segment")(format!(
                "segment.threshold `{}` is not `surface`, `otsu` or a number",
                s.threshold
            ))
        })?)
    };
    Ok(SegmentParams {
        denoise: if s.median >= 3 {
            Denoise::Median(s.median | 1)
        } else {
            Denoise::None
        },
        threshold,
        markers: s.markers.with(s.h, s.min_distance, false),
        merge_saddle: SaddleMerge::parse(&s.merge_saddle)
            .map_err(|e| stage("segment.merge_saddle")(e))?,
        merge_over: s.merge_over,
        min_grain_voxels: s.min_grain_voxels,
        ..SegmentParams::default()
    })
}

/// Stages 1-3: volume (or phantom), labels, measured grains with meshes.
pub(crate) fn reconstruct(
    cfg: &StudyConfig,
    out: &Path,
    progress: &Progress,
    log: &mut Vec<(String, f64)>,
) -> Result<Grains, StudyError> {
    let t = Instant::now();
    if let Some(dir) = &cfg.input.meshes {
        let unit = units::parse_length_m(&cfg.input.mesh_unit).map_err(stage("input.mesh_unit"))?;
        let scale = cfg.input.mesh_scale().map_err(stage("input"))?;
        let voxel = cfg
            .input
            .voxel_size
            .as_deref()
            .map(units::parse_length_m)
            .transpose()
            .map_err(stage("input.voxel_size"))?;
        let (grains, pitch, issues) = crate::mesh_input::load_meshes(
            dir,
            unit,
            scale,
            voxel.map(|v| v * cfg.fractal.pitch_ratio),
            &measure_opts(cfg),
        )
        .map_err(stage("input.meshes"))?;
        log.push(("input+measure".into(), t.elapsed().as_secs_f64()));
        progress.stage_done()?;
        return Ok(Grains {
            items: grains
                .into_iter()
                .map(|g| (g.label, g.morphology, false, g.mesh))
                .collect(),
            spacing_m: [pitch; 3],
            size_scale: 1.0,
            pitch_m: pitch,
            issues,
            voxel_source: if voxel.is_some() {
                "config"
            } else {
                "median-d/40"
            }
            .into(),
            slices: None,
        });
    }
    let mut size_scale = 1.0;
    let mut truth: Option<Volume<u32>> = None;
    let mut voxel_source = "file";
    let (grey, labels): (Option<AnyVolume>, Option<Volume<u32>>) =
        if let Some(p) = &cfg.input.labels {
            let l = read_scan(cfg, p, &mut voxel_source)?;
            (None, Some(l.into_labels().map_err(stage("input"))?))
        } else if let Some(p) = &cfg.input.volume {
            (Some(read_scan(cfg, p, &mut voxel_source)?), None)
        } else {
            voxel_source = "phantom";
            let p = phantom_params(cfg)?;
            let ph = grainbreak_volume::phantom::generate(&p).map_err(stage("phantom"))?;
            grainbreak_volume::phantom::write_dir(&ph, &out.join("phantom"))
                .map_err(stage("phantom"))?;
            size_scale = ph.size_scale;
            truth = Some(ph.labels.clone());
            (Some(AnyVolume::U16(ph.grey)), None)
        };
    log.push(("input".into(), t.elapsed().as_secs_f64()));
    progress.stage_done()?;
    let mut slices = None;
    let labels = match labels {
        Some(l) => l,
        None => {
            let t = Instant::now();
            let g = grey.expect("grey or labels");
            let f = g.to_f32();
            let sp = f.spacing_m();
            let pb = progress.stage(1, "segment");
            let (lab, summary) = grainbreak_segment::pipeline::segment(
                f.data(),
                f.shape(),
                sp,
                &segment_params(cfg)?,
                &|s: &str| pb.set_message(s.to_string()),
            )
            .map_err(stage("segment"))?;
            pb.finish_and_clear();
            let lv = Volume::new(f.shape(), sp, lab).map_err(stage("segment"))?;
            grainbreak_volume::write_labels(&out.join("labels.tif"), &lv)
                .map_err(stage("segment"))?;
            slices = crate::figures::sample_segmentation_slices(f.data(), lv.data(), f.shape(), sp);
            let mut j = serde_json::to_value(&summary).unwrap_or_default();
            if let Some(tr) = &truth {
                if let Ok(s) = grainbreak_segment::score::score(
                    lv.data(),
                    tr.data(),
                    lv.shape(),
                    Default::default(),
                ) {
                    j["score_vs_phantom_truth"] = serde_json::to_value(&s).unwrap_or_default();
                }
            }
            write_json(&out.join("segmentation.json"), &j)?;
            log.push(("segment".into(), t.elapsed().as_secs_f64()));
            progress.stage_done()?;
            lv
        }
    };
    let t = Instant::now();
    let n = labels.data().iter().cloned().max().unwrap_or(0) as u64;
    if n == 0 {
        return Err(stage::<String>("segment")(
            "no grains found in the volume".into(),
        ));
    }
    let pb = progress.stage(n, "measure");
    let tick = || pb.inc(1);
    let measured = measure_labels_meshes(
        labels.data(),
        labels.shape(),
        labels.spacing_m(),
        &measure_opts(cfg),
        true,
        Some(&tick),
    )
    .map_err(stage("measure"))?;
    pb.finish_and_clear();
    log.push(("measure".into(), t.elapsed().as_secs_f64()));
    progress.stage_done()?;
    let items = measured
        .into_iter()
        .filter_map(|(m, mesh)| mesh.map(|mesh| (m.label, morph_of(&m), m.touches_border, mesh)))
        .collect();
    let pitch_m = labels
        .spacing_m()
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min)
        * cfg.fractal.pitch_ratio;
    Ok(Grains {
        items,
        spacing_m: labels.spacing_m(),
        size_scale,
        pitch_m,
        issues: Vec::new(),
        voxel_source: voxel_source.into(),
        slices,
    })
}

/// Read the scan of `input.volume` / `input.labels`. A file without a voxel size is an error
/// unless `input.voxel_size` sets one: a study computes strengths in MPa from the voxel size,
/// and the 1 m placeholder of the other commands would give plausible-looking nonsense (and
/// be written into labels.tif as if it were real).
pub(crate) fn read_scan(
    cfg: &StudyConfig,
    p: &Path,
    source: &mut &'static str,
) -> Result<AnyVolume, StudyError> {
    let opts = read_opts(cfg)?;
    let (v, src) = grainbreak_volume::read_volume_with_source(p, &opts).map_err(stage("input"))?;
    *source = match src {
        grainbreak_volume::SpacingSource::File => "file",
        grainbreak_volume::SpacingSource::Override => "config",
        grainbreak_volume::SpacingSource::Missing => {
            return Err(stage("input.voxel_size")(format!(
                "{} carries no voxel size; set it in the study config, e.g. \
                 `voxel_size = \"20um\"` under [input] (one value or \"Z,Y,X\")",
                p.display()
            )))
        }
    };
    Ok(v)
}

pub(crate) fn read_opts(cfg: &StudyConfig) -> Result<grainbreak_volume::ReadOptions, StudyError> {
    let voxel_size_m = cfg
        .input
        .voxel_size
        .as_deref()
        .map(units::parse_voxel_size)
        .transpose()
        .map_err(stage("input.voxel_size"))?;
    let raw = match (&cfg.input.raw_shape, &cfg.input.raw_dtype) {
        (Some(s), Some(d)) => Some(grainbreak_volume::RawSpec {
            shape: units::parse_shape(s).map_err(stage("input.raw_shape"))?,
            dtype: grainbreak_volume::DType::parse(d).ok_or_else(|| {
                stage("input.raw_dtype")(format!("`{d}`: use u8, u16, u32 or f32"))
            })?,
            endian: grainbreak_volume::Endian::parse(&cfg.input.raw_endian)
                .ok_or_else(|| stage::<String>("input.raw_endian")("use little or big".into()))?,
            offset: 0,
        }),
        _ => None,
    };
    Ok(grainbreak_volume::ReadOptions { raw, voxel_size_m })
}
