//! Volumes and meshes from and to files; the synthetic phantom.

use crate::arrays::{self, volume_out};
use crate::errors::{detach, Failure};
use crate::options;
use crate::tables::{columns, json_to_py};
use grainbreak::cmd::common::InputArgs;
use grainbreak::cmd::phantom::PhantomArgs;
use grainbreak_volume::io::{read_volume_with_source, SpacingSource};
use grainbreak_volume::AnyVolume;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// (array, spacing (z, y, x) in metres, where the spacing came from).
type VolumeRead<'py> = (Bound<'py, PyAny>, (f64, f64, f64), String);

/// Read a volume file as (array, spacing, "file" | "override" | "missing").
#[pyfunction]
#[pyo3(signature = (path, **options))]
pub fn read_volume<'py>(
    py: Python<'py>,
    path: PathBuf,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<VolumeRead<'py>> {
    let kw = options::pairs(options)?;
    let args: InputArgs =
        options::parse("read_volume", &[], &kw, &[]).map_err(|e| e.into_pyerr())?;
    let (v, src) = detach(py, None, || {
        let o = args.read_options().map_err(Failure::Param)?;
        read_volume_with_source(&path, &o).map_err(|e| {
            Failure::Compute(anyhow::Error::new(e).context(path.display().to_string()))
        })
    })?;
    let sp = v.spacing_m();
    let shape = v.shape();
    let arr = match v {
        AnyVolume::U8(v) => volume_out(py, shape, v.into_vec())?.into_any(),
        AnyVolume::U16(v) => volume_out(py, shape, v.into_vec())?.into_any(),
        AnyVolume::U32(v) => volume_out(py, shape, v.into_vec())?.into_any(),
        AnyVolume::F32(v) => volume_out(py, shape, v.into_vec())?.into_any(),
    };
    let source = match src {
        SpacingSource::Missing => "missing",
        SpacingSource::Override => "override",
        SpacingSource::File => "file",
    };
    Ok((arr, (sp[0], sp[1], sp[2]), source.to_string()))
}

/// Write a volume (TIFF, NRRD, NIfTI or raw by the extension) with its voxel size, atomically.
#[pyfunction]
pub fn write_volume(
    py: Python<'_>,
    path: PathBuf,
    array: &Bound<'_, PyAny>,
    spacing_m: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let sp = arrays::spacing("spacing_m", spacing_m)?;
    let v = arrays::grey_volume(array, sp)?;
    detach(py, None, || {
        grainbreak_volume::write_volume(&path, &v).map_err(|e| {
            Failure::Compute(anyhow::Error::new(e).context(format!("writing {}", path.display())))
        })
    })
}

/// A closed triangle mesh file (STL, PLY, OBJ) as (vertices (n, 3) in metres, faces (m, 3)).
#[pyfunction]
#[pyo3(signature = (path, mesh_unit = "1m"))]
pub fn read_mesh<'py>(
    py: Python<'py>,
    path: PathBuf,
    mesh_unit: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let unit = grainbreak_volume::units::parse_length_m(mesh_unit).map_err(|e| {
        crate::errors::InvalidParameter::new_err(format!("mesh_unit `{mesh_unit}`: {e}"))
    })?;
    let m = detach(py, None, || {
        let m = grainbreak_morph::read_closed_mesh(&path).map_err(|e| {
            Failure::Compute(
                anyhow::Error::new(e).context(format!("{}: cannot use this mesh", path.display())),
            )
        })?;
        Ok(m.scaled(unit))
    })?;
    arrays::mesh_out(py, &m)
}

/// The synthetic micro-CT sand of `grainbreak phantom` in memory: grey (u16), labels (u32,
/// exact truth), spacing, the grains' exact geometry (columns) and the summary.
#[pyfunction]
#[pyo3(signature = (**options))]
pub fn phantom<'py>(
    py: Python<'py>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kw = options::pairs(options)?;
    let args: PhantomArgs = options::parse("phantom", &[], &kw, &[]).map_err(|e| e.into_pyerr())?;
    let p = args.params().map_err(|e| Failure::Param(e).into_pyerr())?;
    let ph = detach(py, None, || {
        grainbreak_volume::phantom::generate(&p).map_err(|e| Failure::Compute(e.into()))
    })?;
    let d = PyDict::new(py);
    let sp = ph.grey.spacing_m();
    let shape = ph.grey.shape();
    d.set_item("grains", columns(py, &ph.grains)?)?;
    let summary = serde_json::json!({
        "n_grains": ph.grains.len(),
        "n_contacts": ph.n_contacts,
        "size_scale": ph.size_scale,
        "seed": p.seed,
    });
    d.set_item("summary", json_to_py(py, &summary)?)?;
    d.set_item("spacing_m", (sp[0], sp[1], sp[2]))?;
    d.set_item("grey", volume_out(py, shape, ph.grey.into_vec())?)?;
    d.set_item("labels", volume_out(py, shape, ph.labels.into_vec())?)?;
    Ok(d)
}
