//! Embedded Python: one interpreter per process, the project's helper modules, and the byte
//! exchange used to pass arrays without depending on a numpy binding crate.
//!
//! Which site-packages folder holds the pinned packages is decided by the caller (the pipeline
//! finds the project's virtual environment) through [`configure`].

use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyModule};
use std::ffi::CString;
use std::path::PathBuf;
use std::sync::OnceLock;

static SITE_PACKAGES: OnceLock<Option<PathBuf>> = OnceLock::new();

/// Record the site-packages folder to add to `sys.path`. Call before the first Python use.
pub fn configure(site_packages: Option<PathBuf>) {
    let _ = SITE_PACKAGES.set(site_packages);
}

/// Run `f` with the interpreter attached and our helper module imported.
pub fn with_helpers<R>(f: impl for<'py> FnOnce(Python<'py>, &Bound<'py, PyModule>) -> PyResult<R>) -> anyhow::Result<R> {
    Python::attach(|py| {
        let module = helpers(py).map_err(|e| describe(py, e))?;
        f(py, module.bind(py)).map_err(|e| describe(py, e))
    })
}

fn helpers(py: Python<'_>) -> PyResult<&Py<PyModule>> {
    static MODULE: OnceLock<Py<PyModule>> = OnceLock::new();
    if let Some(m) = MODULE.get() {
        return Ok(m);
    }
    if let Some(Some(dir)) = SITE_PACKAGES.get() {
        let site = py.import("site")?;
        site.call_method1("addsitedir", (dir.to_string_lossy().into_owned(),))?;
    }
    let code = CString::new(include_str!("py/meshops.py")).expect("no NUL in helper source");
    let module = PyModule::from_code(py, &code, c"contactforge_meshops.py", c"contactforge_meshops")?;
    Ok(MODULE.get_or_init(|| module.unbind()))
}

/// Turn a Python exception into a one-line reason, with a hint when packages are missing.
pub fn describe(py: Python<'_>, err: PyErr) -> anyhow::Error {
    // One line: users read this in the console and the run manifest.
    let text = err.value(py).to_string().lines().next().unwrap_or("").to_string();
    let kind = err.get_type(py).name().map(|n| n.to_string()).unwrap_or_default();
    if kind == "ModuleNotFoundError" {
        anyhow::anyhow!("{kind}: {text} (install the pinned Python packages: scripts/setup.sh)")
    } else {
        anyhow::anyhow!("{kind}: {text}")
    }
}

pub fn bytes<'py>(py: Python<'py>, data: &[u8]) -> Bound<'py, PyBytes> {
    PyBytes::new(py, data)
}

pub fn f64s(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
}
