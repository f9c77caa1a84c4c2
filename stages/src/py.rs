//! Embedded Python: one interpreter per process, the project's helper modules, and the byte
//! exchange used to pass arrays without depending on a numpy binding crate.
//!
//! Which site-packages folder holds the pinned packages is decided by the caller (the pipeline
//! finds the project's virtual environment) through [`configure`].

use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyModule};
use std::ffi::{CStr, CString};
use std::path::PathBuf;
use std::sync::OnceLock;

static SITE_PACKAGES: OnceLock<Option<PathBuf>> = OnceLock::new();

/// Record the site-packages folder to add to `sys.path`. Call before the first Python use.
pub fn configure(site_packages: Option<PathBuf>) {
    let _ = SITE_PACKAGES.set(site_packages);
}

/// Run `f` with the interpreter attached and our helper module imported.
pub fn with_helpers<R>(f: impl for<'py> FnOnce(Python<'py>, &Bound<'py, PyModule>) -> PyResult<R>) -> Result<R, PythonError> {
    Python::attach(|py| {
        let module = helpers(py).map_err(|e| describe(py, e))?;
        f(py, &module).map_err(|e| describe(py, e))
    })
}

fn helpers(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    static MODULE: OnceLock<Py<PyModule>> = OnceLock::new();
    module(py, &MODULE, include_str!("py/meshops.py"), c"contactforge_meshops")
}

/// Compile `source` as the module `name` on first use and keep it in `slot`. The first call of
/// all also puts the configured site-packages on `sys.path`.
pub fn module<'py>(py: Python<'py>, slot: &OnceLock<Py<PyModule>>, source: &str, name: &CStr) -> PyResult<Bound<'py, PyModule>> {
    if let Some(m) = slot.get() {
        return Ok(m.bind(py).clone());
    }
    static SITE_ADDED: OnceLock<()> = OnceLock::new();
    if SITE_ADDED.get().is_none() {
        if let Some(Some(dir)) = SITE_PACKAGES.get() {
            py.import("site")?.call_method1("addsitedir", (dir.to_string_lossy().into_owned(),))?;
        }
        let _ = SITE_ADDED.set(());
    }
    let code = CString::new(source).expect("no NUL in helper source");
    let m = PyModule::from_code(py, &code, name, name)?;
    Ok(slot.get_or_init(|| m.unbind()).bind(py).clone())
}

/// A Python exception as one line: its type, its message, and a hint when packages are missing.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{kind}: {text}{hint}")]
pub struct PythonError {
    /// The exception's type name.
    pub kind: String,
    /// Its message.
    pub text: String,
    hint: &'static str,
}

/// Turn a Python exception into a one-line reason, with a hint when packages are missing.
pub fn describe(py: Python<'_>, err: PyErr) -> PythonError {
    // One line: users read this in the console and the run manifest.
    let text = err.value(py).to_string().lines().next().unwrap_or("").to_string();
    let kind = err.get_type(py).name().map(|n| n.to_string()).unwrap_or_default();
    let hint = if kind == "ModuleNotFoundError" { " (install the pinned Python packages: scripts/setup.sh)" } else { "" };
    PythonError { kind, text, hint }
}

/// Python bytes of `data`.
pub fn bytes<'py>(py: Python<'py>, data: &[u8]) -> Bound<'py, PyBytes> {
    PyBytes::new(py, data)
}
