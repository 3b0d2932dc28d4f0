//! The study runner: volume -> labels -> measured grains -> selection -> every selected grain
//! crushed (in parallel, each into its own folder, atomically, resumable) -> fragments ->
//! strength statistics and fits -> tables, figures, report, manifest.

use crate::config::StudyConfig;
use crate::grain_crush::{crush_grain, GrainJobResult};
use crate::results::{FitRecord, GrainRecord, Morphology, StudyResults, WeibullSummary};
use grainbreak_morph::{measure_labels_meshes, BoxCountOptions, MeasureOptions, TriMesh};
use grainbreak_volume::{units, AnyVolume, Volume};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error("{stage}: {msg}")]
    Stage { stage: &'static str, msg: String },
    /// The observer given to [`run_study_observed`] asked the study to stop.
    #[error("interrupted before stage {0}")]
    Interrupted(String),
}

/// Told each stage's name as it starts and each grain's crush as it ends (stage name,
/// fraction of the stage done); returning `false` stops the study at the next stage
/// boundary with [`StudyError::Interrupted`] (the Python package's Ctrl-C and progress).
pub type Observer = std::sync::Arc<dyn Fn(&str, Option<f64>) -> bool + Send + Sync>;

fn stage(stage: &'static str) -> impl Fn(String) -> StudyError {
    move |msg| StudyError::Stage { stage, msg }
}

/// How to run (not part of the results' identity).
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    pub out: PathBuf,
    /// Keep finished grains of an earlier run with the same configuration.
    pub resume: bool,
    /// No progress bars.
    pub quiet: bool,
    /// What part of the study to run (all of it by default; see [`Part`]).
    pub part: Part,
}

/// Which part of a study a run does. A sharded study is one `Plan` run (the shared stages
/// once: reconstruction, measurement, selection, calibration), `Shard` runs that each crush
/// their share of the selected grains (any order, any machine sharing the folder), and one
/// `Merge` run that finds every grain crushed and writes the tables, figures and report,
/// exactly as one local run would.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Part {
    #[default]
    All,
    /// The shared stages, then `shards.json` (which selected grains each of n shards crushes).
    Plan { shards: usize },
    /// Crush the grains of shard `index` (0-based) of `shards`.
    Shard { index: usize, shards: usize },
    /// The stages after the crush, refusing to start while a selected grain is not crushed.
    Merge,
}

/// What a finished study leaves on disk and in memory.
pub struct StudyOutput {
    pub results: StudyResults,
    pub n_crushed: usize,
    pub n_failed: usize,
    pub n_resumed: usize,
    pub wall_s: f64,
    pub report: Option<PathBuf>,
}

/// The study's progress display: a bar for the current stage above an overall bar of stages.
pub struct Progress {
    mp: indicatif::MultiProgress,
    overall: indicatif::ProgressBar,
    quiet: bool,
    observer: Option<Observer>,
    stopped: std::sync::atomic::AtomicBool,
}

fn style() -> indicatif::ProgressStyle {
    indicatif::ProgressStyle::with_template(
        "{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise} (eta {eta})",
    )
    .unwrap()
    .progress_chars("=> ")
}

impl Progress {
    /// `stages` is the number of stages the overall bar counts.
    pub fn new(quiet: bool, stages: u64) -> Progress {
        let mp = if quiet {
            indicatif::MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
        } else {
            indicatif::MultiProgress::new()
        };
        let overall = mp.add(indicatif::ProgressBar::new(stages));
        overall.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg:>10} [{bar:40}] stage {pos}/{len} {elapsed_precise}",
            )
            .unwrap()
            .progress_chars("##-"),
        );
        overall.set_message("study");
        Progress {
            mp,
            overall,
            quiet,
            observer: None,
            stopped: std::sync::atomic::AtomicBool::new(false),
        }
    }

    /// A bar for one stage of `len` steps, shown above the overall bar.
    pub fn stage(&self, len: u64, msg: &str) -> indicatif::ProgressBar {
        self.observe(msg, Some(0.0));
        if self.quiet {
            return indicatif::ProgressBar::hidden();
        }
        let pb = self
            .mp
            .insert_before(&self.overall, indicatif::ProgressBar::new(len));
        pb.set_style(style());
        pb.set_message(msg.to_string());
        pb
    }

    /// Tell the observer, remembering a stop request.
    pub fn observe(&self, stage: &str, fraction: Option<f64>) {
        if let Some(o) = &self.observer {
            if !self.stopped.load(std::sync::atomic::Ordering::Relaxed) && !o(stage, fraction) {
                self.stopped
                    .store(true, std::sync::atomic::Ordering::Relaxed);
            }
        }
    }

    /// Whether the observer asked to stop.
    pub fn is_stopped(&self) -> bool {
        self.stopped.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// One more stage finished; an error if the observer asked to stop.
    pub fn stage_done(&self) -> Result<(), StudyError> {
        self.overall.inc(1);
        self.observe("stage done", None);
        if self.stopped.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(StudyError::Interrupted(format!(
                "{} of {}",
                self.overall.position() + 1,
                self.overall.length().unwrap_or(0)
            )));
        }
        Ok(())
    }

    pub fn finish(&self) {
        self.overall.finish_and_clear();
    }
}

