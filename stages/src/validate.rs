//! First look at a freshly loaded mesh: reject what cannot become an object, repair what can.

use crate::mesh::{dot, sub, TriMesh};
use nalgebra::{Matrix3, SymmetricEigen};

/// Why a mesh was refused. The text is what users read in the console and the run manifest.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidMesh {
    #[error("mesh has no vertices or no faces")]
    Empty,
    #[error("vertex {index} has a non-finite coordinate ({value})")]
    NonFinite { index: usize, value: f64 },
    #[error("face {face} refers to vertex {vertex}, but the mesh has only {count} vertices")]
    BadIndex { face: usize, vertex: u32, count: usize },
    #[error("all {faces} faces have zero area")]
    AllFacesDegenerate { faces: usize },
    #[error("mesh is flat: its thinnest extent is {ratio:.2e} of its widest (needs > {limit:.0e})")]
    Flat { ratio: f64, limit: f64 },
    #[error("mesh has {faces} faces, more than the limit of {limit} (objects.max_input_faces)")]
    TooManyFaces { faces: usize, limit: usize },
}

/// What validation noticed, for the run manifest.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Findings {
    /// Zero-area faces. They are kept: they can be part of an otherwise closed surface, and the
    /// remesh collapses them.
    pub(crate) degenerate_faces: usize,
}

/// Below this ratio of thinnest to widest principal extent a mesh encloses no usable volume.
pub(crate) const FLATNESS_LIMIT: f64 = 1e-3;

/// Checks a loaded mesh: not empty, at most `max_faces` faces, finite vertices, indices in
/// range, not every face degenerate, not flat. The findings count the degenerate faces kept.
pub fn validate(mesh: TriMesh, max_faces: usize) -> Result<(TriMesh, Findings), InvalidMesh> {
    if mesh.vertices.is_empty() || mesh.faces.is_empty() {
        return Err(InvalidMesh::Empty);
    }
    if mesh.faces.len() > max_faces {
        return Err(InvalidMesh::TooManyFaces { faces: mesh.faces.len(), limit: max_faces });
    }
    for (index, v) in mesh.vertices.iter().enumerate() {
        if let Some(&value) = v.iter().find(|c| !c.is_finite()) {
            return Err(InvalidMesh::NonFinite { index, value });
        }
    }
    let count = mesh.vertices.len();
    for (face, f) in mesh.faces.iter().enumerate() {
        if let Some(&vertex) = f.iter().find(|&&i| i as usize >= count) {
            return Err(InvalidMesh::BadIndex { face, vertex, count });
        }
    }
    let (lo, hi) = mesh.bounds().expect("non-empty");
    let diag = sub(hi, lo).iter().map(|c| c * c).sum::<f64>().sqrt();
    // Relative threshold: a face is degenerate if its area is negligible at the mesh's scale.
    let min_area = (diag * 1e-9).powi(2);
    let faces = mesh.faces.len();
    let degenerate = (0..faces)
        .filter(|&f| {
            let [a, b, c] = mesh.faces[f];
            a == b || b == c || a == c || mesh.face_area(f) <= min_area
        })
        .count();
    if degenerate == faces {
        return Err(InvalidMesh::AllFacesDegenerate { faces });
    }
    let ratio = flatness(&mesh);
    if ratio < FLATNESS_LIMIT {
        return Err(InvalidMesh::Flat { ratio, limit: FLATNESS_LIMIT });
    }
    Ok((mesh, Findings { degenerate_faces: degenerate }))
}

/// Ratio of the thinnest to the widest extent along the principal axes of the used vertices.
/// Principal axes catch flat meshes in any orientation, not only axis-aligned ones.
pub(crate) fn flatness(mesh: &TriMesh) -> f64 {
    let used: Vec<usize> = {
        let mut seen = vec![false; mesh.vertices.len()];
        mesh.faces.iter().flatten().for_each(|&i| seen[i as usize] = true);
        (0..seen.len()).filter(|&i| seen[i]).collect()
    };
    let n = used.len() as f64;
    let mut mean = [0.0; 3];
    for &i in &used {
        for k in 0..3 {
            mean[k] += mesh.vertices[i][k] / n;
        }
    }
    let mut cov = Matrix3::<f64>::zeros();
    for &i in &used {
        let d = sub(mesh.vertices[i], mean);
        for r in 0..3 {
            for c in 0..3 {
                cov[(r, c)] += d[r] * d[c];
            }
        }
    }
    let eig = SymmetricEigen::new(cov);
    let mut extents = [0.0f64; 3];
    for axis in 0..3 {
        let a = eig.eigenvectors.column(axis);
        let a = [a[0], a[1], a[2]];
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &i in &used {
            let t = dot(mesh.vertices[i], a);
            lo = lo.min(t);
            hi = hi.max(t);
        }
        extents[axis] = hi - lo;
    }
    let widest = extents.iter().cloned().fold(0.0, f64::max);
    let thinnest = extents.iter().cloned().fold(f64::INFINITY, f64::min);
    if widest > 0.0 {
        thinnest / widest
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> TriMesh {
        TriMesh::new(vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.]], vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    }

    #[test]
    fn rejects_non_finite_and_flat() {
        let mut m = tetra();
        m.vertices[2][1] = f64::NAN;
        assert!(matches!(validate(m, 100), Err(InvalidMesh::NonFinite { index: 2, .. })));
        let mut flat = tetra();
        flat.vertices[3] = [0.3, 0.3, 0.0];
        assert!(matches!(validate(flat, 100), Err(InvalidMesh::Flat { .. })));
    }

    #[test]
    fn counts_degenerate_faces_and_refuses_all_degenerate() {
        let mut m = tetra();
        m.faces.push([0, 0, 1]);
        let (_, found) = validate(m, 100).unwrap();
        assert_eq!(found.degenerate_faces, 1);
        let m = TriMesh::new(vec![[0., 0., 0.], [1., 0., 0.], [2., 0., 0.]], vec![[0, 1, 2]]);
        assert!(matches!(validate(m, 100), Err(InvalidMesh::AllFacesDegenerate { faces: 1 })));
    }
}
