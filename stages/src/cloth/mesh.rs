//! Cloth topology: a manifold, consistently oriented triangle mesh of one connected piece, with
//! the edges and the two-triangle bending stencils the solver needs.

use super::V3;
use std::collections::BTreeMap;

/// Why a mesh cannot be simulated as cloth.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ClothMeshError {
    #[error("the mesh has no triangles")]
    /// The mesh has no triangles.
    Empty,
    #[error("triangle {0} refers to vertex {1}, past the {2} vertices")]
    /// Triangle `.0` names vertex `.1`, beyond the `.2` vertices.
    BadIndex(usize, u32, usize),
    #[error("edge {0}-{1} is shared by {2} triangles (cloth needs at most 2): non-manifold")]
    /// Edge (`.0`, `.1`) is shared by `.2` triangles (at most 2 make a surface).
    NonManifoldEdge(u32, u32, usize),
    #[error("vertex {0} joins {1} separate fans of triangles: non-manifold")]
    /// The triangles around vertex `.0` form `.1` separate fans.
    NonManifoldVertex(u32, usize),
    #[error("the triangles cannot be oriented consistently (a Möbius-like strip)")]
    /// The triangles cannot be wound consistently.
    NonOrientable,
}

/// An edge with its one or two triangles; `faces[1] == u32::MAX` on the boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// Its two vertices, lower index first.
    pub v: [u32; 2],
    /// The triangles on either side (the same index twice on a boundary edge).
    pub faces: [u32; 2],
}

impl Edge {
    /// Whether only one triangle has this edge.
    pub fn is_boundary(&self) -> bool {
        self.faces[1] == u32::MAX
    }
}

#[derive(Clone, Debug, PartialEq)]
/// A cloth mesh checked for simulation: a manifold, consistently wound triangle surface with its edges and rest shape.
pub struct ClothMesh {
    /// Rest positions (m).
    pub rest: Vec<V3>,
    /// Triangles, consistently oriented.
    pub triangles: Vec<[u32; 3]>,
    /// Unique edges, sorted by vertex pair.
    pub edges: Vec<Edge>,
}

impl ClothMesh {
    /// Checks the mesh is a manifold of one piece and orients it consistently (flipping
    /// triangles to agree with the first one). Unreferenced vertices are dropped.
    pub fn new(vertices: Vec<V3>, triangles: Vec<[u32; 3]>) -> Result<ClothMesh, ClothMeshError> {
        if triangles.is_empty() {
            return Err(ClothMeshError::Empty);
        }
        for (t, tri) in triangles.iter().enumerate() {
            if let Some(&v) = tri.iter().find(|&&v| v as usize >= vertices.len()) {
                return Err(ClothMeshError::BadIndex(t, v, vertices.len()));
            }
        }
        let triangles: Vec<[u32; 3]> = triangles.into_iter().filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]).collect();
        if triangles.is_empty() {
            return Err(ClothMeshError::Empty);
        }
        let (vertices, mut triangles) = compact(vertices, triangles);
        let edges = edges_of(&triangles)?;
        orient(&mut triangles, &edges)?;
        check_vertex_fans(vertices.len(), &triangles)?;
        let edges = edges_of(&triangles)?;
        Ok(ClothMesh { rest: vertices, triangles, edges })
    }

    /// How many vertices the mesh has.
    pub fn vertex_count(&self) -> usize {
        self.rest.len()
    }

    pub(crate) fn rest_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangles[t].map(|v| self.rest[v as usize]);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Sum of the triangles' rest areas.
    pub fn total_rest_area(&self) -> f64 {
        (0..self.triangles.len()).map(|t| self.rest_area(t)).sum()
    }

    /// Lumped vertex areas: a third of each incident triangle.
    pub(crate) fn vertex_areas(&self) -> Vec<f64> {
        let mut areas = vec![0.0; self.rest.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let a = self.rest_area(t) / 3.0;
            for &v in tri {
                areas[v as usize] += a;
            }
        }
        areas
    }

    /// Interior edges as bending stencils `[edge a, edge b, opposite in face 0, opposite in face 1]`.
    pub(crate) fn bending_stencils(&self) -> Vec<[u32; 4]> {
        self.edges
            .iter()
            .filter(|e| !e.is_boundary())
            .map(|e| {
                let opposite = |f: u32| *self.triangles[f as usize].iter().find(|&&v| v != e.v[0] && v != e.v[1]).unwrap();
                [e.v[0], e.v[1], opposite(e.faces[0]), opposite(e.faces[1])]
            })
            .collect()
    }

    pub(crate) fn boundary_vertices(&self) -> Vec<bool> {
        let mut on = vec![false; self.rest.len()];
        for e in self.edges.iter().filter(|e| e.is_boundary()) {
            on[e.v[0] as usize] = true;
            on[e.v[1] as usize] = true;
        }
        on
    }

    pub(crate) fn mean_edge_length(&self) -> f64 {
        let sum: f64 = self.edges.iter().map(|e| (self.rest[e.v[1] as usize] - self.rest[e.v[0] as usize]).norm()).sum();
        sum / self.edges.len().max(1) as f64
    }
}