/// Check that the inputs exist before any work starts.
/// The built-in phantom's parameters from `[input]`, validated.
fn phantom_params(
    cfg: &StudyConfig,
) -> Result<grainbreak_volume::phantom::PhantomParams, StudyError> {
    let p = grainbreak_volume::phantom::PhantomParams {
        shape: units::parse_shape(&cfg.input.phantom_shape)
            .map_err(|e| stage("input.phantom_shape")(e.to_string()))?,
        voxel_size_m: units::parse_length_m(&cfg.input.phantom_voxel_size)
            .map_err(|e| stage("input.phantom_voxel_size")(e.to_string()))?,
        n_grains: cfg.input.phantom_grains,
        seed: cfg.input.phantom_seed,
        ..Default::default()
    };
    grainbreak_volume::phantom::validate(&p).map_err(|e| stage("input.phantom")(e.to_string()))?;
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
            if std::fs::metadata(p).is_err() {
                return Err(StudyError::Stage {
                    stage: "input",
                    msg: format!("{name} = {} does not exist or cannot be read", p.display()),
                });
            }
        }
    }
    Ok(())
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Grains {
    /// (label, morphology, touches_border, mesh)
    items: Vec<(u32, Morphology, bool, TriMesh)>,
    spacing_m: [f64; 3],
    /// Factor by which the selection range is scaled (the phantom's size scale; 1 otherwise).
    size_scale: f64,
    /// Box-counting pitch of fragments (and of mesh grains), m.
    pitch_m: f64,
    /// Input files that could not be used (mesh folders), one message each.
    issues: Vec<String>,
    /// Where `spacing_m` came from: "file", "config" (input.voxel_size), "phantom"
    /// (input.phantom_voxel_size) or, for meshes, "config" / "median-d/40" for the pitch.
    voxel_source: String,
    /// Slices of the grey volume and its labels for the segmentation check (None without a
    /// grey volume).
    slices: Option<crate::results::SegmentationSlices>,
}

fn measure_opts(cfg: &StudyConfig) -> MeasureOptions {
    MeasureOptions {
        smooth_sigma_vox: cfg.measure.smooth_sigma_vox,
        boxcount: Some(box_opts(cfg)),
        ..MeasureOptions::default()
    }
}

fn box_opts(cfg: &StudyConfig) -> BoxCountOptions {
    BoxCountOptions {
        mode: cfg.fractal.mode,
        ..BoxCountOptions::default()
    }
}

