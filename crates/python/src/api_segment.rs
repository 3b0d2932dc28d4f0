//! Segmentation and scoring, with the command line's options.

use crate::arrays::{self, volume_out};
use crate::errors::{detach, Failure, Progress};
use crate::options;
use crate::tables::json_to_py;
use grainbreak::cmd::{score as score_cmd, segment as segment_cmd};
use pyo3::prelude::*;
use pyo3::types::PyDict;

const NO_FILES: &str = "the Python call takes arrays and returns them; read and write files with \
                        grainbreak.read_volume / write_volume";

/// Options of `grainbreak segment` that are file handling, replaced by arrays here.
pub const SEGMENT_REFUSED: &[(&str, &str)] = &[
    ("out", NO_FILES),
    ("summary", "the summary is returned (return_summary=True)"),
    ("json", "the summary is returned (return_summary=True)"),
    ("shape", NO_FILES),
    ("dtype", NO_FILES),
    ("endian", NO_FILES),
    ("header_bytes", NO_FILES),
    ("voxel_size", "the voxel size is the spacing_m argument"),
];

/// (labels (u32, same shape), summary dict).
#[pyfunction]
#[pyo3(signature = (grey, spacing_m, *, progress = None, threads = None, **options))]
pub fn segment<'py>(
    py: Python<'py>,
    grey: &Bound<'py, PyAny>,
    spacing_m: &Bound<'py, PyAny>,
    progress: Option<Py<PyAny>>,
    threads: Option<usize>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let sp = arrays::spacing("spacing_m", spacing_m)?;
    let kw = options::pairs(options)?;
    let a: segment_cmd::Args = options::parse(
        "segment",
        &["<array>", "--out", "<array>"],
        &kw,
        SEGMENT_REFUSED,
    )
    .map_err(|e| e.into_pyerr())?;
    if a.method == segment_cmd::Method::Sam {
        return Err(crate::errors::InvalidParameter::new_err(
            "method='sam' runs through the command line (`grainbreak segment --method sam`, a \
             build with the sam feature); the Python package has the classical pipeline",
        ));
    }
    let vol = arrays::grey_volume(grey, sp)?;
    let shape = vol.shape();
    let pr = Progress::new(progress);
    let (labels, summary) = detach(py, Some(&pr), || {
        crate::in_pool(threads, || {
            let p = segment_cmd::params(&a, sp).map_err(Failure::Param)?;
            let cb = |step: &str| pr.tell_or_unwind(step, None);
            let (labels, summary) = segment_cmd::segment_volume(vol, &a, &p, &cb)?;
            Ok((labels, segment_cmd::summary_json(&summary, &p)))
        })
    })?;
    Ok((
        volume_out(py, shape, labels)?.into_any(),
        json_to_py(py, &summary)?,
    ))
}

pub const SCORE_REFUSED: &[(&str, &str)] = &[
    ("json", "the scores are returned"),
    ("slice", "pass a slice of each array (pred[z], gt[z])"),
    ("gt_crop", "crop the ground-truth array with numpy slicing"),
    ("shape", NO_FILES),
    ("dtype", NO_FILES),
    ("endian", NO_FILES),
    ("header_bytes", NO_FILES),
    ("voxel_size", "scores do not depend on the voxel size"),
];

/// The scores of `grainbreak score` (ARI, IoU, SA, VI, split/merge counts) as a dict.
#[pyfunction]
#[pyo3(signature = (pred, gt, **options))]
pub fn score<'py>(
    py: Python<'py>,
    pred: &Bound<'py, PyAny>,
    gt: &Bound<'py, PyAny>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let kw = options::pairs(options)?;
    let a: score_cmd::Args = options::parse("score", &["<pred>", "<gt>"], &kw, SCORE_REFUSED)
        .map_err(|e| e.into_pyerr())?;
    let p = arrays::labels_volume("pred", pred, [1.0; 3])?;
    let g = arrays::labels_volume("gt", gt, [1.0; 3])?;
    let s = detach(py, None, || {
        arrays::same_shape(p.shape(), g.shape(), "pred and gt")?;
        let opts = score_cmd::options(&a).map_err(Failure::Param)?;
        let s = grainbreak_segment::score::score(p.data(), g.data(), p.shape(), opts)
            .map_err(|e| Failure::Compute(e.into()))?;
        serde_json::to_value(&s).map_err(|e| Failure::Compute(e.into()))
    })?;
    json_to_py(py, &s)
}