/// The largest connected piece (by triangle count; ties to the piece holding the lowest
/// triangle index), as vertices and triangles re-indexed from zero.
pub(crate) fn largest_component(vertices: &[V3], triangles: &[[u32; 3]]) -> (Vec<V3>, Vec<[u32; 3]>) {
    let mut parent: Vec<usize> = (0..vertices.len()).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for t in triangles {
        for k in 1..3 {
            let (a, b) = (find(&mut parent, t[0] as usize), find(&mut parent, t[k] as usize));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut count: BTreeMap<usize, usize> = BTreeMap::new();
    let mut first: BTreeMap<usize, usize> = BTreeMap::new();
    for (i, t) in triangles.iter().enumerate() {
        let root = find(&mut parent, t[0] as usize);
        *count.entry(root).or_default() += 1;
        first.entry(root).or_insert(i);
    }
    let Some(best) = count.iter().max_by(|a, b| a.1.cmp(b.1).then(first[b.0].cmp(&first[a.0]))).map(|(&r, _)| r) else {
        return (Vec::new(), Vec::new());
    };
    let kept: Vec<[u32; 3]> = triangles.iter().copied().filter(|t| find(&mut parent, t[0] as usize) == best).collect();
    compact(vertices.to_vec(), kept)
}

/// Gives each extra fan at a pinched vertex (fans of triangles touching only at that vertex) its
/// own copy of the vertex. Geometry is unchanged; returns how many copies were made.
pub(crate) fn split_pinched_vertices(vertices: &mut Vec<V3>, triangles: &mut [[u32; 3]]) -> usize {
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); vertices.len()];
    for (t, tri) in triangles.iter().enumerate() {
        for &v in tri {
            incident[v as usize].push(t);
        }
    }
    let mut copies = 0;
    for v in 0..incident.len() {
        let faces = &incident[v];
        let pieces = fans(v as u32, faces, triangles);
        let first = pieces[0];
        let mut new_id: BTreeMap<usize, u32> = BTreeMap::new();
        for (i, &piece) in pieces.iter().enumerate() {
            if piece == first {
                continue;
            }
            let id = *new_id.entry(piece).or_insert_with(|| {
                vertices.push(vertices[v]);
                copies += 1;
                (vertices.len() - 1) as u32
            });
            for w in triangles[faces[i]].iter_mut() {
                if *w == v as u32 {
                    *w = id;
                }
            }
        }
    }
    copies
}

/// For the triangles `faces` around vertex v, the fan each belongs to (the lowest index in it),
/// fans being joined through edges at v.
fn fans(v: u32, faces: &[usize], triangles: &[[u32; 3]]) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..faces.len()).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    let mut by_other: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, &f) in faces.iter().enumerate() {
        for &w in &triangles[f] {
            if w != v {
                by_other.entry(w).or_default().push(i);
            }
        }
    }
    for list in by_other.values() {
        for w in list.windows(2) {
            let (a, b) = (find(&mut parent, w[0]), find(&mut parent, w[1]));
            parent[a.max(b)] = a.min(b);
        }
    }
    (0..faces.len()).map(|i| find(&mut parent, i)).collect()
}

