//! The triangle mesh type shared by all object stages.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// A point or vector in f64.
pub type Vec3 = [f64; 3];

/// An indexed triangle mesh in f64. Faces are counter-clockwise seen from outside once a mesh
/// has been through the remesh stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
}

#[inline]
/// `a - b`.
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
/// `a + b`.
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
/// `a * s`.
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
/// The dot product.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
/// The cross product.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
/// The Euclidean length.
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
/// `a / |a|` (a zero vector stays zero).
pub fn normalized(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

impl TriMesh {
    /// A mesh of these vertices and faces.
    pub fn new(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Self {
        Self { vertices, faces }
    }

    /// The corners of face `f`.
    pub fn triangle(&self, f: usize) -> [Vec3; 3] {
        let [a, b, c] = self.faces[f];
        [self.vertices[a as usize], self.vertices[b as usize], self.vertices[c as usize]]
    }

    /// Area-weighted normal (twice the area, pointing along the right-hand winding).
    pub(crate) fn face_cross(&self, f: usize) -> Vec3 {
        let [a, b, c] = self.triangle(f);
        cross(sub(b, a), sub(c, a))
    }

    pub(crate) fn face_area(&self, f: usize) -> f64 {
        0.5 * norm(self.face_cross(f))
    }

    pub(crate) fn surface_area(&self) -> f64 {
        (0..self.faces.len()).map(|f| self.face_area(f)).sum()
    }

    /// Axis-aligned bounds `(min, max)`; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.vertices.first()?;
        Some(self.vertices.iter().fold((first, first), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])], [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])])
        }))
    }

    pub(crate) fn transformed(&self, f: impl Fn(Vec3) -> Vec3) -> TriMesh {
        TriMesh { vertices: self.vertices.iter().map(|&p| f(p)).collect(), faces: self.faces.clone() }
    }

    /// Stable content hash of the geometry (little-endian bytes of vertices then faces).
    pub fn content_hash(&self) -> String {
        let mut h = Sha256::new();
        h.update((self.vertices.len() as u64).to_le_bytes());
        for v in &self.vertices {
            for c in v {
                h.update(c.to_le_bytes());
            }
        }
        h.update((self.faces.len() as u64).to_le_bytes());
        for f in &self.faces {
            for i in f {
                h.update(i.to_le_bytes());
            }
        }
        hex_string(&h.finalize())
    }

    /// Flat little-endian arrays, the form the Python helpers and shards exchange.
    pub(crate) fn vertex_bytes(&self) -> Vec<u8> {
        self.vertices.iter().flatten().flat_map(|c| c.to_le_bytes()).collect()
    }
    pub(crate) fn face_bytes(&self) -> Vec<u8> {
        self.faces.iter().flatten().flat_map(|i| i.to_le_bytes()).collect()
    }
    /// A mesh from little-endian f64 vertex and u32 face bytes (the cache's layout).
    pub fn from_bytes(vertex_bytes: &[u8], face_bytes: &[u8]) -> TriMesh {
        let flat: Vec<f64> = vertex_bytes.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect();
        let idx: Vec<u32> = face_bytes.chunks_exact(4).map(|b| u32::from_le_bytes(b.try_into().unwrap())).collect();
        TriMesh {
            vertices: flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            faces: idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        }
    }
}

pub(crate) fn hex_string(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
