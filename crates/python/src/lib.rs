//! `grainbreak._native`: the Rust side of the Python package `grainbreak` (see
//! `python/grainbreak/__init__.py` for the documented functions). Each function parses its
//! keywords with the command line's own `Args` (`options.rs`), copies the arrays in once
//! (`arrays.rs`), releases the GIL for the computation, and maps failures to the package's
//! exceptions (`errors.rs`).

mod api_crush;
mod api_measure;
mod api_segment;
mod api_stats;
mod api_study;
mod api_volume;
mod arrays;
mod errors;
mod options;
mod tables;

use pyo3::prelude::*;

/// Run `f` in a pool of `threads` workers (all cores when `None`), as the CLI's `--threads`;
/// results do not depend on the number.
pub(crate) fn in_pool<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> errors::Result<T> + Send,
) -> errors::Result<T> {
    // Always a pool of our own: the per-step parallel loops of a crush then run on its
    // workers, not handed over from the caller's thread each time (the CLI does the same).
    let t = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    grainbreak::cmd::common::check_threads(t).map_err(errors::Failure::Param)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(t)
        .build()
        .map_err(|e| errors::Failure::Compute(anyhow::anyhow!("starting worker threads: {e}")))?;
    pool.install(f)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("GrainbreakError", py.get_type::<errors::GrainbreakError>())?;
    m.add("InvalidInput", py.get_type::<errors::InvalidInput>())?;
    m.add(
        "InvalidParameter",
        py.get_type::<errors::InvalidParameter>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(api_volume::read_volume, m)?)?;
    m.add_function(wrap_pyfunction!(api_volume::write_volume, m)?)?;
    m.add_function(wrap_pyfunction!(api_volume::phantom, m)?)?;
    m.add_function(wrap_pyfunction!(api_volume::read_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(api_segment::segment, m)?)?;
    m.add_function(wrap_pyfunction!(api_segment::score, m)?)?;
    m.add_function(wrap_pyfunction!(api_measure::measure, m)?)?;
    m.add_function(wrap_pyfunction!(api_measure::fractal, m)?)?;
    m.add_function(wrap_pyfunction!(api_measure::mesh, m)?)?;
    m.add_function(wrap_pyfunction!(api_crush::crush, m)?)?;
    m.add_function(wrap_pyfunction!(api_stats::weibull, m)?)?;
    m.add_function(wrap_pyfunction!(api_stats::fit, m)?)?;
    m.add_function(wrap_pyfunction!(api_study::study, m)?)?;
    m.add_function(wrap_pyfunction!(options_help, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    Ok(())
}

/// The keywords a function takes, with defaults and help: the command line's own text.
#[pyfunction]
fn options_help(function: &str) -> PyResult<String> {
    use grainbreak::cmd;
    Ok(match function {
        "segment" => options::help::<cmd::segment::Args>(api_segment::SEGMENT_REFUSED),
        "measure" => options::help::<cmd::measure::Args>(api_measure::MEASURE_REFUSED),
        "fractal" => options::help::<cmd::fractal::Args>(api_measure::FRACTAL_REFUSED),
        "crush" => options::help::<cmd::crush::Args>(api_crush::CRUSH_REFUSED),
        "weibull" => options::help::<cmd::weibull::Args>(api_stats::WEIBULL_REFUSED),
        "phantom" => options::help::<cmd::phantom::PhantomArgs>(&[]),
        "score" => options::help::<cmd::score::Args>(api_segment::SCORE_REFUSED),
        "read_volume" => options::help::<cmd::common::InputArgs>(&[]),
        other => {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "no options table for `{other}`"
            )))
        }
    })
}

/// Panics inside the boundary guard, for the test suite: a Rust panic must reach Python as
/// `GrainbreakError`, never as `PanicException`.
#[pyfunction]
fn _panic_for_test(py: Python<'_>) -> PyResult<()> {
    errors::detach(py, None, || -> errors::Result<()> {
        panic!("deliberate panic of the test suite")
    })
}
