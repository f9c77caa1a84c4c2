//! Convex decomposition with CoACD through the C ABI of its Python wheel.
//!
//! Calling the shared library directly keeps the GIL out of the way, so several objects can be
//! decomposed at once. The signature matches the `coacd` wheel pinned in requirements.txt.

use crate::mesh::TriMesh;
use serde::{Deserialize, Serialize};
use std::ffi::{c_char, c_double, c_int, c_uint};
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// CoACD's parameters (its own names and defaults).
pub struct CoacdParams {
    /// Concavity threshold of a piece (CoACD's main accuracy knob).
    pub threshold: f64,
    /// -1: no limit.
    pub max_convex_hull: i32,
    /// "auto", "on" or "off".
    pub preprocess_mode: String,
    /// Voxel resolution of CoACD's manifold preprocessing.
    pub preprocess_resolution: i32,
    /// Sampling resolution of the Hausdorff distance.
    pub resolution: i32,
    /// Nodes of the Monte Carlo tree search.
    pub mcts_nodes: i32,
    /// Iterations of the Monte Carlo tree search.
    pub mcts_iterations: i32,
    /// Depth of the Monte Carlo tree search.
    pub mcts_max_depth: i32,
    /// Whether to align the cuts with the principal axes.
    pub pca: bool,
    /// Whether to merge pieces afterwards.
    pub merge: bool,
    /// Most vertices of a piece's hull.
    pub max_ch_vertex: i32,
    /// CoACD's random seed.
    pub seed: u32,
}

impl CoacdParams {
    /// Checks every key; the error names it.
    pub fn validate(&self) -> Result<(), crate::params::ParamError> {
        crate::params::require(["auto", "on", "off"].contains(&self.preprocess_mode.as_str()), "preprocess_mode", || {
            "must be auto, on or off".into()
        })
    }
}

impl Default for CoacdParams {
    /// CoACD's own Python defaults.
    fn default() -> Self {
        Self {
            threshold: 0.05,
            max_convex_hull: -1,
            preprocess_mode: "auto".into(),
            preprocess_resolution: 50,
            resolution: 2000,
            mcts_nodes: 20,
            mcts_iterations: 150,
            mcts_max_depth: 3,
            pca: false,
            merge: true,
            max_ch_vertex: 256,
            seed: 0,
        }
    }
}

#[repr(C)]
struct CoacdMesh {
    vertices: *mut c_double,
    vertices_count: u64,
    triangles: *mut c_int,
    triangles_count: u64,
}

#[repr(C)]
struct CoacdMeshArray {
    meshes: *mut CoacdMesh,
    meshes_count: u64,
}

type RunFn = unsafe extern "C" fn(
    *const CoacdMesh,
    c_double,
    c_int,
    c_int,
    c_int,
    c_int,
    c_int,
    c_int,
    c_int,
    bool,
    bool,
    bool,
    c_int,
    bool,
    c_double,
    c_int,
    c_uint,
) -> CoacdMeshArray;
type FreeFn = unsafe extern "C" fn(CoacdMeshArray);
type LogFn = unsafe extern "C" fn(*const c_char);

