//! How a failure in Rust reaches Python: every error is a `GrainbreakError` subclass carrying the
//! CLI's message; a panic never escapes as `PanicException`; Ctrl-C is `KeyboardInterrupt`.

use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;
use std::panic::AssertUnwindSafe;
use std::sync::Mutex;

pyo3::create_exception!(
    grainbreak,
    GrainbreakError,
    PyException,
    "Base class of every error grainbreak raises; the message is the command line's."
);
pyo3::create_exception!(
    grainbreak,
    InvalidInput,
    GrainbreakError,
    "The data cannot be used: unreadable or malformed file, empty volume, open mesh, NaN ..."
);
pyo3::create_exception!(
    grainbreak,
    InvalidParameter,
    GrainbreakError,
    "An option is unknown, malformed or out of its range."
);

/// Why a call failed, decided where the failure is known (parsing options is a parameter
/// failure whatever its message; a computation's failure is classified by its error types).
pub enum Failure {
    Param(anyhow::Error),
    Compute(anyhow::Error),
    Py(PyErr),
    /// The progress callback stopped the call (Ctrl-C or an exception it raised).
    Stopped,
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Compute(e)
    }
}

impl From<PyErr> for Failure {
    fn from(e: PyErr) -> Self {
        Failure::Py(e)
    }
}

pub type Result<T> = std::result::Result<T, Failure>;

/// A parameter failure from anything printable.
pub fn param(msg: impl std::fmt::Display) -> Failure {
    Failure::Param(anyhow::anyhow!("{msg}"))
}

enum Kind {
    Param,
    Input,
    Run,
    Interrupted,
}

/// The class of a computation's error, from the first cause whose type says it.
fn classify(e: &anyhow::Error) -> Kind {
    use grainbreak_dem::DemError as D;
    use grainbreak_morph::MorphError as M;
    use grainbreak_segment::SegmentError as S;
    use grainbreak_stats::StatsError as St;
    use grainbreak_volume::VolumeError as V;
    let mut study = false;
    for c in e.chain() {
        if let Some(d) = c.downcast_ref::<D>() {
            match d {
                D::InvalidParameter { .. } | D::Config(_) => return Kind::Param,
                D::Geometry(_) | D::Io { .. } => return Kind::Input,
                D::Interrupted { .. } => return Kind::Interrupted,
                _ => return Kind::Run,
            }
        }
        if let Some(s) = c.downcast_ref::<S>() {
            return match s {
                S::InvalidParameter { .. } | S::BadSpacing(_) => Kind::Param,
                _ => Kind::Input,
            };
        }
        if let Some(m) = c.downcast_ref::<M>() {
            return match m {
                M::InvalidParameter { .. } | M::BadSpacing(_) => Kind::Param,
                _ => Kind::Input,
            };
        }
        if let Some(s) = c.downcast_ref::<St>() {
            return match s {
                St::InvalidParameter { .. } => Kind::Param,
                St::NoConvergence { .. } => Kind::Run,
                _ => Kind::Input,
            };
        }
        if let Some(v) = c.downcast_ref::<V>() {
            return match v {
                V::InvalidParameter { .. } => Kind::Param,
                _ => Kind::Input,
            };
        }
        if c.downcast_ref::<grainbreak_study::config::ConfigError>()
            .is_some()
            || c.downcast_ref::<clap::Error>().is_some()
        {
            return Kind::Param;
        }
        if c.downcast_ref::<std::io::Error>().is_some() {
            return Kind::Input;
        }
        if c.downcast_ref::<grainbreak_study::StudyError>().is_some() {
            // A failed stage carries the crate's error as its source: classify by that when a
            // later cause says more; a stage failing on the study's own check is a run error.
            study = true;
        }
    }
    if study {
        return Kind::Run;
    }
    // What is left are the command line's own checks of the data (`no grains`, shapes that
    // differ, too few values): input errors.
    Kind::Input
}

impl Failure {
    pub fn into_pyerr(self) -> PyErr {
        match self {
            Failure::Param(e) => InvalidParameter::new_err(format!("{e:#}")),
            Failure::Py(e) => e,
            Failure::Stopped => PyKeyboardInterrupt::new_err("interrupted"),
            Failure::Compute(e) => {
                let msg = format!("{e:#}");
                match classify(&e) {
                    Kind::Param => InvalidParameter::new_err(msg),
                    Kind::Input => InvalidInput::new_err(msg),
                    Kind::Run => GrainbreakError::new_err(msg),
                    Kind::Interrupted => PyKeyboardInterrupt::new_err(msg),
                }
            }
        }
    }
}

