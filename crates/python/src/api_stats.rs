//! Weibull fits and regressions, with the command line's options.

use crate::arrays;
use crate::errors::{detach, param, Failure};
use crate::options;
use crate::tables::json_to_py;
use grainbreak::cmd::weibull as weibull_cmd;
use grainbreak_stats::{fit_model, Model};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub const WEIBULL_REFUSED: &[(&str, &str)] = &[
    ("json", "the fit is returned"),
    ("column", "pass the strengths as an array"),
    (
        "curves",
        "fit the strengths you computed; lab curves go through the CLI or study",
    ),
    ("drop_fraction", "lab curves go through the CLI or study"),
];

/// The Weibull fit of `grainbreak weibull --json` (m, sigma0, intervals, points).
#[pyfunction]
#[pyo3(signature = (strengths, **options))]
pub fn weibull<'py>(
    py: Python<'py>,
    strengths: &Bound<'py, PyAny>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let values = arrays::values_1d("strengths", strengths)?;
    let kw = options::pairs(options)?;
    let a: weibull_cmd::Args = options::parse("weibull", &["<array>"], &kw, WEIBULL_REFUSED)
        .map_err(|e| e.into_pyerr())?;
    let v = detach(py, None, || Ok(weibull_cmd::fit_json(&a, &values)?.1))?;
    json_to_py(py, &v)
}

/// y = f(x) by `model` (the names of `grainbreak fit --model`): one fit's dict, or for
/// "all" a dict of model name to fit (or to {"error": why}).
#[pyfunction]
#[pyo3(signature = (x, y, model = "all"))]
pub fn fit<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    model: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let x = arrays::values_1d("x", x)?;
    let y = arrays::values_1d("y", y)?;
    let models: Vec<Model> = if model.eq_ignore_ascii_case("all") {
        Model::ALL.to_vec()
    } else {
        vec![model
            .parse::<Model>()
            .map_err(|e| param(format!("model: {e} (or all)")).into_pyerr())?]
    };
    let single = models.len() == 1;
    let v = detach(py, None, || {
        if x.len() != y.len() {
            return Err(Failure::Compute(anyhow::anyhow!(
                "x and y differ in length ({} and {})",
                x.len(),
                y.len()
            )));
        }
        let mut o = serde_json::Map::new();
        for m in models {
            let r = fit_model(m, &x, &y);
            if single {
                let f = r.map_err(|e| Failure::Compute(e.into()))?;
                return serde_json::to_value(f).map_err(|e| Failure::Compute(e.into()));
            }
            let v = match r {
                Ok(f) => serde_json::to_value(f).map_err(|e| Failure::Compute(e.into()))?,
                Err(e) => serde_json::json!({ "error": e.to_string() }),
            };
            o.insert(m.name().to_string(), v);
        }
        Ok(serde_json::Value::Object(o))
    })?;
    json_to_py(py, &v)
}