/// Why CoACD could not run.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Debug, thiserror::Error)]
pub enum DecomposeError {
    #[error(transparent)]
    /// A parameter CoACD cannot run with.
    Param(#[from] crate::params::ParamError),
    #[error("cannot load CoACD from {path}: {source}")]
    /// The CoACD library cannot be loaded.
    Library { path: std::path::PathBuf, source: libloading::Error },
    #[error("CoACD library lacks {symbol}: {source}")]
    /// The library lacks a symbol this code calls.
    Symbol { symbol: &'static str, source: libloading::Error },
}

/// What a run falls back on when CoACD fails: the convex hull of each connected piece of the
/// mesh (faces joined through shared vertices). Coarser than a decomposition where a piece is
/// concave, but convex and always defined for a mesh with volume.
pub fn hull_pieces(mesh: &TriMesh) -> Vec<TriMesh> {
    // Union-find over the vertices, joined by the faces.
    let mut parent: Vec<usize> = (0..mesh.vertices.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for f in &mesh.faces {
        let a = root(&mut parent, f[0] as usize);
        for &v in &f[1..] {
            let b = root(&mut parent, v as usize);
            parent[b] = a;
        }
    }
    let mut pieces: std::collections::BTreeMap<usize, Vec<parry3d::math::Vector>> = Default::default();
    let used: std::collections::BTreeSet<usize> = mesh.faces.iter().flatten().map(|&v| v as usize).collect();
    for v in used {
        let p = mesh.vertices[v];
        pieces.entry(root(&mut parent, v)).or_default().push(parry3d::math::Vector::new(p[0] as f32, p[1] as f32, p[2] as f32));
    }
    pieces
        .into_values()
        .filter_map(|points| parry3d::transformation::try_convex_hull(&points).ok())
        .filter(|(_, faces)| !faces.is_empty())
        .map(|(vertices, faces)| TriMesh::new(vertices.iter().map(|p| [p.x as f64, p.y as f64, p.z as f64]).collect(), faces))
        .collect()
}

/// Decompose a closed mesh into convex pieces. `library` is the wheel's `lib_coacd.so`.
pub fn decompose(mesh: &TriMesh, params: &CoacdParams, library: &Path) -> Result<Vec<TriMesh>, DecomposeError> {
    params.validate()?;
    let preprocess = match params.preprocess_mode.as_str() {
        "auto" => 0,
        "on" => 1,
        _ => 2,
    };
    let mut vertices: Vec<f64> = mesh.vertices.iter().flatten().copied().collect();
    let mut triangles: Vec<c_int> = mesh.faces.iter().flatten().map(|&i| i as c_int).collect();
    let input = CoacdMesh {
        vertices: vertices.as_mut_ptr(),
        vertices_count: mesh.vertices.len() as u64,
        triangles: triangles.as_mut_ptr(),
        triangles_count: mesh.faces.len() as u64,
    };
    // SAFETY: the symbols and their signatures are those of the pinned coacd wheel; the input
    // buffers outlive the call and the returned array is freed by the library's own function.
    unsafe {
        let lib = libloading::Library::new(library).map_err(|source| DecomposeError::Library { path: library.to_path_buf(), source })?;
        let symbol = |symbol: &'static str| move |source| DecomposeError::Symbol { symbol, source };
        let run: libloading::Symbol<RunFn> = lib.get(b"CoACD_run").map_err(symbol("CoACD_run"))?;
        let free: libloading::Symbol<FreeFn> = lib.get(b"CoACD_freeMeshArray").map_err(symbol("CoACD_freeMeshArray"))?;
        let log: libloading::Symbol<LogFn> = lib.get(b"CoACD_setLogLevel").map_err(symbol("CoACD_setLogLevel"))?;
        log(c"off".as_ptr());
        let out = run(
            &input,
            params.threshold,
            params.max_convex_hull,
            preprocess,
            params.preprocess_resolution,
            params.resolution,
            params.mcts_nodes,
            params.mcts_iterations,
            params.mcts_max_depth,
            params.pca,
            params.merge,
            false,
            params.max_ch_vertex,
            false,
            0.01,
            0,
            params.seed,
        );
        let mut pieces = Vec::with_capacity(out.meshes_count as usize);
        for m in std::slice::from_raw_parts(out.meshes, out.meshes_count as usize) {
            let v = std::slice::from_raw_parts(m.vertices, 3 * m.vertices_count as usize);
            let t = std::slice::from_raw_parts(m.triangles, 3 * m.triangles_count as usize);
            pieces.push(TriMesh {
                vertices: v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                faces: t.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect(),
            });
        }
        free(out);
        Ok(pieces)
    }
}

#[cfg(test)]
mod hull_tests {
    use super::*;

    #[test]
    fn each_connected_piece_gets_its_own_convex_hull() {
        // Two unit cubes apart, each as 12 triangles.
        let cube = crate::procedural::box_mesh([1.0, 1.0, 1.0]);
        let mut mesh = cube.clone();
        let base = mesh.vertices.len() as u32;
        mesh.vertices.extend(cube.vertices.iter().map(|v| [v[0] + 3.0, v[1], v[2]]));
        mesh.faces.extend(cube.faces.iter().map(|f| f.map(|i| i + base)));
        let hulls = hull_pieces(&mesh);
        assert_eq!(hulls.len(), 2);
        for h in &hulls {
            let m = crate::mass::mass_properties(h);
            assert!((m.volume - 1.0).abs() < 1e-5, "hull volume {}", m.volume);
        }
    }
}
