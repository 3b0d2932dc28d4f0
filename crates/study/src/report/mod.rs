//! The study report: `report.html`, one self-contained page (figures embedded as base64 PNG,
//! styles and the one small script inline, nothing fetched) with the configuration, a summary
//! of the tables, the Weibull statistics and regressions, every figure with its caption, the
//! quasi-static checks and the failures; and `summary.json`, the same numbers for machines.
//! Both written atomically. Numbers are shown in researcher units (mm, MPa, N) and say so.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use serde::Serialize;

use crate::figures::{Figure, MIN_FRAGMENT_BLOCKS};
use crate::results::{FitRecord, Morphology, StudyResults};

mod html;
pub mod paper;
use html::*;
pub use html::{escape, rich_html};

/// Kinetic / strain energy ratio above which the report flags a grain as possibly not
/// quasi-static. The paper checks quasi-staticity with its loading-rate sweep (Fig. 5) and
/// gives no energy threshold; 1 % is this report's choice: at that level inertia changes the
/// peak force by well under the grain-to-grain scatter.
pub const KINETIC_RATIO_LIMIT: f64 = 0.01;

/// Whether a kinetic ratio fails the check; a non-finite ratio fails too (it is no evidence
/// of quasi-static loading).
fn above_limit(ratio: f64) -> bool {
    ratio.is_nan() || ratio > KINETIC_RATIO_LIMIT
}