/// Drops unreferenced vertices, numbering the rest in order of first use.
pub(crate) fn compact(vertices: Vec<V3>, triangles: Vec<[u32; 3]>) -> (Vec<V3>, Vec<[u32; 3]>) {
    let mut map = vec![u32::MAX; vertices.len()];
    let mut kept = Vec::new();
    let triangles = triangles
        .into_iter()
        .map(|t| {
            t.map(|v| {
                if map[v as usize] == u32::MAX {
                    map[v as usize] = kept.len() as u32;
                    kept.push(vertices[v as usize]);
                }
                map[v as usize]
            })
        })
        .collect();
    (kept, triangles)
}

fn edges_of(triangles: &[[u32; 3]]) -> Result<Vec<Edge>, ClothMeshError> {
    let mut faces_of: BTreeMap<(u32, u32), Vec<u32>> = BTreeMap::new();
    for (t, tri) in triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            faces_of.entry((a.min(b), a.max(b))).or_default().push(t as u32);
        }
    }
    faces_of
        .into_iter()
        .map(|((a, b), faces)| match faces.len() {
            1 => Ok(Edge { v: [a, b], faces: [faces[0], u32::MAX] }),
            2 => Ok(Edge { v: [a, b], faces: [faces[0], faces[1]] }),
            n => Err(ClothMeshError::NonManifoldEdge(a, b, n)),
        })
        .collect()
}

/// Whether triangle `t` walks the edge a->b (true) or b->a (false).
fn walks(t: &[u32; 3], a: u32, b: u32) -> bool {
    (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b)
}

/// Breadth-first orientation: each triangle takes the orientation that makes it walk every shared
/// edge opposite to its neighbour.
fn orient(triangles: &mut [[u32; 3]], edges: &[Edge]) -> Result<(), ClothMeshError> {
    let mut neighbours: Vec<Vec<(u32, u32, u32)>> = vec![Vec::new(); triangles.len()];
    for e in edges.iter().filter(|e| !e.is_boundary()) {
        neighbours[e.faces[0] as usize].push((e.faces[1], e.v[0], e.v[1]));
        neighbours[e.faces[1] as usize].push((e.faces[0], e.v[0], e.v[1]));
    }
    let mut done = vec![false; triangles.len()];
    for start in 0..triangles.len() {
        if done[start] {
            continue;
        }
        done[start] = true;
        let mut queue = std::collections::VecDeque::from([start]);
        while let Some(t) = queue.pop_front() {
            for &(n, a, b) in &neighbours[t] {
                let agree = walks(&triangles[t], a, b) != walks(&triangles[n as usize], a, b);
                if done[n as usize] {
                    if !agree {
                        return Err(ClothMeshError::NonOrientable);
                    }
                    continue;
                }
                if !agree {
                    triangles[n as usize].swap(1, 2);
                }
                done[n as usize] = true;
                queue.push_back(n as usize);
            }
        }
    }
    Ok(())
}

/// A manifold vertex has its triangles in one fan (disk or half-disk): counting the pieces its
/// incident triangles fall into through shared edges at the vertex must give one.
fn check_vertex_fans(vertex_count: usize, triangles: &[[u32; 3]]) -> Result<(), ClothMeshError> {
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); vertex_count];
    for (t, tri) in triangles.iter().enumerate() {
        for &v in tri {
            incident[v as usize].push(t);
        }
    }
    for (v, faces) in incident.iter().enumerate() {
        let pieces = fans(v as u32, faces, triangles);
        let count = pieces.iter().enumerate().filter(|&(i, &p)| i == p).count();
        if count > 1 {
            return Err(ClothMeshError::NonManifoldVertex(v as u32, count));
        }
    }
    Ok(())
}
