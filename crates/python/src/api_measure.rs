//! Per-grain measurement, box counting and meshing of label arrays.

use crate::arrays;
use crate::errors::{detach, Failure, Progress};
use crate::options;
use crate::tables::json_to_py;
use grainbreak::cmd::{fractal as fractal_cmd, measure as measure_cmd};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

const NO_FILES: &str = "the Python call takes arrays and returns them; read and write files with \
                        grainbreak.read_volume / write_volume";

pub const MEASURE_REFUSED: &[(&str, &str)] = &[
    ("out", "the table is returned"),
    ("grey", "pass the grey array as grey="),
    ("meshes", "pass return_meshes=True"),
    ("mesh_format", "meshes are returned as arrays"),
    ("mesh_unit", "vertices are in metres"),
    ("json", "the table is returned"),
    ("shape", NO_FILES),
    ("dtype", NO_FILES),
    ("endian", NO_FILES),
    ("header_bytes", NO_FILES),
    ("voxel_size", "the voxel size is the spacing_m argument"),
];

/// (columns dict in the order of `grainbreak measure`'s CSV, meshes dict label -> (v, f) or None).
#[pyfunction]
#[pyo3(signature = (labels, spacing_m, *, grey = None, return_meshes = false, progress = None, threads = None, **options))]
#[allow(clippy::too_many_arguments)]
pub fn measure<'py>(
    py: Python<'py>,
    labels: &Bound<'py, PyAny>,
    spacing_m: &Bound<'py, PyAny>,
    grey: Option<&Bound<'py, PyAny>>,
    return_meshes: bool,
    progress: Option<Py<PyAny>>,
    threads: Option<usize>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyAny>)> {
    let sp = arrays::spacing("spacing_m", spacing_m)?;
    let kw = options::pairs(options)?;
    let a: measure_cmd::Args = options::parse(
        "measure",
        &["<array>", "--out", "<table>"],
        &kw,
        MEASURE_REFUSED,
    )
    .map_err(|e| e.into_pyerr())?;
    let lv = arrays::labels_volume("labels", labels, sp)?;
    let gv = grey.map(|g| arrays::grey_volume(g, sp)).transpose()?;
    let pr = Progress::new(progress);
    let (rows, stats) = detach(py, Some(&pr), || {
        crate::in_pool(threads, || {
            let stats = match &gv {
                Some(g) => {
                    arrays::same_shape(g.shape(), lv.shape(), "grey and labels")?;
                    Some(
                        grainbreak_morph::label_grey_stats(lv.data(), g.to_f32().data())
                            .map_err(|e| Failure::Compute(e.into()))?,
                    )
                }
                None => None,
            };
            pr.tell_or_unwind("measure", Some(0.0));
            let rows = measure_cmd::measure_labels(&lv, &a, return_meshes, true, "labels")?;
            Ok((rows, stats))
        })
    })?;
    let names: Vec<&str> = measure_cmd::COLUMNS
        .iter()
        .chain(measure_cmd::EXTRA.iter())
        .copied()
        .collect();
    let cells: Vec<Vec<measure_cmd::Cell>> = rows
        .iter()
        .map(|(m, _)| {
            let g = stats
                .as_ref()
                .and_then(|s| s.binary_search_by_key(&m.label, |r| r.0).ok().map(|i| s[i]));
            measure_cmd::row_cells(m, g)
        })
        .collect();
    let d = PyDict::new(py);
    for (k, name) in names.iter().enumerate() {
        use measure_cmd::Cell;
        let first = cells.first().map(|r| r[k]);
        let obj = match first {
            Some(Cell::Int(_)) => cells
                .iter()
                .map(|r| match r[k] {
                    Cell::Int(i) => i,
                    _ => 0,
                })
                .collect::<Vec<i64>>()
                .into_pyarray(py)
                .into_any(),
            Some(Cell::Bool(_)) => cells
                .iter()
                .map(|r| matches!(r[k], Cell::Bool(true)))
                .collect::<Vec<bool>>()
                .into_pyarray(py)
                .into_any(),
            _ => cells
                .iter()
                .map(|r| match r[k] {
                    Cell::Num(x) | Cell::Ratio(x) => x,
                    _ => f64::NAN,
                })
                .collect::<Vec<f64>>()
                .into_pyarray(py)
                .into_any(),
        };
        d.set_item(*name, obj)?;
    }
    let meshes = if return_meshes {
        let md = PyDict::new(py);
        for (m, mesh) in &rows {
            if let Some(mesh) = mesh {
                md.set_item(m.label, arrays::mesh_out(py, mesh)?)?;
            }
        }
        md.into_any()
    } else {
        py.None().into_bound(py)
    };
    Ok((d, meshes))
}