/// Where the report was written.
#[derive(Clone, Debug)]
pub struct ReportFiles {
    /// `report.html`.
    pub html: PathBuf,
    /// `summary.json`.
    pub summary_json: PathBuf,
}

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum StudyReportError {
    /// The output folder could not be made.
    #[error("report folder {path}: {source}")]
    OutDir {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A figure file could not be read.
    #[error("reading figure {path} to embed it: {source}")]
    ReadFigure {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The summary could not be encoded.
    #[error("encoding summary.json: {0}")]
    Json(#[from] serde_json::Error),
    /// A file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: grainbreak_volume::VolumeError,
    },
}

/// min / max / mean of a set of values (finite ones only; `n` counts them).
#[derive(Clone, Debug, Serialize)]
pub struct Range3 {
    /// Finite values.
    pub n: usize,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

fn range3(v: impl IntoIterator<Item = f64>) -> Option<Range3> {
    let v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    Some(Range3 {
        n: v.len(),
        min: v.iter().copied().fold(f64::INFINITY, f64::min),
        max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        mean: v.iter().sum::<f64>() / v.len() as f64,
    })
}

/// Mean shape of a set of particles.
#[derive(Clone, Debug, Serialize)]
pub struct MeanShape {
    /// Particles.
    pub n: usize,
    /// Mean elongation index.
    pub ei: f64,
    /// Mean flatness index.
    pub fi: f64,
    /// Mean sphericity.
    pub si: f64,
    /// Mean fractal dimension.
    pub fd: f64,
    /// Mean convexity.
    pub convexity: f64,
}

fn mean_shape(ms: &[&Morphology]) -> Option<MeanShape> {
    if ms.is_empty() {
        return None;
    }
    let mean = |f: fn(&Morphology) -> f64| {
        let v: Vec<f64> = ms.iter().map(|m| f(m)).filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    Some(MeanShape {
        n: ms.len(),
        ei: mean(|m| m.ei),
        fi: mean(|m| m.fi),
        si: mean(|m| m.si),
        fd: mean(|m| m.fd),
        convexity: mean(|m| m.convexity),
    })
}

/// One Weibull fit in `summary.json` (sigma_0 in MPa and Pa).
#[derive(Clone, Debug, Serialize)]
pub struct WeibullJson {
    /// "simulation", "lab", or a calibration half.
    pub source: String,
    /// Strengths fitted.
    pub n: usize,
    /// Estimator of m and sigma_0.
    pub method: String,
    /// Survival-probability estimator.
    pub estimator: String,
    /// Weibull modulus.
    pub m: f64,
    /// 90 % interval of m.
    pub m_ci: [f64; 2],
    /// Characteristic strength (MPa).
    pub sigma0_mpa: f64,
    /// 90 % interval of sigma_0 (MPa).
    pub sigma0_ci_mpa: [f64; 2],
    /// Characteristic strength (Pa).
    pub sigma0_pa: f64,
}

/// The quasi-static check in `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct QuasiStaticJson {
    /// Kinetic / strain energy ratio above which a grain is flagged.
    pub limit: f64,
    /// Largest ratio among the crushed grains.
    pub max_kinetic_ratio: Option<f64>,
    /// Labels of crushed grains whose ratio exceeds `limit` (or is not finite).
    pub flagged: Vec<u32>,
}

/// A grain whose crush failed.
#[derive(Clone, Debug, Serialize)]
pub struct FailureJson {
    /// The grain.
    pub label: u32,
    /// Why its crush failed.
    pub error: String,
}

/// A figure of the report.
#[derive(Clone, Debug, Serialize)]
pub struct FigureJson {
    /// Figure id (file stem).
    pub id: String,
    /// Title.
    pub title: String,
    /// Caption.
    pub caption: String,
    /// PNG path, relative to the report.
    pub png: String,
    /// SVG path, relative to the report.
    pub svg: String,
}

/// `summary.json`: the study's headline numbers (researcher units where the key says so).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Grains measured.
    pub n_grains: usize,
    /// Grains selected for crushing.
    pub n_selected: usize,
    /// Grains touching the scan's border.
    pub n_touching_border: usize,
    /// Grains crushed.
    pub n_crushed: usize,
    /// Grains whose crush failed.
    pub n_failed: usize,
    /// Fragments of all crushed grains.
    pub n_fragments: usize,
    /// Fragments of at least `min_fragment_blocks` blocks (the "after breakage" set).
    pub n_fragments_counted: usize,
    /// Blocks a fragment needs to be counted.
    pub min_fragment_blocks: usize,
    /// Diameters of the selected grains (mm).
    pub d_selected_mm: Option<Range3>,
    /// Diameters of the counted fragments (mm).
    pub d_fragments_mm: Option<Range3>,
    /// Mean shape of the grains.
    pub shape_before: Option<MeanShape>,
    /// Mean shape of the counted fragments.
    pub shape_after: Option<MeanShape>,
    /// Peak forces (N).
    pub peak_force_n: Option<Range3>,
    /// Strengths sigma_f (MPa).
    pub sigma_f_mpa: Option<Range3>,
    /// Primary fragments per grain.
    pub primary_fragments: Option<Range3>,
    /// Weibull fits.
    pub weibull: Vec<WeibullJson>,
    /// Regressions.
    pub fits: Vec<FitRecord>,
    /// Before/after comparisons (Chow tests).
    pub comparisons: Vec<crate::results::ComparisonRecord>,
    /// The quasi-static check.
    pub quasi_static: QuasiStaticJson,
    /// Failed crushes.
    pub failures: Vec<FailureJson>,
    /// Input files, lab files/tests and rate-sweep runs that could not be used.
    pub input_issues: Vec<String>,
    /// Lab files or tests that could not be used.
    pub lab_issues: Vec<String>,
    /// Rate-sweep runs that failed.
    pub rate_sweep_errors: Vec<String>,
    /// The figures.
    pub figures: Vec<FigureJson>,
    /// Every number and trend of the paper next to this study's ([`paper`]).
    pub paper_comparison: Vec<paper::PaperRow>,
    /// The calibration stage, when the study had one.
    pub calibration: Option<crate::results::StudyCalibration>,
}

fn rel(p: &Path, base: &Path) -> String {
    p.strip_prefix(base)
        .unwrap_or(p)
        .to_string_lossy()
        .replace('\\', "/")
}

/// Computes the summary of `r` (and the figure list, paths relative to `out_dir`).
pub fn summarise(r: &StudyResults, figures: &[Figure], out_dir: &Path) -> Summary {
    let selected: Vec<&Morphology> = r
        .grains
        .iter()
        .filter(|g| g.selected)
        .map(|g| &g.morphology)
        .collect();
    let after: Vec<&Morphology> = r
        .fragments
        .iter()
        .filter(|f| f.n_blocks >= MIN_FRAGMENT_BLOCKS)
        .map(|f| &f.morphology)
        .collect();
    let crushed: Vec<(u32, &crate::results::CrushOutcome)> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref().map(|c| (g.label, c)))
        .collect();
    let flagged = crushed
        .iter()
        .filter(|(_, c)| above_limit(c.kinetic_ratio))
        .map(|(l, _)| *l)
        .collect();
    Summary {
        n_grains: r.grains.len(),
        n_selected: selected.len(),
        n_touching_border: r.grains.iter().filter(|g| g.touches_border).count(),
        n_crushed: crushed.len(),
        n_failed: r.grains.iter().filter(|g| g.error.is_some()).count(),
        n_fragments: r.fragments.len(),
        n_fragments_counted: after.len(),
        min_fragment_blocks: MIN_FRAGMENT_BLOCKS,
        d_selected_mm: range3(selected.iter().map(|m| m.d_eq_m * 1e3)),
        d_fragments_mm: range3(after.iter().map(|m| m.d_eq_m * 1e3)),
        shape_before: mean_shape(&selected),
        shape_after: mean_shape(&after),
        peak_force_n: range3(crushed.iter().map(|c| c.1.peak_force_n)),
        sigma_f_mpa: range3(crushed.iter().map(|c| c.1.sigma_f_pa / 1e6)),
        primary_fragments: range3(crushed.iter().map(|c| c.1.n_primary_fragments as f64)),
        weibull: r
            .weibull
            .iter()
            .map(|w| WeibullJson {
                source: w.source.clone(),
                n: w.n,
                method: w.method.clone(),
                estimator: w.estimator.clone(),
                m: w.m,
                m_ci: w.m_ci,
                sigma0_mpa: w.sigma0_pa / 1e6,
                sigma0_ci_mpa: [w.sigma0_ci_pa[0] / 1e6, w.sigma0_ci_pa[1] / 1e6],
                sigma0_pa: w.sigma0_pa,
            })
            .collect(),
        fits: r.fits.clone(),
        comparisons: r.comparisons.clone(),
        quasi_static: QuasiStaticJson {
            limit: KINETIC_RATIO_LIMIT,
            max_kinetic_ratio: crushed
                .iter()
                .map(|c| c.1.kinetic_ratio)
                .filter(|x| x.is_finite())
                .reduce(f64::max),
            flagged,
        },
        failures: r
            .grains
            .iter()
            .filter_map(|g| {
                g.error.as_ref().map(|e| FailureJson {
                    label: g.label,
                    error: e.clone(),
                })
            })
            .collect(),
        input_issues: r.input_issues.clone(),
        lab_issues: r.lab_issues.clone(),
        rate_sweep_errors: r.rate_sweep_errors.clone(),
        figures: figures
            .iter()
            .map(|f| FigureJson {
                id: f.id.clone(),
                title: f.title.clone(),
                caption: f.caption.clone(),
                png: rel(&f.png, out_dir),
                svg: rel(&f.svg, out_dir),
            })
            .collect(),
        paper_comparison: paper::paper_comparison(r),
        calibration: r.calibration.clone(),
    }
}

/// Writes `out_dir/report.html` and `out_dir/summary.json` (atomically) for the study
/// `results`, its rendered `figures` (PNG files embedded as base64 data URIs, so the page
/// stands alone; the SVG files are linked by relative path) and the configuration text it ran
/// with.
pub fn write_report(
    results: &StudyResults,
    figures: &[Figure],
    config_toml: &str,
    out_dir: &Path,
) -> Result<ReportFiles, StudyReportError> {
    std::fs::create_dir_all(out_dir).map_err(|source| StudyReportError::OutDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let s = summarise(results, figures, out_dir);
    let mut h = String::with_capacity(1 << 20);
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width,initial-scale=1\">\
         <title>grainbreak study report</title><style>{STYLE}</style><script>{SCRIPT}</script></head><body>\n\
         <h1>grainbreak study report</h1>\n<p class=\"note\">Single-particle crushing study: segmentation, \
         shape and 3D fractal dimension, bonded-block DEM crushing, Weibull strength statistics and the \
         regressions of the paper's section 4. Units in this report: sizes in mm, forces in N, strengths in \
         MPa (the tables in the study folder are in SI units).</p>\n"
    );

    // Contents.
    h.push_str("<h2>Contents</h2><ul><li><a href=\"#summary\">Summary</a></li><li><a href=\"#view3d\">3D view</a></li><li><a href=\"#weibull\">Weibull statistics</a></li><li><a href=\"#paper\">The paper vs this study</a></li><li><a href=\"#fits\">Regressions</a></li><li><a href=\"#figures\">Figures</a><ul>");
    for (i, fig) in figures.iter().enumerate() {
        let _ = write!(
            h,
            "<li><a href=\"#{}\">Figure {}: {}</a></li>",
            escape(&fig.id),
            i + 1,
            rich_html(&fig.title)
        );
    }
    h.push_str("</ul></li><li><a href=\"#quasistatic\">Quasi-static checks</a></li><li><a href=\"#failures\">Failures</a></li><li><a href=\"#config\">Configuration</a></li></ul>\n");

    // Summary of the tables.
    h.push_str("<h2 id=\"summary\">Summary</h2>\n<table>\n");
    row(&mut h, "grainbreak version", env!("CARGO_PKG_VERSION"));
    let sp = results.spacing_m;
    row(
        &mut h,
        "voxel size (z, y, x)",
        &escape(&format!(
            "{:.4} x {:.4} x {:.4} um, from {}",
            sp[0] * 1e6,
            sp[1] * 1e6,
            sp[2] * 1e6,
            match results.voxel_size_source.as_str() {
                "file" => "the input file",
                "config" => "the study config (input.voxel_size)",
                "phantom" => "the phantom (input.phantom_voxel_size)",
                "median-d/40" => "mesh input: box-counting pitch = median d / 40",
                "" => "(not recorded)",
                other => other,
            }
        )),
    );
    row(&mut h, "grains found", &s.n_grains.to_string());
    row(
        &mut h,
        "touching the border",
        &s.n_touching_border.to_string(),
    );
    row(&mut h, "selected for crushing", &s.n_selected.to_string());
    row(&mut h, "grains crushed", &s.n_crushed.to_string());
    row(&mut h, "failed", &s.n_failed.to_string());
    row(&mut h, "fragments (all)", &s.n_fragments.to_string());
    row(
        &mut h,
        &format!("fragments of ≥ {MIN_FRAGMENT_BLOCKS} blocks"),
        &s.n_fragments_counted.to_string(),
    );
    row(
        &mut h,
        "size d of selected grains",
        &escape(&range_text(&s.d_selected_mm, 3, "mm")),
    );
    row(
        &mut h,
        "size d of fragments",
        &escape(&range_text(&s.d_fragments_mm, 3, "mm")),
    );
    row(
        &mut h,
        "peak force F_f",
        &escape(&range_text(&s.peak_force_n, 2, "N")),
    );
    row(
        &mut h,
        "strength σ_f",
        &escape(&range_text(&s.sigma_f_mpa, 2, "MPa")),
    );
    row(
        &mut h,
        "primary fragments per grain",
        &escape(&range_text(&s.primary_fragments, 1, "")),
    );
    h.push_str("</table>\n<table><tr><th>mean shape</th><th>n</th><th>EI</th><th>FI</th><th>SI</th><th>F<sub>D</sub></th><th>convexity</th></tr>\n");
    for (name, m) in [
        ("selected grains (before breakage)", &s.shape_before),
        ("fragments (after breakage)", &s.shape_after),
    ] {
        if let Some(m) = m {
            let _ = writeln!(
                h,
                "<tr><th>{}</th><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                escape(name), m.n, f(m.ei, 3), f(m.fi, 3), f(m.si, 3), f(m.fd, 3), f(m.convexity, 3)
            );
        }
    }
    h.push_str("</table>\n");

    // Interactive 3D view of the crushed grains.
    h.push_str(&crate::report_view3d::section(&results.views));

    // Weibull.
    h.push_str("<h2 id=\"weibull\">Weibull statistics</h2>\n");
    if s.weibull.is_empty() {
        h.push_str("<p>No Weibull fit (fewer than two strengths).</p>\n");
    } else {
        h.push_str("<table><tr><th>data</th><th>n</th><th>method</th><th>P<sub>s</sub> estimator</th><th>m</th><th>m interval</th><th>σ<sub>0</sub> (MPa)</th><th>σ<sub>0</sub> interval (MPa)</th></tr>\n");
        for w in &s.weibull {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td class=\"num\">{}</td><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                escape(&w.source), w.n, escape(&w.method), escape(&w.estimator), f(w.m, 3), ci(w.m_ci, 3), f(w.sigma0_mpa, 2), ci(w.sigma0_ci_mpa, 2)
            );
        }
        h.push_str("</table>\n<p class=\"note\">P<sub>s</sub> = exp(−(σ/σ<sub>0</sub>)<sup>m</sup>) (paper Eq. 4). The paper reports σ<sub>0</sub> = 50.65 MPa, m = 2.21 (experiment) and σ<sub>0</sub> = 51.38 MPa, m = 3.15 (simulation).</p>\n");
    }

    h.push_str(&paper::section(results));

    // Fits.
    h.push_str("<h2 id=\"fits\">Regressions</h2>\n");
    if s.fits.is_empty() {
        h.push_str("<p>No regression (too few points).</p>\n");
    } else {
        h.push_str("<table><tr><th>relation</th><th>x</th><th>y</th><th>model</th><th>parameters</th><th>R²</th><th>MSE</th><th>n</th></tr>\n");
        for fit in &s.fits {
            let params: Vec<String> = fit.params.iter().map(|p| g(*p)).collect();
            let _ = writeln!(
                h,
                "<tr><td><code>{}</code></td><td><code>{}</code></td><td><code>{}</code></td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                escape(&fit.relation), escape(&fit.x), escape(&fit.y), escape(&fit.model), escape(&params.join(", ")), f(fit.r2, 4), g(fit.mse), fit.n
            );
        }
        h.push_str("</table>\n<p class=\"note\">R² = 1 − SS<sub>res</sub>/SS<sub>tot</sub> and MSE = SS<sub>res</sub>/n on the original y scale, in the units of the column names (<code>d_mm</code> in mm, <code>sigma_f_mpa</code> in MPa). Models: linear y = a + b x; exp y = a e<sup>bx</sup> by nonlinear least squares; exp-loglin the same by least squares of ln y; exp-offset y = a e<sup>bx</sup> + c; power y = a x<sup>b</sup>. The paper reports F<sub>D</sub> vs d linear before breakage (R² = 0.625), exponential after (R² = 0.931), σ<sub>f</sub> vs F<sub>D</sub> linear (MSE = 73.091 MPa²).</p>\n");
    }
    if !s.comparisons.is_empty() {
        h.push_str("<h3>Before against after breakage</h3>\n<table><tr><th>relation</th><th>model</th><th>F</th><th>df</th><th>p</th><th>grains</th><th>fragments</th></tr>\n");
        for c in &s.comparisons {
            let _ = writeln!(
                h,
                "<tr><td><code>{}</code></td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}, {}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                escape(&c.relation), escape(&c.model), g(c.f_statistic), c.df_num, c.df_den, g(c.p_value), c.n_before, c.n_after
            );
        }
        h.push_str("</table>\n<p class=\"note\">Chow's F test of equal line parameters for grains (before) and fragments of at least two blocks (after): a small p means the relation changes with breakage, as the paper finds for F<sub>D</sub> against size and the shape indexes.</p>\n");
    }

    // Figures.
    h.push_str("<h2 id=\"figures\">Figures</h2>\n");
    if figures.is_empty() {
        h.push_str("<p>No figure (no data to plot).</p>\n");
    }
    for (i, fig) in figures.iter().enumerate() {
        let png = std::fs::read(&fig.png).map_err(|source| StudyReportError::ReadFigure {
            path: fig.png.clone(),
            source,
        })?;
        let b64 = base64::engine::general_purpose::STANDARD.encode(&png);
        let _ = writeln!(
            h,
            "<figure id=\"{id}\"><img alt=\"{alt}\" src=\"data:image/png;base64,{b64}\">\
             <figcaption><b>Figure {n}{paper}. {title}.</b> {caption} <span class=\"note\">(vector version: \
             <a href=\"{svg}\">{svg}</a>)</span></figcaption></figure>",
            id = escape(&fig.id),
            alt = escape(&fig.title),
            title = rich_html(&fig.title),
            n = i + 1,
            paper = paper_figure(&fig.id)
                .map(|p| format!(" (cf. paper Fig. {p})"))
                .unwrap_or_default(),
            caption = rich_html(&fig.caption),
            svg = escape(&rel(&fig.svg, out_dir)),
        );
    }

    // Quasi-static checks.
    let _ = writeln!(
        h,
        "<h2 id=\"quasistatic\">Quasi-static checks</h2>\n<p class=\"note\">Peak kinetic energy over \
         peak strain energy of each crushed grain; small means inertia did not carry the load. Ratios above \
         {} % are marked (this report's threshold; the paper checks quasi-staticity with the loading-rate \
         sweep of Fig. 5).</p>",
        KINETIC_RATIO_LIMIT * 100.0
    );
    let crushed: Vec<&crate::results::GrainRecord> = results
        .grains
        .iter()
        .filter(|g| g.crush.is_some())
        .collect();
    if crushed.is_empty() {
        h.push_str("<p>No grain was crushed.</p>\n");
    } else {
        let _ = writeln!(
            h,
            "<p>{} of {} crushed grains above the threshold; largest ratio {}.</p>",
            s.quasi_static.flagged.len(),
            crushed.len(),
            s.quasi_static
                .max_kinetic_ratio
                .map(g)
                .unwrap_or_else(|| "n/a".into())
        );
        h.push_str("<table><tr><th>grain</th><th>kinetic / strain energy</th><th>peak force (N)</th><th>d for strength (mm)</th><th>σ<sub>f</sub> (MPa)</th><th>blocks</th><th>bonds broken</th><th>primary fragments</th><th>wall time (s)</th></tr>\n");
        for gr in &crushed {
            let c = gr.crush.as_ref().expect("filtered on crush");
            let warn = above_limit(c.kinetic_ratio);
            let _ = writeln!(
                h,
                "<tr{}><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{} / {}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                if warn { " class=\"warn\"" } else { "" },
                gr.label, g(c.kinetic_ratio), f(c.peak_force_n, 2), f(c.d_strength_m * 1e3, 3), f(c.sigma_f_pa / 1e6, 2),
                c.n_blocks, c.n_bonds_broken, c.n_bonds, c.n_primary_fragments, f(c.wall_seconds, 1)
            );
        }
        h.push_str("</table>\n");
    }
    if !results.rate_sweep.is_empty() {
        h.push_str("<h3>Loading-rate sweep</h3>\n<table><tr><th>platen velocity (m/s)</th><th>peak force (N)</th><th>change from the slowest</th></tr>\n");
        let mut sweep: Vec<(f64, Option<f64>)> = results
            .rate_sweep
            .iter()
            .map(|(v, c)| (*v, c.peak_index.and_then(|i| c.force_n.get(i).copied())))
            .collect();
        sweep.sort_by(|a, b| b.0.total_cmp(&a.0));
        let slow = sweep.last().and_then(|x| x.1);
        for (v, p) in &sweep {
            let change = match (p, slow) {
                (Some(p), Some(s)) if s != 0.0 => format!("{} %", f(100.0 * (p - s) / s, 2)),
                _ => "n/a".into(),
            };
            let _ = writeln!(
                h,
                "<tr><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                g(*v),
                p.map(|p| f(p, 2)).unwrap_or_else(|| "no peak".into()),
                change
            );
        }
        h.push_str("</table>\n");
    }

    // Failures.
    h.push_str("<h2 id=\"failures\">Failures</h2>\n");
    if s.failures.is_empty() {
        h.push_str("<p>None: every selected grain was crushed.</p>\n");
    } else {
        h.push_str("<table><tr><th>grain</th><th>error</th></tr>\n");
        for fl in &s.failures {
            let _ = writeln!(
                h,
                "<tr><td class=\"num\">{}</td><td>{}</td></tr>",
                fl.label,
                escape(&fl.error)
            );
        }
        h.push_str("</table>\n");
    }
    for (title, list) in [
        ("Input files not used", &s.input_issues),
        ("Lab data not used", &s.lab_issues),
        ("Rate-sweep runs that failed", &s.rate_sweep_errors),
    ] {
        if list.is_empty() {
            continue;
        }
        let _ = writeln!(h, "<h3>{title}</h3>\n<ul>");
        for m in list {
            let _ = writeln!(h, "<li>{}</li>", escape(m));
        }
        h.push_str("</ul>\n");
    }

    // Configuration.
    let _ = writeln!(
        h,
        "<h2 id=\"config\">Configuration</h2>\n<pre>{}</pre>\n</body></html>",
        escape(config_toml)
    );

    let html_path = out_dir.join("report.html");
    let json_path = out_dir.join("summary.json");
    let json = serde_json::to_vec_pretty(&s)?;
    for (p, bytes) in [(&json_path, json.as_slice()), (&html_path, h.as_bytes())] {
        grainbreak_volume::atomic::write_atomic_bytes(p, bytes).map_err(|source| {
            StudyReportError::Write {
                path: p.clone(),
                source,
            }
        })?;
    }
    Ok(ReportFiles {
        html: html_path,
        summary_json: json_path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_figure_numbers() {
        assert_eq!(
            paper_figure("fig09b_force_displacement").as_deref(),
            Some("9b")
        );
        assert_eq!(paper_figure("fig12_fd_vs_size").as_deref(), Some("12"));
        assert_eq!(paper_figure("custom"), None);
    }

    #[test]
    fn escaping() {
        assert_eq!(
            escape("a<b & \"c\" 'd'>"),
            "a&lt;b &amp; &quot;c&quot; &#39;d&#39;&gt;"
        );
    }

    #[test]
    fn subscripts_become_sub_elements() {
        assert_eq!(
            rich_html("σ_f = F_f / d², F_D and P_s"),
            "σ<sub>f</sub> = F<sub>f</sub> / d², F<sub>D</sub> and P<sub>s</sub>"
        );
        assert_eq!(
            rich_html("Crushing strength σ_{f} (MPa) <a & b>"),
            "Crushing strength σ<sub>f</sub> (MPa) &lt;a &amp; b&gt;"
        );
        assert_eq!(rich_html("(σ/σ₀)^m"), "(σ/σ<sub>0</sub>)^m");
        assert_eq!(rich_html("x_{<}"), "x<sub>&lt;</sub>");
        // Names with underscores stay: column and relation names, a leading or trailing `_`.
        for name in [
            "sigma_f_mpa",
            "d_mm",
            "fd_vs_d_before",
            "ei_vs_fd_after",
            "_x",
            "F_",
            "x_{1",
            "SS_res",
        ] {
            assert_eq!(rich_html(name), escape(name), "{name}");
        }
    }

    #[test]
    fn ranges_skip_non_finite() {
        let r = range3([1.0, f64::NAN, 3.0]).unwrap();
        assert_eq!((r.n, r.min, r.max, r.mean), (2, 1.0, 3.0, 2.0));
        assert!(range3([f64::NAN]).is_none());
    }

    #[test]
    fn empty_study_report() {
        let d = tempfile::tempdir().unwrap();
        let files = write_report(&StudyResults::default(), &[], "", d.path()).unwrap();
        let html = std::fs::read_to_string(files.html).unwrap();
        assert!(html.contains("No grain was crushed") && html.contains("No figure"));
        let js: serde_json::Value =
            serde_json::from_slice(&std::fs::read(files.summary_json).unwrap()).unwrap();
        assert_eq!(js["n_grains"], 0);
        assert!(js["weibull"].as_array().unwrap().is_empty());
    }

    #[test]
    fn missing_figure_file_is_an_error() {
        let d = tempfile::tempdir().unwrap();
        let fig = Figure {
            id: "x".into(),
            title: "t".into(),
            caption: "c".into(),
            png: d.path().join("nope.png"),
            svg: d.path().join("nope.svg"),
        };
        let e = write_report(&StudyResults::default(), &[fig], "", d.path()).unwrap_err();
        assert!(e.to_string().contains("nope.png"), "{e}");
        assert!(!d.path().join("report.html").exists());
    }
}
