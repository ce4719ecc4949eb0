//! The crates' errors as ordinary Python exceptions, and the guard that keeps Rust panics
//! from reaching the interpreter.
//!
//! Messages are the errors' own `Display` text (what the CLI prints as the cause); the
//! exception type follows the variant: bad arguments and malformed files are `ValueError`,
//! a missing file is `FileNotFoundError`, other I/O is `OSError`, a stop request is
//! `KeyboardInterrupt`, everything else `RuntimeError`. A Python exception raised inside a
//! Python policy travels through `mpn_eval` as [`EvalError::Policy`] and comes back out as
//! itself.

use std::panic::{catch_unwind, AssertUnwindSafe};

use mpn_data::DataError;
use mpn_dmp::DmpError;
use mpn_eval::EvalError;
use mpn_sim::SimError;
use mpn_train::TrainError;
use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::PyErr;

/// A Python exception carried through a Rust error chain (the `source` of
/// [`EvalError::Policy`]), so that it can be re-raised unchanged.
#[derive(Debug)]
pub struct PythonError(pub PyErr);

impl std::fmt::Display for PythonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl std::error::Error for PythonError {}

fn io_error(e: &std::io::Error, message: String) -> PyErr {
    match e.kind() {
        std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
        _ => PyOSError::new_err(message),
    }
}

/// `mpn_sim` errors: arguments are `ValueError`, a finished episode `RuntimeError`.
pub fn sim(e: SimError) -> PyErr {
    let message = e.to_string();
    match e {
        SimError::UrdfIo { source, .. } => io_error(&source, message),
        SimError::InvalidArgument { .. }
        | SimError::UrdfParse { .. }
        | SimError::UrdfElement { .. }
        | SimError::SceneSampling { .. }
        | SimError::NoSolvableScene { .. }
        | SimError::IkFailed { .. }
        | SimError::Discontinuous { .. } => PyValueError::new_err(message),
        _ => PyRuntimeError::new_err(message),
    }
}

/// `mpn_data` errors: a missing file is `FileNotFoundError`, a corrupt or malformed one
/// `ValueError`.
pub fn data(e: DataError) -> PyErr {
    let message = e.to_string();
    match e {
        DataError::Io { source, .. } => io_error(&source, message),
        DataError::Format { .. }
        | DataError::Corrupt { .. }
        | DataError::InvalidArgument { .. } => PyValueError::new_err(message),
        DataError::Interrupted { .. } => PyKeyboardInterrupt::new_err(message),
        DataError::Sim(e) => sim(e),
        _ => PyRuntimeError::new_err(message),
    }
}

/// `mpn_eval` errors; a policy's own Python exception is re-raised as itself.
pub fn eval(e: EvalError) -> PyErr {
    let message = e.to_string();
    match e {
        EvalError::Io { source, .. } => io_error(&source, message),
        EvalError::InvalidArgument { .. } => PyValueError::new_err(message),
        EvalError::Interrupted { .. } => PyKeyboardInterrupt::new_err(message),
        EvalError::Policy(source) => match source.downcast::<PythonError>() {
            Ok(py) => py.0,
            Err(other) => match other.downcast::<TrainError>() {
                Ok(t) => train(*t),
                Err(other) => PyRuntimeError::new_err(format!("policy: {other}")),
            },
        },
        EvalError::Sim(e) => sim(e),
        EvalError::Data(e) => data(e),
        _ => PyRuntimeError::new_err(message),
    }
}

/// `mpn_dmp` errors: shapes, dtypes, configs and non-finite inputs are `ValueError`.
pub fn dmp(e: DmpError) -> PyErr {
    let message = e.to_string();
    match e {
        DmpError::Candle(_) => PyRuntimeError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

/// `mpn_train` errors (loading a checkpoint, running the network).
pub fn train(e: TrainError) -> PyErr {
    let message = e.to_string();
    match e {
        TrainError::Io { source, .. } => io_error(&source, message),
        TrainError::Format { .. }
        | TrainError::Corrupt { .. }
        | TrainError::InvalidArgument { .. } => PyValueError::new_err(message),
        TrainError::Sim(e) => sim(e),
        TrainError::Data(e) => data(e),
        TrainError::Eval(e) => eval(e),
        TrainError::Dmp(e) => dmp(e),
        TrainError::Lang(_) | TrainError::Vision(_) => PyValueError::new_err(message),
        _ => PyRuntimeError::new_err(message),
    }
}

/// A `ValueError` naming the argument, worded like the crates' `InvalidArgument`.
pub fn invalid(what: &str, message: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("invalid `{what}`: {message}"))
}

/// The text of a panic payload.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".to_string()
    }
}

/// Runs `f`, turning a Rust panic into a `RuntimeError` (pyo3 would raise its
/// `PanicException`, a `BaseException` that `except Exception` does not catch).
pub fn guard<T>(f: impl FnOnce() -> pyo3::PyResult<T>) -> pyo3::PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(PyRuntimeError::new_err(format!(
            "internal error in mpn (a bug; please report it): {}",
            panic_message(payload.as_ref())
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pyo3::exceptions::PyFileNotFoundError;
    use pyo3::Python;

    #[test]
    fn panics_become_runtime_errors_and_variants_keep_their_kind() {
        Python::initialize();
        Python::attach(|py| {
            let e = guard(|| -> pyo3::PyResult<()> { panic!("boom {}", 7) }).unwrap_err();
            assert!(e.is_instance_of::<PyRuntimeError>(py));
            assert!(e.to_string().contains("boom 7"));
            let missing = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
            let e = data(DataError::io("/nowhere/manifest.json", missing));
            assert!(e.is_instance_of::<PyFileNotFoundError>(py));
            assert!(e.to_string().contains("/nowhere/manifest.json: gone"));
            let e = eval(EvalError::InvalidArgument {
                what: "episodes",
                message: "must be at least 1".into(),
            });
            assert!(e.is_instance_of::<PyValueError>(py));
            assert!(e
                .to_string()
                .contains("invalid `episodes`: must be at least 1"));
            // A Python exception that travelled through mpn_eval comes back as itself.
            let original = pyo3::exceptions::PyKeyError::new_err("k");
            let e = eval(EvalError::policy(PythonError(original)));
            assert!(e.is_instance_of::<pyo3::exceptions::PyKeyError>(py));
        });
    }
}