/// The segmentation parameters of `cfg`; a threshold that is neither `otsu` nor a number is an
/// error (never a silent Otsu).
fn segment_params(
    cfg: &StudyConfig,
) -> Result<grainbreak_segment::pipeline::SegmentParams, StudyError> {
    use grainbreak_segment::pipeline::{Denoise, SegmentParams, Threshold};
    let s = &cfg.segment;
    let threshold = if s.threshold == "otsu" {
        Threshold::Otsu
    } else {
        Threshold::Manual(s.threshold.parse::<f64>().map_err(|_| {
            stage("segment")(format!(
                "segment.threshold `{}` is not `otsu` or a number",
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
        min_grain_voxels: s.min_grain_voxels,
        ..SegmentParams::default()
    })
}

pub(crate) fn morph_of(m: &grainbreak_morph::ParticleMeasures) -> Morphology {
    Morphology {
        volume_m3: m.volume_m3,
        area_m2: m.area_m2,
        d_eq_m: m.d_eq_m,
        a_m: m.a_m,
        b_m: m.b_m,
        c_m: m.c_m,
        ei: m.ei,
        fi: m.fi,
        si: m.si,
        convexity: m.convexity,
        fd: m.fd,
        fd_r2: m.fd_r2,
    }
}

/// Stages 1-3: volume (or phantom), labels, measured grains with meshes.
fn reconstruct(
    cfg: &StudyConfig,
    out: &Path,
    progress: &Progress,
    log: &mut Vec<(String, f64)>,
) -> Result<Grains, StudyError> {
    let t = Instant::now();
    if let Some(dir) = &cfg.input.meshes {
        let unit = units::parse_length_m(&cfg.input.mesh_unit)
            .map_err(|e| stage("input.mesh_unit")(e.to_string()))?;
        let scale = cfg
            .input
            .mesh_scale()
            .map_err(|e| stage("input")(e.to_string()))?;
        let voxel = cfg
            .input
            .voxel_size
            .as_deref()
            .map(units::parse_length_m)
            .transpose()
            .map_err(|e| stage("input.voxel_size")(e.to_string()))?;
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
            (
                None,
                Some(l.into_labels().map_err(|e| stage("input")(e.to_string()))?),
            )
        } else if let Some(p) = &cfg.input.volume {
            (Some(read_scan(cfg, p, &mut voxel_source)?), None)
        } else {
            voxel_source = "phantom";
            let p = phantom_params(cfg)?;
            let ph = grainbreak_volume::phantom::generate(&p)
                .map_err(|e| stage("phantom")(e.to_string()))?;
            grainbreak_volume::phantom::write_dir(&ph, &out.join("phantom"))
                .map_err(|e| stage("phantom")(e.to_string()))?;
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
            .map_err(|e| stage("segment")(e.to_string()))?;
            pb.finish_and_clear();
            let lv =
                Volume::new(f.shape(), sp, lab).map_err(|e| stage("segment")(e.to_string()))?;
            grainbreak_volume::write_labels(&out.join("labels.tif"), &lv)
                .map_err(|e| stage("segment")(e.to_string()))?;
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
        return Err(stage("segment")("no grains found in the volume".into()));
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
    .map_err(|e| stage("measure")(e.to_string()))?;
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
fn read_scan(
    cfg: &StudyConfig,
    p: &Path,
    source: &mut &'static str,
) -> Result<AnyVolume, StudyError> {
    let opts = read_opts(cfg)?;
    let (v, src) = grainbreak_volume::read_volume_with_source(p, &opts)
        .map_err(|e| stage("input")(e.to_string()))?;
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

fn read_opts(cfg: &StudyConfig) -> Result<grainbreak_volume::ReadOptions, StudyError> {
    let voxel_size_m = cfg
        .input
        .voxel_size
        .as_deref()
        .map(units::parse_voxel_size)
        .transpose()
        .map_err(|e| stage("input.voxel_size")(e.to_string()))?;
    let raw = match (&cfg.input.raw_shape, &cfg.input.raw_dtype) {
        (Some(s), Some(d)) => Some(grainbreak_volume::RawSpec {
            shape: units::parse_shape(s).map_err(|e| stage("input.raw_shape")(e.to_string()))?,
            dtype: grainbreak_volume::DType::parse(d).ok_or_else(|| {
                stage("input.raw_dtype")(format!("`{d}`: use u8, u16, u32 or f32"))
            })?,
            endian: grainbreak_volume::Endian::parse(&cfg.input.raw_endian)
                .ok_or_else(|| stage("input.raw_endian")("use little or big".into()))?,
            offset: 0,
        }),
        _ => None,
    };
    Ok(grainbreak_volume::ReadOptions { raw, voxel_size_m })
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), StudyError> {
    let s = serde_json::to_string_pretty(v).map_err(|e| stage("output")(e.to_string()))?;
    grainbreak_volume::atomic::write_atomic_bytes(path, s.as_bytes())
        .map_err(|e| stage("output")(e.to_string()))
}

/// A stable fingerprint of what determines one grain's crush.
/// Fingerprint of one grain's crush: the crusher parameters used (a rate-sweep run changes the
/// velocity, a ParaView grain its frame interval), the fractal options, the label and the mesh.
pub(crate) fn fingerprint_of(
    params: &grainbreak_dem::Params,
    cfg: &StudyConfig,
    mesh: &TriMesh,
    label: u32,
) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    serde_json::to_string(params)
        .unwrap_or_default()
        .hash(&mut h);
    serde_json::to_string(&cfg.fractal)
        .unwrap_or_default()
        .hash(&mut h);
    cfg.strength.diameter.hash(&mut h);
    label.hash(&mut h);
    for v in &mesh.vertices {
        for c in v {
            c.to_bits().hash(&mut h);
        }
    }
    mesh.triangles.hash(&mut h);
    format!("{:016x}", h.finish())
}

fn fit(
    relation: &str,
    xname: &str,
    yname: &str,
    x: &[f64],
    y: &[f64],
    models: &[grainbreak_stats::Model],
) -> Vec<FitRecord> {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .collect();
    if pts.len() < 3 {
        return vec![];
    }
    let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
    models
        .iter()
        .filter_map(|&m| grainbreak_stats::fit_model(m, &xs, &ys).ok())
        .map(|r| FitRecord {
            relation: relation.into(),
            x: xname.into(),
            y: yname.into(),
            model: r.model.name().into(),
            params: std::iter::once(r.a)
                .chain(std::iter::once(r.b))
                .chain(r.c)
                .collect(),
            r2: r.r2.unwrap_or(f64::NAN),
            mse: r.mse,
            n: r.n,
        })
        .collect()
}

/// Strength statistics and the paper's regressions.
pub fn analyse(r: &mut StudyResults, cfg: &StudyConfig) {
    use grainbreak_stats::{Model, SurvivalEstimator, WeibullMethod, WeibullOptions};
    let strengths: Vec<f64> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref())
        .map(|c| c.sigma_f_pa)
        .filter(|s| s.is_finite() && *s > 0.0)
        .collect();
    let est = match cfg.strength.estimator.as_str() {
        "mean-rank" => SurvivalEstimator::MeanRank,
        "hazen" => SurvivalEstimator::Hazen,
        "bernard" => SurvivalEstimator::Bernard,
        _ => SurvivalEstimator::Paper,
    };
    let opts = WeibullOptions {
        method: if cfg.strength.weibull_method == "lsq" {
            WeibullMethod::Lsq
        } else {
            WeibullMethod::Mle
        },
        estimator: est,
        confidence: Some(cfg.strength.confidence),
        ..WeibullOptions::default()
    };
    let mut add = |source: &str, s: &[f64]| {
        if s.len() < 2 {
            return;
        }
        if let (Ok(w), Ok((sorted, ps))) = (
            grainbreak_stats::weibull_fit(s, &opts),
            grainbreak_stats::survival_probabilities(s, est),
        ) {
            r.weibull.push(WeibullSummary {
                source: source.into(),
                m: w.m,
                sigma0_pa: w.sigma0,
                m_ci: w.m_ci.unwrap_or([f64::NAN; 2]),
                sigma0_ci_pa: w.sigma0_ci.unwrap_or([f64::NAN; 2]),
                n: w.n,
                method: w.method.name().into(),
                strengths_pa: sorted,
                survival: ps,
                estimator: est.name().into(),
            });
        }
    };
    add("simulation", &strengths);
    if let Some(c) = r.calibration.clone() {
        let of = |labels: &[u32]| -> Vec<f64> {
            r.grains
                .iter()
                .filter(|g| labels.contains(&g.label))
                .filter_map(|g| g.crush.as_ref())
                .map(|c| c.sigma_f_pa)
                .filter(|s| s.is_finite() && *s > 0.0)
                .collect()
        };
        let (cal, val) = (of(&c.calibration_labels), of(&c.validation_labels));
        add("calibration half", &cal);
        add("validation half", &val);
    }
    let lab = r.lab_strengths_pa.clone();
    add("lab", &lab);
    let crushed: Vec<&GrainRecord> = r.grains.iter().filter(|g| g.crush.is_some()).collect();
    let before: Vec<&GrainRecord> = r.grains.iter().filter(|g| g.selected).collect();
    let col = |gs: &[&GrainRecord], f: fn(&Morphology) -> f64| {
        gs.iter().map(|g| f(&g.morphology)).collect::<Vec<f64>>()
    };
    let fr_col = |f: fn(&Morphology) -> f64| {
        r.fragments
            .iter()
            .filter(|x| x.n_blocks >= 2)
            .map(|x| f(&x.morphology))
            .collect::<Vec<f64>>()
    };
    let d_mm = |m: &Morphology| m.d_eq_m * 1e3;
    let fd = |m: &Morphology| m.fd;
    let lin_exp = [Model::Linear, Model::Exp, Model::ExpLoglin];
    let mut fits = Vec::new();
    fits.extend(fit(
        "fd_vs_d_before",
        "d_mm",
        "fd",
        &col(&before, d_mm),
        &col(&before, fd),
        &lin_exp,
    ));
    fits.extend(fit(
        "fd_vs_d_after",
        "d_mm",
        "fd",
        &fr_col(d_mm),
        &fr_col(fd),
        &lin_exp,
    ));
    let sig: Vec<f64> = crushed
        .iter()
        .map(|g| g.crush.as_ref().unwrap().sigma_f_pa / 1e6)
        .collect();
    fits.extend(fit(
        "strength_vs_fd",
        "fd",
        "sigma_f_mpa",
        &col(&crushed, fd),
        &sig,
        &lin_exp,
    ));
    for (name, f) in [
        ("ei", (|m: &Morphology| m.ei) as fn(&Morphology) -> f64),
        ("fi", |m: &Morphology| m.fi),
        ("si", |m: &Morphology| m.si),
    ] {
        fits.extend(fit(
            &format!("{name}_vs_fd_before"),
            "fd",
            name,
            &col(&before, fd),
            &col(&before, f),
            &[Model::Linear, Model::Exp],
        ));
        fits.extend(fit(
            &format!("{name}_vs_fd_after"),
            "fd",
            name,
            &fr_col(fd),
            &fr_col(f),
            &[Model::Linear, Model::Exp],
        ));
    }
    r.fits = fits;
    let mut comparisons = Vec::new();
    let mut compare =
        |relation: &str, before: (Vec<f64>, Vec<f64>), after: (Vec<f64>, Vec<f64>)| {
            let clean = |(x, y): (Vec<f64>, Vec<f64>)| -> (Vec<f64>, Vec<f64>) {
                x.into_iter()
                    .zip(y)
                    .filter(|(a, b)| a.is_finite() && b.is_finite())
                    .unzip()
            };
            let (b, a) = (clean(before), clean(after));
            if let Ok(c) =
                grainbreak_stats::compare_two_groups(Model::Linear, (&b.0, &b.1), (&a.0, &a.1))
            {
                comparisons.push(crate::results::ComparisonRecord {
                    relation: relation.into(),
                    model: Model::Linear.name().into(),
                    f_statistic: c.f_statistic,
                    df_num: c.df_num,
                    df_den: c.df_den,
                    p_value: c.p_value,
                    n_before: b.0.len(),
                    n_after: a.0.len(),
                });
            }
        };
    compare(
        "fd_vs_d",
        (col(&before, d_mm), col(&before, fd)),
        (fr_col(d_mm), fr_col(fd)),
    );
    for (name, f) in [
        ("ei", (|m: &Morphology| m.ei) as fn(&Morphology) -> f64),
        ("fi", |m: &Morphology| m.fi),
        ("si", |m: &Morphology| m.si),
    ] {
        compare(
            &format!("{name}_vs_fd"),
            (col(&before, fd), col(&before, f)),
            (fr_col(fd), fr_col(f)),
        );
    }
    r.comparisons = comparisons;
}

/// The error for a selection that keeps no grain: the measured size range and the keys to
/// change, so that a scan of finer sand than the paper's does not end in an empty study.
fn empty_selection(grains: &Grains, lo: f64, hi: f64, drop_border: bool) -> StudyError {
    let mut d: Vec<f64> = grains.items.iter().map(|g| g.1.d_eq_m * 1e3).collect();
    d.sort_by(f64::total_cmp);
    let n_border = grains.items.iter().filter(|g| g.2).count();
    let border = if drop_border && n_border > 0 {
        format!(" ({n_border} touch the volume border and are dropped by select.drop_border)")
    } else {
        String::new()
    };
    stage("select")(format!(
        "no grain has d_eq in {:.3}-{:.3} mm: the {} measured grains span d_eq = {:.3}-{:.3} mm \
         (median {:.3} mm){border}; set select.d_min_mm / select.d_max_mm in the study config",
        lo * 1e3,
        hi * 1e3,
        d.len(),
        d[0],
        d[d.len() - 1],
        d[d.len() / 2],
    ))
}

/// The error a merge gives a selected grain without a result (it never crushes one).
const NOT_CRUSHED: &str = "not crushed: its shard has not run";

/// Stages `reconstruct` counts on the overall bar.
fn reconstruct_stages(cfg: &StudyConfig) -> usize {
    if cfg.input.meshes.is_some() {
        1
    } else if cfg.input.labels.is_some() {
        2
    } else {
        3
    }
}

/// What the reconstructed grains depend on; a cache with another key is stale.
fn grains_key(cfg: &StudyConfig) -> String {
    serde_json::to_string(&(
        env!("CARGO_PKG_VERSION"),
        &cfg.input,
        &cfg.segment,
        &cfg.measure,
        &cfg.fractal,
    ))
    .unwrap_or_default()
}

const GRAINS_CACHE: &str = "shards/grains.json";

/// The shared stages' result for the shards and the merge (lossless: float_roundtrip).
fn write_grains_cache(cfg: &StudyConfig, out: &Path, g: &Grains) -> Result<(), StudyError> {
    let path = out.join(GRAINS_CACHE);
    std::fs::create_dir_all(out.join("shards")).map_err(|e| stage("plan")(e.to_string()))?;
    let text =
        serde_json::to_string(&(grains_key(cfg), g)).map_err(|e| stage("plan")(e.to_string()))?;
    grainbreak_volume::atomic::write_atomic_bytes(&path, text.as_bytes())
        .map_err(|e| stage("plan")(format!("{}: {e}", path.display())))
}

fn read_grains_cache(cfg: &StudyConfig, out: &Path) -> Result<Grains, StudyError> {
    let path = out.join(GRAINS_CACHE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        stage("shards")(format!(
            "{}: {e}; plan the study first (grainbreak study CONFIG --out DIR --shards N)",
            path.display()
        ))
    })?;
    let (key, g): (String, Grains) = serde_json::from_str(&text)
        .map_err(|e| stage("shards")(format!("{}: {e}", path.display())))?;
    if key != grains_key(cfg) {
        return Err(stage("shards")(format!(
            "{} was planned with another configuration or grainbreak version; plan again",
            path.display()
        )));
    }
    Ok(g)
}

/// `shards.json`: which selected grains (labels) each shard crushes, round robin in the
/// selection's order.
fn write_plan(
    out: &Path,
    grains: &Grains,
    selected: &[usize],
    shards: usize,
    t0: Instant,
) -> Result<StudyOutput, StudyError> {
    if shards == 0 {
        return Err(stage("plan")(
            "the number of shards must be at least 1".into(),
        ));
    }
    // No empty shards: at most one per selected grain.
    let shards = shards.min(selected.len()).max(1);
    let lists: Vec<Vec<u32>> = (0..shards)
        .map(|k| {
            selected
                .iter()
                .enumerate()
                .filter(|(j, _)| j % shards == k)
                .map(|(_, &i)| grains.items[i].0)
                .collect()
        })
        .collect();
    let plan = serde_json::json!({
        "n_shards": shards,
        "n_selected": selected.len(),
        "shards": lists,
    });
    write_json(&out.join("shards.json"), &plan)?;
    Ok(StudyOutput {
        results: StudyResults::default(),
        n_crushed: 0,
        n_failed: 0,
        n_resumed: 0,
        wall_s: t0.elapsed().as_secs_f64(),
        report: None,
    })
}

/// Run a whole study into `opts.out`.
pub fn run_study(
    cfg: &StudyConfig,
    cfg_text: &str,
    opts: &RunOptions,
) -> Result<StudyOutput, StudyError> {
    run_study_observed(cfg, cfg_text, opts, None)
}

/// [`run_study`] telling `observer` the stages and grains as they go (see [`Observer`]).
pub fn run_study_observed(
    cfg: &StudyConfig,
    cfg_text: &str,
    opts: &RunOptions,
    observer: Option<Observer>,
) -> Result<StudyOutput, StudyError> {
    cfg.validate()?;
    check_inputs(cfg)?;
    let t0 = Instant::now();
    let out = &opts.out;
    std::fs::create_dir_all(out.join("grains"))
        .map_err(|e| stage("output")(format!("{}: {e}", out.display())))?;
    // manifest.json is the study's completion mark: the old one goes before anything is
    // rewritten and the new one is written last, so a folder without it is incomplete.
    match std::fs::remove_file(out.join("manifest.json")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(stage("output")(format!("{}: {e}", out.display())))
        }
        _ => {}
    }
    // A shard or a merge runs on the planned study's own config.toml: it is read, not rewritten.
    if !matches!(opts.part, Part::Shard { .. } | Part::Merge) {
        grainbreak_volume::atomic::write_atomic_bytes(
            &out.join("config.toml"),
            cfg_text.as_bytes(),
        )
        .map_err(|e| stage("output")(e.to_string()))?;
    }
    let mut log = Vec::new();
    let stages = if cfg.input.meshes.is_some() {
        1
    } else if cfg.input.labels.is_some() {
        2
    } else {
        3
    } + 2
        + (!cfg.rate_sweep.velocities_m_s.is_empty()) as u64
        + cfg.calibrate.target_sigma0.is_some() as u64;
    let mut progress = Progress::new(opts.quiet, stages);
    progress.observer = observer;
    let grains = match opts.part {
        Part::All => reconstruct(cfg, out, &progress, &mut log)?,
        Part::Plan { .. } => {
            let g = reconstruct(cfg, out, &progress, &mut log)?;
            write_grains_cache(cfg, out, &g)?;
            g
        }
        Part::Shard { .. } | Part::Merge => {
            let g = read_grains_cache(cfg, out)?;
            for _ in 0..reconstruct_stages(cfg) {
                progress.stage_done()?;
            }
            g
        }
    };
    // Selection.
    let (lo, hi) = (
        cfg.select.d_min_mm * 1e-3 * grains.size_scale,
        cfg.select.d_max_mm * 1e-3 * grains.size_scale,
    );
    let mut selected: Vec<usize> = grains
        .items
        .iter()
        .enumerate()
        .filter(|(_, (_, m, border, _))| {
            m.d_eq_m >= lo && m.d_eq_m <= hi && !(cfg.select.drop_border && *border)
        })
        .map(|(i, _)| i)
        .collect();
    if selected.is_empty() && !grains.items.is_empty() {
        return Err(empty_selection(&grains, lo, hi, cfg.select.drop_border));
    }
    if cfg.select.max_grains > 0 {
        selected.truncate(cfg.select.max_grains);
    }
    let pitch = grains.pitch_m;
    let bc = box_opts(cfg);
    // Optional calibration on part of the selection; every later stage then uses the
    // calibrated strengths (the crush, the rate sweep, the fingerprints).
    let t = Instant::now();
    let candidates: Vec<(u32, f64, &TriMesh)> = selected
        .iter()
        .map(|&i| {
            let (label, m, _, mesh) = &grains.items[i];
            (*label, m.d_eq_m, mesh)
        })
        .collect();
    let calibrated = crate::calibrate_stage::run_calibration(cfg, &candidates, out, &progress)?;
    let calibrated_cfg;
    let (cfg, calibration) = match calibrated {
        Some((params, c)) => {
            log.push(("calibrate".into(), t.elapsed().as_secs_f64()));
            progress.stage_done()?;
            calibrated_cfg = StudyConfig {
                crush: params,
                ..cfg.clone()
            };
            (&calibrated_cfg, Some(c))
        }
        None => (cfg, None),
    };
    let first = selected.first().copied();
    if let Part::Plan { shards } = opts.part {
        return write_plan(out, &grains, &selected, shards, t0);
    }
    // A shard crushes every `shards`-th selected grain (the same split `write_plan` wrote).
    let to_crush: Vec<usize> = match opts.part {
        Part::Shard { index, shards } => selected
            .iter()
            .enumerate()
            .filter(|(k, _)| k % shards == index)
            .map(|(_, &i)| i)
            .collect(),
        _ => selected.clone(),
    };
    let resume = opts.resume || matches!(opts.part, Part::Shard { .. } | Part::Merge);
    // Crushing, in parallel over grains; each grain's folder is complete or absent.
    let t = Instant::now();
    let pb = progress.stage(to_crush.len() as u64, "crush");
    type Job = (usize, Result<(GrainJobResult, bool), String>);
    let jobs: Vec<Job> = to_crush
        .par_iter()
        .map(|&i| {
            // Asked to stop: the grains not started are left for a resumed run.
            if progress.is_stopped() {
                return (i, Err("interrupted".into()));
            }
            let (label, _, _, mesh) = &grains.items[i];
            let dir = out.join("grains").join(format!("label_{label:05}"));
            // The ParaView frames are part of a grain's outputs, so they enter its fingerprint.
            let mut base = cfg.crush.clone();
            if cfg.paraview.labels.contains(label) {
                base.vtk_every = cfg.paraview.every_steps;
            }
            let fp = fingerprint_of(&base, cfg, mesh, *label);
            let result_path = dir.join("result.json");
            if resume {
                if let Some(prev) = std::fs::read_to_string(&result_path)
                    .ok()
                    .and_then(|s| serde_json::from_str::<GrainJobResult>(&s).ok())
                {
                    if prev.fingerprint == fp {
                        pb.inc(1);
                        return (i, Ok((prev, true)));
                    }
                }
            }
            if opts.part == Part::Merge {
                // A grain its shard failed on is a failed grain, as in a local run; one
                // without any trace was never crushed.
                let why = std::fs::read_to_string(dir.join("error.txt"))
                    .unwrap_or_else(|_| NOT_CRUSHED.into());
                return (i, Err(why));
            }
            let mut params = base;
            // Each grain its own seed stream, fixed by the label: the same grain gets the same
            // blocks whatever the order or thread count.
            params.seed = cfg.crush.seed.wrapping_add(*label as u64);
            let r = std::fs::create_dir_all(&dir)
                .map_err(|e| e.to_string())
                .and_then(|_| {
                    crush_grain(
                        *label,
                        mesh,
                        &params,
                        pitch,
                        &bc,
                        Some(i) == first,
                        cfg.strength.diameter == "d-eq",
                        &dir,
                    )
                })
                .and_then(|(crush, fragments, rendering, view)| {
                    let res = GrainJobResult {
                        label: *label,
                        fingerprint: fp,
                        crush,
                        fragments,
                        rendering,
                        view,
                    };
                    let s = serde_json::to_string(&res).map_err(|e| e.to_string())?;
                    grainbreak_volume::atomic::write_atomic_bytes(&result_path, s.as_bytes())
                        .map_err(|e| e.to_string())?;
                    let _ = std::fs::remove_file(dir.join("error.txt"));
                    Ok((res, false))
                });
            if let Err(e) = &r {
                let _ = grainbreak_volume::atomic::write_atomic_bytes(
                    &dir.join("error.txt"),
                    e.as_bytes(),
                );
            }
            pb.inc(1);
            progress.observe(
                "crush",
                Some(pb.position() as f64 / selected.len().max(1) as f64),
            );
            (i, r)
        })
        .collect();
    pb.finish_and_clear();
    log.push(("crush".into(), t.elapsed().as_secs_f64()));
    progress.stage_done()?;
    if opts.part == Part::Merge {
        let missing: Vec<u32> = jobs
            .iter()
            .filter(|(_, r)| matches!(r, Err(e) if e == NOT_CRUSHED))
            .map(|(i, _)| grains.items[*i].0)
            .collect();
        if !missing.is_empty() {
            return Err(stage("merge")(format!(
                "{} of {} selected grains are not crushed yet (labels {:?}); run their shards \
                 (shards.json) first",
                missing.len(),
                selected.len(),
                missing
            )));
        }
    }
    if let Part::Shard { .. } = opts.part {
        let n_failed = jobs.iter().filter(|(_, r)| r.is_err()).count();
        let n_resumed = jobs
            .iter()
            .filter(|(_, r)| matches!(r, Ok((_, true))))
            .count();
        progress.finish();
        return Ok(StudyOutput {
            results: StudyResults::default(),
            n_crushed: jobs.len() - n_failed,
            n_failed,
            n_resumed,
            wall_s: t0.elapsed().as_secs_f64(),
            report: None,
        });
    }
    // The optional loading-rate sweep (Fig. 5) on one selected grain.
    let t = Instant::now();
    let sweep = crate::rate_sweep::run_rate_sweep(
        cfg,
        &candidates,
        pitch,
        &bc,
        out,
        opts.resume,
        &progress,
    );
    if !cfg.rate_sweep.velocities_m_s.is_empty() {
        log.push(("rate sweep".into(), t.elapsed().as_secs_f64()));
        progress.stage_done()?;
    }
    let lab = crate::lab_input::load_lab(&cfg.lab);
    let mut results = StudyResults {
        spacing_m: grains.spacing_m,
        voxel_size_source: grains.voxel_source.clone(),
        rate_sweep: sweep.curves,
        lab_curves: lab.curves,
        lab_strengths_pa: lab.strengths_pa,
        lab_issues: lab.issues,
        input_issues: grains.issues.clone(),
        rate_sweep_errors: sweep.errors,
        segmentation: grains.slices.clone(),
        calibration,
        ..Default::default()
    };
    let mut by_index: std::collections::HashMap<usize, Result<(GrainJobResult, bool), String>> =
        jobs.into_iter().collect();
    let (mut n_crushed, mut n_failed, mut n_resumed) = (0, 0, 0);
    for (i, (label, m, border, _)) in grains.items.iter().enumerate() {
        let mut g = GrainRecord {
            label: *label,
            morphology: m.clone(),
            touches_border: *border,
            selected: selected.contains(&i),
            crush: None,
            error: None,
        };
        match by_index.remove(&i) {
            Some(Ok((job, resumed))) => {
                n_crushed += 1;
                n_resumed += resumed as usize;
                g.crush = Some(job.crush);
                results.fragments.extend(job.fragments);
                if job.rendering.is_some() && results.rendering.is_none() {
                    results.rendering = job.rendering;
                }
                results.views.extend(job.view);
            }
            Some(Err(e)) => {
                n_failed += 1;
                g.error = Some(e);
            }
            None => {}
        }
        results.grains.push(g);
    }
    let t = Instant::now();
    analyse(&mut results, cfg);
    crate::tables::write_tables(&results, out).map_err(stage("tables"))?;
    let figs = crate::figures::render_all(&results, &out.join("figures"))
        .map_err(|e| stage("figures")(e.to_string()))?;
    let report = crate::report::write_report(&results, &figs, cfg_text, out)
        .map_err(|e| stage("report")(e.to_string()))
        .map(|_| out.join("report.html"))?;
    log.push(("analyse+report".into(), t.elapsed().as_secs_f64()));
    progress.stage_done()?;
    progress.finish();
    let wall_s = t0.elapsed().as_secs_f64();
    let manifest = serde_json::json!({
        "grainbreak_version": env!("CARGO_PKG_VERSION"),
        "inputs": {"volume": cfg.input.volume, "labels": cfg.input.labels, "meshes": cfg.input.meshes, "phantom": cfg.input.volume.is_none() && cfg.input.labels.is_none() && cfg.input.meshes.is_none()},
        "config": cfg,
        "seeds": {"phantom": cfg.input.phantom_seed, "crush_base": cfg.crush.seed, "per_grain": "crush.seed + label"},
        "threads": rayon::current_num_threads(),
        "n_grains": results.grains.len(),
        "n_selected": selected.len(),
        "n_crushed": n_crushed,
        "n_failed": n_failed,
        "n_resumed": n_resumed,
        "selection_d_range_m": [lo, hi],
        "size_scale": grains.size_scale,
        "box_count_pitch_m": pitch,
        "voxel_size_m": grains.spacing_m,
        "voxel_size_source": grains.voxel_source,
        "input_issues": grains.issues,
        "lab_issues": results.lab_issues,
        "stage_seconds": log,
        "wall_s": wall_s,
    });
    write_json(&out.join("manifest.json"), &manifest)?;
    Ok(StudyOutput {
        results,
        n_crushed,
        n_failed,
        n_resumed,
        wall_s,
        report: Some(report),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::FragmentRecord;

    fn morph(d_mm: f64, fd: f64) -> Morphology {
        Morphology {
            d_eq_m: d_mm * 1e-3,
            fd,
            ei: 0.8,
            fi: 0.7,
            si: 0.9,
            ..Default::default()
        }
    }

    #[test]
    fn before_after_comparison_separates_different_lines_only() {
        // Grains: F_D = 2.5 + 0.1 d; fragments: F_D = 2.9 - 0.3 d (small alternating noise).
        let run = |after: fn(f64) -> f64| {
            let mut r = StudyResults::default();
            for i in 0..8 {
                let d = 1.2 + 0.1 * i as f64;
                let e = if i % 2 == 0 { 0.01 } else { -0.01 };
                r.grains.push(GrainRecord {
                    label: i + 1,
                    morphology: morph(d, 2.5 + 0.1 * d + e),
                    selected: true,
                    ..Default::default()
                });
            }
            for i in 0..10 {
                let d = 0.2 + 0.1 * i as f64;
                let e = if i % 2 == 0 { 0.01 } else { -0.01 };
                r.fragments.push(FragmentRecord {
                    parent_label: 1,
                    fragment_id: i,
                    n_blocks: 3,
                    morphology: morph(d, after(d) + e),
                });
            }
            analyse(&mut r, &StudyConfig::default());
            r.comparisons
                .iter()
                .find(|c| c.relation == "fd_vs_d")
                .cloned()
                .expect("fd_vs_d comparison")
        };
        let differ = run(|d| 2.9 - 0.3 * d);
        assert!(differ.p_value < 1e-6, "{differ:?}");
        assert_eq!(
            (
                differ.n_before,
                differ.n_after,
                differ.df_num,
                differ.df_den
            ),
            (8, 10, 2, 14)
        );
        let same = run(|d| 2.5 + 0.1 * d);
        assert!(same.p_value > 0.05, "{same:?}");
    }
}
