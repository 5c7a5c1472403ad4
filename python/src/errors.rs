//! `cloudloop.Error` (a `ValueError`) and `cloudloop.FileError` (an `Error` and an `OSError`),
//! and the mapping of Rust errors onto them.

use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

create_exception!(
    cloudloop,
    Error,
    PyValueError,
    "Any cloudloop failure: a bad input, a corrupt or damaged package, a package changed on disk. \
     The message names the file."
);

static FILE_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();

/// Add `Error` and `FileError` to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("Error", py.get_type::<Error>())?;
    // class FileError(Error, OSError): created with type(), since a Rust-defined exception has
    // one base.
    let bases = PyTuple::new(
        py,
        [
            py.get_type::<Error>().into_any(),
            py.get_type::<PyOSError>().into_any(),
        ],
    )?;
    let dict = PyDict::new(py);
    dict.set_item("__module__", "cloudloop")?;
    dict.set_item(
        "__doc__",
        "The operating system refused an operation on a file (missing, unreadable, a disk \
         error): both a cloudloop.Error and an OSError (errno set where known).",
    )?;
    let ty = py
        .import("builtins")?
        .getattr("type")?
        .call1(("FileError", bases, dict))?
        .cast_into::<PyType>()?;
    m.add("FileError", &ty)?;
    let _ = FILE_ERROR.set(py, ty.unbind());
    Ok(())
}

/// A `cloudloop.Error` with `message`.
pub(crate) fn error(_py: Python<'_>, message: impl Into<String>) -> PyErr {
    Error::new_err(message.into())
}

/// `e` as a `FileError` when an I/O error is in its source chain, else as an `Error`; the
/// message is `e`'s (it names the file).
pub(crate) fn to_py(py: Python<'_>, e: &(dyn std::error::Error + 'static)) -> PyErr {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cause {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            if let Some(ty) = FILE_ERROR.get(py) {
                let err = PyErr::from_type(ty.bind(py).clone(), (e.to_string(),));
                if let Some(code) = io.raw_os_error() {
                    let _ = err.value(py).setattr("errno", code);
                }
                return err;
            }
        }
        cause = c.source();
    }
    error(py, e.to_string())
}
