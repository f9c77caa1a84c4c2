//! Finding the project's Python environment and loading mesh files through trimesh.

use anyhow::Context;
use contactforge_stages::{py, TriMesh};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Formats we hand to trimesh.
pub const SUPPORTED: &[&str] = &["obj", "stl", "ply", "off", "glb", "gltf"];

/// The site-packages of the project's virtual environment: `$CONTACTFORGE_VENV`, else a
/// `.venv` next to the executable's workspace or above the working directory.
pub fn site_packages() -> Option<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(v) = std::env::var("CONTACTFORGE_VENV") {
        roots.push(PathBuf::from(v));
    }
    let mut starts = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        starts.push(exe);
    }
    if let Ok(cwd) = std::env::current_dir() {
        starts.push(cwd);
    }
    for start in starts {
        for dir in start.ancestors() {
            roots.push(dir.join(".venv"));
        }
    }
    roots.into_iter().find_map(|venv| {
        let lib = std::fs::read_dir(venv.join("lib")).ok()?;
        lib.filter_map(Result::ok)
            .map(|e| e.path().join("site-packages"))
            .find(|p| p.join("manifold3d").exists() || p.join("trimesh").exists())
    })
}

/// The virtual environment's interpreter (for scripts the benches run).
pub fn venv_python() -> Option<PathBuf> {
    let site = site_packages()?;
    // <venv>/lib/pythonX.Y/site-packages -> <venv>/bin/python
    let venv = site.parent()?.parent()?.parent()?;
    Some(venv.join("bin").join("python")).filter(|p| p.exists())
}

pub fn init() {
    py::configure(site_packages());
}

/// Where the coacd wheel's shared library lives.
pub fn coacd_library() -> anyhow::Result<PathBuf> {
    let site = site_packages().context("no Python environment with coacd found (run scripts/setup.sh)")?;
    let lib = site.join("coacd").join("lib_coacd.so");
    anyhow::ensure!(lib.exists(), "{} is missing (run scripts/setup.sh)", lib.display());
    Ok(lib)
}

/// Load a mesh file with trimesh. Errors are one line naming the reason.
pub fn load_mesh(path: &Path) -> anyhow::Result<TriMesh> {
    load_with(path, false)
}

/// Like [`load_mesh`], also welding vertices that only texture seams or normals split (garments).
pub fn load_mesh_welded(path: &Path) -> anyhow::Result<TriMesh> {
    load_with(path, true)
}

fn load_with(path: &Path, weld: bool) -> anyhow::Result<TriMesh> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    anyhow::ensure!(SUPPORTED.contains(&ext.as_str()), "unsupported file extension {ext:?} (supported: {})", SUPPORTED.join(", "));
    let meta = std::fs::metadata(path).with_context(|| "file not found or unreadable".to_string())?;
    anyhow::ensure!(meta.len() > 0, "file is empty");
    let loaded = py::with_helpers(|py, _| {
        static LOADER: OnceLock<Py<PyModule>> = OnceLock::new();
        let loader = py::module(py, &LOADER, include_str!("load.py"), c"contactforge_load")?;
        match loader.getattr("load")?.call1((path.to_string_lossy().into_owned(), ext, weld)) {
            Ok(out) => {
                let (v, f): (Bound<PyBytes>, Bound<PyBytes>) = out.extract()?;
                Ok(Ok(TriMesh::from_bytes(v.as_bytes(), f.as_bytes())))
            }
            // The loader's own refusal: a sentence, and the parser's message as its detail.
            Err(e) if e.is_instance(py, &loader.getattr("LoadFailure")?) => {
                let value = e.value(py);
                Ok(Err(LoadError { reason: value.getattr("reason")?.extract()?, detail: value.getattr("detail")?.extract()? }))
            }
            Err(e) => Err(e),
        }
    })?;
    Ok(loaded?)
}

/// A file that is not a usable mesh: the reason people read (console, `reason` in run.json),
/// and what the parser itself said (`detail` in run.json only, empty when the loader found the
/// fault on its own).
#[derive(Debug)]
pub struct LoadError {
    pub reason: String,
    pub detail: String,
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.reason)
    }
}

impl std::error::Error for LoadError {}
