//! A whole study from a study.toml path or a dict of the same sections.

use crate::errors::{detach, param, Failure, Progress};
use crate::tables::json_to_py;
use grainbreak_study::config::StudyConfig;
use grainbreak_study::runner::{run_study_observed, RunOptions};
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

/// Run a study into `out`; returns the outcome (counts, Weibull fits, report path).
#[pyfunction]
#[pyo3(signature = (config, out, *, resume = false, quiet = true, threads = None, progress = None))]
pub fn study<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    out: PathBuf,
    resume: bool,
    quiet: bool,
    threads: Option<usize>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (cfg, text) = if config.is_none() {
        (StudyConfig::default(), String::new())
    } else if let Ok(path) = config.extract::<PathBuf>() {
        let text = std::fs::read_to_string(&path).map_err(|e| {
            crate::errors::InvalidInput::new_err(format!("reading {}: {e}", path.display()))
        })?;
        let cfg = StudyConfig::from_toml(&text)
            .map_err(|e| param(format!("in {}: {e}", path.display())).into_pyerr())?;
        (cfg, text)
    } else {
        // A dict of sections, as study.toml: {"select": {"d_min_mm": 1.0}, "crush": {...}}.
        let js: String = py
            .import("json")?
            .call_method1("dumps", (config,))
            .map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err(
                    "config: a path to a study.toml or a dict of its sections",
                )
            })?
            .extract()?;
        let v: serde_json::Value = serde_json::from_str(&js).map_err(|e| param(e).into_pyerr())?;
        let cfg: StudyConfig = serde_json::from_value(v)
            .map_err(|e| param(format!("configuration: {e}")).into_pyerr())?;
        let text = toml::to_string(&cfg).map_err(|e| param(e).into_pyerr())?;
        let cfg = StudyConfig::from_toml(&text).map_err(|e| param(e).into_pyerr())?;
        (cfg, text)
    };
    let pr = Arc::new(Progress::new(progress));
    let observer_pr = Arc::clone(&pr);
    let observer: grainbreak_study::runner::Observer =
        Arc::new(move |stage: &str, f: Option<f64>| observer_pr.tell(stage, f));
    let opts = RunOptions {
        out: out.clone(),
        resume,
        quiet,
        ..Default::default()
    };
    let o = detach(py, Some(&pr), || {
        crate::in_pool(threads, || {
            run_study_observed(&cfg, &text, &opts, Some(observer)).map_err(|e| match e {
                grainbreak_study::runner::StudyError::Interrupted(_) => Failure::Stopped,
                grainbreak_study::runner::StudyError::Config(c) => Failure::Param(c.into()),
                e => Failure::Compute(e.into()),
            })
        })
    })?;
    let r = &o.results;
    let v = serde_json::json!({
        "out": out,
        "n_grains": r.grains.len(),
        "n_selected": r.grains.iter().filter(|g| g.selected).count(),
        "n_crushed": o.n_crushed,
        "n_resumed": o.n_resumed,
        "n_failed": o.n_failed,
        "n_fragments": r.fragments.len(),
        "weibull": r.weibull,
        "wall_s": o.wall_s,
        "report": o.report,
    });
    json_to_py(py, &v)
}
