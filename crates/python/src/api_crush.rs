//! The numerical crushing test of one grain.

use crate::arrays;
use crate::errors::{detach, param, Failure, Progress};
use crate::options;
use crate::tables::{columns, json_to_py};
use grainbreak::cmd::crush as crush_cmd;
use grainbreak_dem::geometry::pose::{check_grain_size, scale_to_d_eq};
use grainbreak_dem::output::fragment_rows;
use grainbreak_dem::Params;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

pub const CRUSH_REFUSED: &[(&str, &str)] = &[
    ("out", "the results are returned (CrushResult)"),
    ("json", "the summary is returned"),
    (
        "label",
        "mesh a label first: grainbreak.mesh(labels, label, spacing_m)",
    ),
    (
        "check_rate",
        "crush again with half platen_velocity_m_s and compare",
    ),
    (
        "smooth",
        "mesh a label first: grainbreak.mesh(labels, label, spacing_m, smooth=...)",
    ),
    ("shape", "the grain is given as vertices and faces"),
    ("dtype", "the grain is given as vertices and faces"),
    ("endian", "the grain is given as vertices and faces"),
    ("header_bytes", "the grain is given as vertices and faces"),
    (
        "voxel_size",
        "the grain is given as vertices and faces, in metres",
    ),
];

/// Python keywords as a JSON object for `Params` (study.toml's `[crush]` names).
fn params_json(kw: &[(String, Bound<'_, PyAny>)]) -> PyResult<serde_json::Value> {
    let py_json = kw
        .first()
        .map(|(_, v)| v.py())
        .map(|py| py.import("json"))
        .transpose()?;
    let mut o = serde_json::Map::new();
    for (k, v) in kw {
        let text: String = py_json
            .as_ref()
            .expect("set when there are keywords")
            .call_method1("dumps", (v,))?
            .extract()?;
        let val: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| crate::errors::InvalidParameter::new_err(format!("`{k}`: {e}")))?;
        o.insert(k.clone(), val);
    }
    Ok(serde_json::Value::Object(o))
}

/// Crush one grain: summary dict, force-displacement and bond-break columns, fragments
/// (strict and loose) as columns, and fragment surfaces as (vertices, faces) pairs.
#[pyfunction]
#[pyo3(signature = (vertices, faces, *, progress = None, **options))]
pub fn crush<'py>(
    py: Python<'py>,
    vertices: &Bound<'py, PyAny>,
    faces: &Bound<'py, PyAny>,
    progress: Option<Py<PyAny>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kw = options::pairs(options)?;
    // The command line's own options (blocks, seed, section, scale_to_d, ...) go through its
    // Args; every other keyword is a crusher parameter under its study.toml name.
    let cmd = <crush_cmd::Args as clap::Args>::augment_args(clap::Command::new("crush"));
    let cli_names: Vec<String> = cmd
        .get_arguments()
        .filter_map(|a| a.get_long().map(|l| l.replace('-', "_")))
        .collect();
    let (cli_kw, param_kw): (Vec<_>, Vec<_>) =
        kw.into_iter().partition(|(k, _)| cli_names.contains(k));
    let a: crush_cmd::Args = options::parse(
        "crush",
        &["<mesh>", "--out", "<results>"],
        &cli_kw,
        CRUSH_REFUSED,
    )
    .map_err(|e| e.into_pyerr())?;
    let mut base = match &a.config {
        Some(path) => {
            let t = std::fs::read_to_string(path).map_err(|e| {
                crate::errors::InvalidInput::new_err(format!("reading {}: {e}", path.display()))
            })?;
            let v: toml::Value = toml::from_str(&t).map_err(|e| {
                crate::errors::InvalidParameter::new_err(format!("{}: {e}", path.display()))
            })?;
            serde_json::to_value(v).map_err(|e| param(e).into_pyerr())?
        }
        None => serde_json::json!({}),
    };
    if let (Some(b), serde_json::Value::Object(o)) = (base.as_object_mut(), params_json(&param_kw)?)
    {
        b.extend(o);
    }
    let p: Params = serde_json::from_value(base).map_err(|e| {
        param(format!(
            "crusher parameters: {e} (names as in study.toml's [crush] section)"
        ))
        .into_pyerr()
    })?;
    let p = crush_cmd::params_from(p, &a).map_err(|e| Failure::Param(e).into_pyerr())?;
    let unit = grainbreak_volume::units::parse_length_m(&a.mesh_unit)
        .map_err(|e| param(format!("mesh_unit `{}`: {e}", a.mesh_unit)).into_pyerr())?;
    let scale = a
        .scale_to_d
        .as_deref()
        .map(grainbreak_volume::units::parse_length_m)
        .transpose()
        .map_err(|e| param(format!("scale_to_d: {e}")).into_pyerr())?;
    let mesh = arrays::mesh_in(vertices, faces)?.scaled(unit);
    let pr = Progress::new(progress);
    let threads = a.threads;
    let run = detach(py, Some(&pr), || {
        crate::in_pool(threads, || {
            let mesh = match scale {
                Some(d) => scale_to_d_eq(&mesh, d).map_err(|e| Failure::Compute(e.into()))?,
                None => mesh,
            };
            check_grain_size(&mesh).map_err(|e| Failure::Compute(e.into()))?;
            let c = grainbreak_dem::crush::prepare(&mesh, &p)
                .map_err(|e| Failure::Compute(e.into()))?;
            let max_closure = c.p.max_closure_ratio;
            grainbreak_dem::crush::run_until(c, |r| {
                pr.tell(
                    "crush",
                    Some((r.closure_ratio / max_closure).clamp(0.0, 1.0)),
                )
            })
            .map_err(|e| Failure::Compute(e.into()))
        })
    })?;
    let (c, out) = (&run.crusher, &run.outcome);
    let d = PyDict::new(py);
    let summary = serde_json::to_value(&out.summary).map_err(|e| param(e).into_pyerr())?;
    d.set_item("summary", json_to_py(py, &summary)?)?;
    d.set_item("curve", columns(py, &c.recorder.rows)?)?;
    d.set_item("breaks", columns(py, &c.recorder.breaks)?)?;
    d.set_item("fragments", columns(py, &fragment_rows(&out.fragments))?)?;
    d.set_item(
        "fragments_loose",
        columns(py, &fragment_rows(&out.fragments_loose))?,
    )?;
    let meshes: Vec<Bound<'py, PyAny>> = out
        .fragments
        .iter()
        .map(|f| arrays::mesh_out(py, &f.surface))
        .collect::<PyResult<_>>()?;
    d.set_item("fragment_meshes", PyList::new(py, meshes)?)?;
    Ok(d)
}