pub const FRACTAL_REFUSED: &[(&str, &str)] = &[
    ("json", "the result is returned"),
    ("shape", NO_FILES),
    ("dtype", NO_FILES),
    ("endian", NO_FILES),
    ("header_bytes", NO_FILES),
    ("voxel_size", "the voxel size is the spacing_m argument"),
];

/// Box counting of a binary array (one result dict) or of each label (a list of dicts).
#[pyfunction]
#[pyo3(signature = (volume, spacing_m = None, **options))]
pub fn fractal<'py>(
    py: Python<'py>,
    volume: &Bound<'py, PyAny>,
    spacing_m: Option<&Bound<'py, PyAny>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let sp = match spacing_m {
        Some(s) => arrays::spacing("spacing_m", s)?,
        None => [1e-6; 3],
    };
    let kw = options::pairs(options)?;
    let a: fractal_cmd::Args = options::parse("fractal", &["<array>"], &kw, FRACTAL_REFUSED)
        .map_err(|e| e.into_pyerr())?;
    let lv = arrays::labels_volume("volume", volume, sp)?;
    let (objects, binary) = detach(py, None, || {
        let opts = fractal_cmd::options(&a).map_err(Failure::Param)?;
        let max = lv.data().iter().copied().max().unwrap_or(0);
        if max == 0 {
            return Err(Failure::Compute(anyhow::anyhow!(
                "volume: empty (every voxel is 0)"
            )));
        }
        let shape = lv.shape();
        if max == 1 || a.binary {
            let r = if a.normalise.is_some() {
                let mask: Vec<u32> = lv.data().iter().map(|&l| (l != 0) as u32).collect();
                let mut all =
                    grainbreak_morph::box_count_labels(&mask, shape, sp, &opts, a.normalise, None)
                        .map_err(|e| Failure::Compute(e.into()))?;
                all.remove(0)
                    .result
                    .map_err(|e| Failure::Compute(anyhow::anyhow!(e)))?
            } else {
                let m8: Vec<u8> = lv.data().iter().map(|&l| (l != 0) as u8).collect();
                grainbreak_morph::box_count(&m8, shape, &opts)
                    .map_err(|e| Failure::Compute(e.into()))?
            };
            let n = lv.data().iter().filter(|&&m| m != 0).count();
            if !r.fd.is_finite() {
                return Err(Failure::Compute(anyhow::anyhow!(
                    "volume: fewer than two box sizes to fit ({} of {} are larger than the \
                     object's extent of {} voxels)",
                    r.n_beyond_object,
                    r.sizes_vox.len(),
                    r.object_extent_vox
                )));
            }
            Ok((vec![fractal_cmd::to_json(None, Some(n), &Ok(r))], true))
        } else {
            let all =
                grainbreak_morph::box_count_labels(lv.data(), shape, sp, &opts, a.normalise, None)
                    .map_err(|e| Failure::Compute(e.into()))?;
            Ok((
                all.into_iter()
                    .map(|o| fractal_cmd::to_json(Some(o.label), Some(o.n_voxels), &o.result))
                    .collect(),
                false,
            ))
        }
    })?;
    if binary {
        json_to_py(py, &objects[0])
    } else {
        let items: Vec<Bound<'py, PyAny>> = objects
            .iter()
            .map(|o| json_to_py(py, o))
            .collect::<PyResult<_>>()?;
        Ok(PyList::new(py, items)?.into_any())
    }
}

/// The surface of one label (marching cubes after Gaussian smoothing), in metres.
#[pyfunction]
#[pyo3(signature = (labels, label, spacing_m, smooth = 0.75))]
pub fn mesh<'py>(
    py: Python<'py>,
    labels: &Bound<'py, PyAny>,
    label: u32,
    spacing_m: &Bound<'py, PyAny>,
    smooth: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let sp = arrays::spacing("spacing_m", spacing_m)?;
    let lv = arrays::labels_volume("labels", labels, sp)?;
    let m = detach(py, None, || {
        grainbreak_morph::label_to_mesh(lv.data(), lv.shape(), sp, label, smooth).map_err(|e| {
            Failure::Compute(anyhow::Error::new(e).context(format!("meshing label {label}")))
        })
    })?;
    arrays::mesh_out(py, &m)
}