/// The panic payload that a progress callback uses to leave a computation whose callback
/// cannot return a stop request (segmentation steps, measurement ticks). `resume_unwind`
/// does not run the panic hook, so nothing is printed.
struct Stop;

/// Progress reporting and Ctrl-C for a call running without the GIL: `tell` answers whether
/// to go on (no once a Ctrl-C was seen by [`detach`] or the callback raised) and calls the
/// user's callback (stage name, fraction done or None) with the GIL. The first exception is
/// kept and raised when the call returns.
pub struct Progress {
    callback: Option<Py<PyAny>>,
    error: Mutex<Option<PyErr>>,
}

impl Progress {
    pub fn new(callback: Option<Py<PyAny>>) -> Self {
        Progress {
            callback,
            error: Mutex::new(None),
        }
    }

    pub fn tell(&self, stage: &str, fraction: Option<f64>) -> bool {
        if self.error.lock().map(|e| e.is_some()).unwrap_or(true) {
            return false;
        }
        let r = Python::attach(|py| -> PyResult<()> {
            if let Some(cb) = &self.callback {
                cb.call1(py, (stage, fraction))?;
            }
            Ok(())
        });
        match r {
            Ok(()) => true,
            Err(e) => {
                if let Ok(mut slot) = self.error.lock() {
                    slot.get_or_insert(e);
                }
                false
            }
        }
    }

    /// [`Progress::tell`] for callers that cannot return a stop request: leaves the
    /// computation by unwinding (caught by [`detach`]).
    pub fn tell_or_unwind(&self, stage: &str, fraction: Option<f64>) {
        if !self.tell(stage, fraction) {
            std::panic::resume_unwind(Box::new(Stop));
        }
    }

    /// Stop at the next progress point with `e` (a KeyboardInterrupt seen by [`detach`]).
    fn stop_with(&self, e: PyErr) {
        if let Ok(mut slot) = self.error.lock() {
            slot.get_or_insert(e);
        }
    }

    fn take_error(&self) -> Option<PyErr> {
        self.error.lock().ok().and_then(|mut e| e.take())
    }
}

/// Run `f` without the GIL (other Python threads go on), turning its failure, a stop asked by
/// `progress`, or a panic into the Python exception it stands for.
///
/// The work runs on a thread of its own while the calling thread waits without the GIL and
/// checks for signals every 50 ms: Python runs signal handlers only on its main thread, so a
/// Ctrl-C is seen here and handed to `progress`, which stops the work at its next progress
/// point (without `progress`, the work finishes and the KeyboardInterrupt is raised then).
pub fn detach<T: Send>(
    py: Python<'_>,
    progress: Option<&Progress>,
    f: impl FnOnce() -> Result<T> + Send,
) -> PyResult<T> {
    let mut signal: Option<PyErr> = None;
    let r = std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::channel();
        // Locked only by this thread; the mutex makes the receiver shareable with `detach`.
        let rx = Mutex::new(rx);
        let worker = s.spawn(move || {
            let r = std::panic::catch_unwind(AssertUnwindSafe(f));
            let _ = tx.send(());
            r
        });
        loop {
            let done = py.detach(|| {
                let rx = rx.lock().expect("only this thread locks it");
                !matches!(
                    rx.recv_timeout(std::time::Duration::from_millis(50)),
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout)
                )
            });
            if done {
                break;
            }
            if let Err(e) = py.check_signals() {
                match progress {
                    Some(p) => p.stop_with(e),
                    None => {
                        signal.get_or_insert(e);
                    }
                }
            }
        }
        // The worker catches its own panics, so joining it cannot fail.
        worker.join().unwrap_or_else(Err)
    });
    if let Some(e) = signal {
        return Err(e);
    }
    let stopped = |fallback: PyErr| progress.and_then(|p| p.take_error()).unwrap_or(fallback);
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(Failure::Stopped)) => Err(stopped(Failure::Stopped.into_pyerr())),
        Ok(Err(e)) => {
            let err = e.into_pyerr();
            // A crush stopped by its callback reports `Interrupted`; the callback's own
            // exception is the one to raise.
            if err.is_instance_of::<PyKeyboardInterrupt>(py) {
                Err(stopped(err))
            } else {
                Err(err)
            }
        }
        Err(payload) => {
            if payload.is::<Stop>() {
                return Err(stopped(Failure::Stopped.into_pyerr()));
            }
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(GrainbreakError::new_err(format!(
                "internal error (a bug in grainbreak, please report it): {msg}"
            )))
        }
    }
}
