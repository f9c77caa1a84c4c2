//! The triangle mesh type shared by all object stages.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;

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

    /// Total area of the faces.
    pub fn surface_area(&self) -> f64 {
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
    /// The mesh with a hole: the connected patch of faces grown from the face nearest `at`
    /// across shared edges (nearest faces first) until it covers `fraction` of the surface area,
    /// removed from the [welded](Self::welded) mesh. The benchmarks and tests punch scan-like
    /// holes in closed meshes with it.
    pub fn with_hole(&self, at: Vec3, fraction: f64) -> TriMesh {
        let welded = self.welded();
        let centroid = |f: usize| {
            let [a, b, c] = welded.triangle(f);
            scale(add(add(a, b), c), 1.0 / 3.0)
        };
        let seed = (0..welded.faces.len()).min_by(|&a, &b| norm(sub(centroid(a), at)).total_cmp(&norm(sub(centroid(b), at))));
        match seed {
            Some(seed) => welded.without_patch(seed, fraction),
            None => welded,
        }
    }

    fn without_patch(&self, seed: usize, fraction: f64) -> TriMesh {
        let mut by_edge: std::collections::HashMap<(u32, u32), Vec<usize>> = std::collections::HashMap::new();
        for (f, t) in self.faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                by_edge.entry((a.min(b), a.max(b))).or_default().push(f);
            }
        }
        let centroid = |f: usize| {
            let [a, b, c] = self.triangle(f);
            scale(add(add(a, b), c), 1.0 / 3.0)
        };
        let origin = centroid(seed);
        let target = fraction * self.surface_area();
        let mut removed = vec![false; self.faces.len()];
        // Grow by distance from the seed so the hole is round rather than a strip.
        let mut frontier = vec![(0.0_f64, seed)];
        let mut area = 0.0;
        while area < target {
            let Some(next) = (0..frontier.len()).min_by(|&a, &b| frontier[a].0.total_cmp(&frontier[b].0)) else { break };
            let (_, f) = frontier.swap_remove(next);
            if removed[f] {
                continue;
            }
            removed[f] = true;
            area += self.face_area(f);
            let t = self.faces[f];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                for &g in &by_edge[&(a.min(b), a.max(b))] {
                    if !removed[g] {
                        frontier.push((norm(sub(centroid(g), origin)), g));
                    }
                }
            }
        }
        let faces = self.faces.iter().zip(&removed).filter(|(_, r)| !**r).map(|(t, _)| *t).collect();
        TriMesh { vertices: self.vertices.clone(), faces }
    }

    /// The connected piece of each face (faces joined through shared vertices), numbered from 0
    /// in order of first appearance, and the number of pieces.
    pub fn face_pieces(&self) -> (Vec<usize>, usize) {
        let mut parent: Vec<usize> = (0..self.vertices.len()).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for t in &self.faces {
            for k in 1..3 {
                let (a, b) = (root(&mut parent, t[0] as usize), root(&mut parent, t[k] as usize));
                parent[a] = b;
            }
        }
        let mut number: HashMap<usize, usize> = HashMap::new();
        let pieces = self
            .faces
            .iter()
            .map(|t| {
                let r = root(&mut parent, t[0] as usize);
                let next = number.len();
                *number.entry(r).or_insert(next)
            })
            .collect();
        (pieces, number.len())
    }

    /// The mesh with coincident vertices merged (positions equal to within 1e-9), faces that
    /// collapse to a point or an edge dropped, and unused vertices removed. Formats that store
    /// a vertex once per face or per texture seam (STL, textured OBJ) come apart into
    /// disconnected triangles otherwise, and nothing can be said about how they connect.
    pub fn welded(&self) -> TriMesh {
        const QUANTUM: f64 = 1e-9;
        let mut index: HashMap<[i64; 3], u32> = HashMap::new();
        let mut vertices = Vec::new();
        let mut remap = Vec::with_capacity(self.vertices.len());
        for v in &self.vertices {
            let key = v.map(|x| (x / QUANTUM).round() as i64);
            let next = vertices.len() as u32;
            let i = *index.entry(key).or_insert_with(|| {
                vertices.push(*v);
                next
            });
            remap.push(i);
        }
        let faces =
            self.faces.iter().map(|t| t.map(|i| remap[i as usize])).filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]).collect();
        TriMesh { vertices, faces }
    }

    /// Every face split into four at its edge midpoints (shared between neighbours, so a closed
    /// mesh stays closed), repeated until no edge is longer than `max_edge` or the mesh has
    /// `max_faces` faces. The geometry is unchanged; tests and benchmarks use it to punch holes
    /// of a chosen size into meshes with few, large faces.
    pub fn subdivided(&self, max_edge: f64, max_faces: usize) -> TriMesh {
        let mut mesh = self.clone();
        loop {
            let longest = (0..mesh.faces.len())
                .flat_map(|f| {
                    let [a, b, c] = mesh.triangle(f);
                    [norm(sub(a, b)), norm(sub(b, c)), norm(sub(c, a))]
                })
                .fold(0.0, f64::max);
            if longest <= max_edge || 4 * mesh.faces.len() > max_faces {
                return mesh;
            }
            let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
            let mut vertices = mesh.vertices.clone();
            let mut mid = |a: u32, b: u32| {
                *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    vertices.push(scale(add(mesh.vertices[a as usize], mesh.vertices[b as usize]), 0.5));
                    vertices.len() as u32 - 1
                })
            };
            let mut faces = Vec::with_capacity(4 * mesh.faces.len());
            for &[a, b, c] in &mesh.faces {
                let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
                faces.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
            mesh = TriMesh { vertices, faces };
        }
    }
}

pub(crate) fn hex_string(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
