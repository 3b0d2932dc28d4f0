//! The study's figures, reproducing the paper's ("Fractal Analysis of Particle Size and
//! Morphology in Single-Particle Breakage Based on 3D Images", Figs. 5, 6/9b, 8/9a, 10-15):
//! force–displacement curves with the detected splitting peak, curves at several loading
//! rates, strengths and survival probability with the fitted Weibull curve, size histograms
//! before and after breakage, F_D against size, strength against F_D, shape indexes against
//! F_D, and a rendering of one grain before and after breakage with its fragments coloured;
//! first of all, a check of the segmentation: CT slices with the grain outlines over them.
//!
//! Every figure is written as PNG (for the report and slides) and SVG (for editing and print),
//! with its data as CSV (to re-plot or check it), each atomically. Axes are in researcher units (d in mm, strength in MPa, force in N,
//! displacement in mm) converted from the SI values of [`StudyResults`]. A figure whose data
//! are missing (no lab curves, no rate sweep, no rendering,
//! no grey volume for the segmentation check) is skipped: no file, no entry.
//!
//! One file per figure family: `slices` (the segmentation check), `curves` (Figs. 5, 6, 9b),
//! `strength` (Figs. 8, 9a), `sizes` (Fig. 11), `relations` (Figs. 12-15), `rendering`
//! (Fig. 10); `canvas` holds the shared drawing and output code.

pub(crate) mod canvas;
pub mod convergence;
pub(crate) mod curves;
pub(crate) mod relations;
pub(crate) mod rendering;
pub(crate) mod sizes;
pub(crate) mod slices;
pub(crate) mod strength;
mod text;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::results::StudyResults;

pub use slices::{
    label_colour, outline, sample_segmentation_slices, slice_indices, MAX_SLICE_SIDE,
    SLICE_FRACTIONS,
};

/// One written figure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    /// File stem and anchor, e.g. `fig12_fd_vs_size`.
    pub id: String,
    /// Short title ("F_D against particle size before and after breakage").
    pub title: String,
    /// Caption for the report: what is plotted, which data, which fits, anything left out.
    pub caption: String,
    /// The PNG file.
    pub png: PathBuf,
    /// The SVG file.
    pub svg: PathBuf,
}

impl Figure {
    /// The figure's data, `<id>.csv` beside its PNG and SVG (written with them by
    /// [`render_all`]; column names carry their units, see `canvas::Table`).
    pub fn csv(&self) -> PathBuf {
        self.svg.with_extension("csv")
    }
}

/// Why a figure could not be made.
#[derive(Debug, thiserror::Error)]
pub enum StudyFigureError {
    /// The output folder could not be made.
    #[error("figure output folder {path}: {source}")]
    OutDir {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The embedded font could not be loaded.
    #[error("the embedded font could not be loaded")]
    Font,
    /// Drawing failed.
    #[error("figure {figure}: drawing failed: {message}")]
    Plot {
        /// The figure.
        figure: String,
        /// What went wrong.
        message: String,
    },
    /// The data cannot make this figure.
    #[error("figure {figure}: {reason}")]
    Data {
        /// The figure.
        figure: String,
        /// TODO ason
        reason: String,
    },
    /// A figure file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: grainbreak_volume::VolumeError,
    },
}

/// A figure ready to be drawn: its id, title, caption and drawing.
pub(crate) struct Planned<P> {
    pub id: &'static str,
    pub title: String,
    pub caption: String,
    pub plot: P,
}

fn emit<P: canvas::Plot>(
    p: Option<Planned<P>>,
    out_dir: &Path,
    figures: &mut Vec<Figure>,
) -> Result<(), StudyFigureError> {
    if let Some(p) = p {
        let (png, svg) = canvas::write_plot(&p.plot, out_dir, p.id)?;
        figures.push(Figure {
            id: p.id.to_string(),
            title: p.title,
            caption: p.caption,
            png,
            svg,
        });
    }
    Ok(())
}

/// Draws every figure for which `results` holds data into `out_dir` (created if missing), as
/// `<id>.png` and `<id>.svg` with its data in `<id>.csv`, and returns them in the paper's order. Figures without data are
/// skipped (no file). Deterministic: the same results give byte-identical files.
pub fn render_all(results: &StudyResults, out_dir: &Path) -> Result<Vec<Figure>, StudyFigureError> {
    std::fs::create_dir_all(out_dir).map_err(|source| StudyFigureError::OutDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    canvas::ensure_font()?;
    let mut figs = Vec::new();
    emit(slices::segmentation_figure(results)?, out_dir, &mut figs)?;
    emit(curves::rate_sweep_figure(results)?, out_dir, &mut figs)?;
    emit(
        curves::simulated_curves_figure(results)?,
        out_dir,
        &mut figs,
    )?;
    emit(curves::lab_curves_figure(results)?, out_dir, &mut figs)?;
    emit(strength::strength_figure(results)?, out_dir, &mut figs)?;
    emit(rendering::breakage_figure(results)?, out_dir, &mut figs)?;
    emit(sizes::size_histogram_figure(results)?, out_dir, &mut figs)?;
    emit(relations::fd_vs_size_figure(results), out_dir, &mut figs)?;
    emit(
        relations::strength_vs_fd_figure(results),
        out_dir,
        &mut figs,
    )?;
    emit(
        relations::shape_vs_fd_figure(results, false),
        out_dir,
        &mut figs,
    )?;
    emit(
        relations::shape_vs_fd_figure(results, true),
        out_dir,
        &mut figs,
    )?;
    Ok(figs)
}

/// Fragments counted as particles after breakage: those of at least this many blocks. Single
/// blocks are the model's "fines" (the paper leaves its < 0.2 mm powder out of Fig. 11 for the
/// same reason: below the block scale), and the runner's after-breakage fits use the same rule.
pub const MIN_FRAGMENT_BLOCKS: usize = 2;

/// Grains "before breakage": those selected for crushing (the set the runner's
/// before-breakage fits use).
pub(crate) fn grains_before(r: &StudyResults) -> Vec<&crate::results::GrainRecord> {
    r.grains.iter().filter(|g| g.selected).collect()
}

/// Fragments "after breakage" (see [`MIN_FRAGMENT_BLOCKS`]).
pub(crate) fn fragments_after(r: &StudyResults) -> Vec<&crate::results::FragmentRecord> {
    r.fragments
        .iter()
        .filter(|f| f.n_blocks >= MIN_FRAGMENT_BLOCKS)
        .collect()
}

/// Caption sentence for points left out because a value was not finite.
pub(crate) fn dropped_note(n: usize) -> String {
    if n == 0 {
        String::new()
    } else {
        format!(" {n} point(s) with a non-finite value are not shown.")
    }
}
