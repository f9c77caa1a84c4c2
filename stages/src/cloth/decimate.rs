//! Quadric error decimation (Garland & Heckbert 1997) for garments: collapse the cheapest edge
//! until the vertex budget is met, keeping the mesh manifold, its boundary in place and no face
//! flipped.

use super::V3;
use nalgebra::Matrix4;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

type Quadric = Matrix4<f64>;

fn plane_quadric(n: V3, p: V3, weight: f64) -> Quadric {
    let plane = nalgebra::Vector4::new(n.x, n.y, n.z, -n.dot(&p));
    plane * plane.transpose() * weight
}

fn cost(q: &Quadric, p: V3) -> f64 {
    let h = nalgebra::Vector4::new(p.x, p.y, p.z, 1.0);
    (h.transpose() * q * h)[(0, 0)].max(0.0)
}

#[derive(PartialEq)]
struct Candidate {
    cost: f64,
    u: u32,
    v: u32,
    stamp: (u32, u32),
}

impl Eq for Candidate {}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on cost; ties by vertex ids so the order never depends on hashing.
        other.cost.total_cmp(&self.cost).then_with(|| (other.u, other.v).cmp(&(self.u, self.v)))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

struct State {
    x: Vec<V3>,
    faces: Vec<[u32; 3]>,
    alive: Vec<bool>,
    vertex_faces: Vec<Vec<u32>>,
    quadric: Vec<Quadric>,
    boundary: Vec<bool>,
    version: Vec<u32>,
}

impl State {
    fn neighbours(&self, v: u32) -> Vec<u32> {
        let mut out: Vec<u32> = self.vertex_faces[v as usize].iter().flat_map(|&f| self.faces[f as usize]).filter(|&w| w != v).collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    fn edge_faces(&self, u: u32, v: u32) -> usize {
        self.vertex_faces[u as usize].iter().filter(|&&f| self.faces[f as usize].contains(&v)).count()
    }

    /// Where the merged vertex goes, or None when the collapse must not happen.
    fn target(&self, u: u32, v: u32) -> Option<V3> {
        let (bu, bv) = (self.boundary[u as usize], self.boundary[v as usize]);
        let boundary_edge = self.edge_faces(u, v) == 1;
        let (pu, pv) = (self.x[u as usize], self.x[v as usize]);
        match (bu, bv) {
            (true, false) => Some(pu),
            (false, true) => Some(pv),
            (true, true) if !boundary_edge => None,
            _ => {
                let q = self.quadric[u as usize] + self.quadric[v as usize];
                let options = [pu, pv, (pu + pv) * 0.5];
                options.into_iter().min_by(|a, b| cost(&q, *a).total_cmp(&cost(&q, *b)))
            }
        }
    }

    fn candidate(&self, u: u32, v: u32) -> Option<Candidate> {
        let (u, v) = (u.min(v), u.max(v));
        let p = self.target(u, v)?;
        let q = self.quadric[u as usize] + self.quadric[v as usize];
        Some(Candidate { cost: cost(&q, p), u, v, stamp: (self.version[u as usize], self.version[v as usize]) })
    }

    /// Link condition (the shared neighbours are exactly the edge's opposite vertices) and no
    /// remaining face flips or degenerates.
    fn can_collapse(&self, u: u32, v: u32, p: V3) -> bool {
        let shared = self.neighbours(u).into_iter().filter(|w| self.neighbours(v).contains(w)).count();
        if shared != self.edge_faces(u, v) {
            return false;
        }
        for &w in &[u, v] {
            for &f in &self.vertex_faces[w as usize] {
                let tri = self.faces[f as usize];
                if tri.contains(&u) && tri.contains(&v) {
                    continue;
                }
                let before = tri.map(|i| self.x[i as usize]);
                let after = tri.map(|i| if i == u || i == v { p } else { self.x[i as usize] });
                let n0 = (before[1] - before[0]).cross(&(before[2] - before[0]));
                let n1 = (after[1] - after[0]).cross(&(after[2] - after[0]));
                if n1.norm() < 1e-3 * n0.norm() || n0.dot(&n1) <= 0.2 * n0.norm() * n1.norm() {
                    return false;
                }
            }
        }
        true
    }

    fn collapse(&mut self, u: u32, v: u32, p: V3) {
        // v merges into u.
        let moved: Vec<u32> = self.vertex_faces[v as usize].clone();
        for f in moved {
            let tri = &mut self.faces[f as usize];
            if tri.contains(&u) {
                self.alive[f as usize] = false;
                for &w in tri.iter() {
                    self.vertex_faces[w as usize].retain(|&g| g != f);
                }
            } else {
                for w in tri.iter_mut() {
                    if *w == v {
                        *w = u;
                    }
                }
                self.vertex_faces[u as usize].push(f);
            }
        }
        self.vertex_faces[v as usize].clear();
        self.vertex_faces[u as usize].sort_unstable();
        self.x[u as usize] = p;
        self.quadric[u as usize] = self.quadric[u as usize] + self.quadric[v as usize];
        self.boundary[u as usize] |= self.boundary[v as usize];
        self.version[u as usize] += 1;
        self.version[v as usize] += 1;
    }
}

/// Decimates to at most `max_vertices` vertices, then collapses edges shorter than
/// `min_edge` × the mean edge length (slivers make tiny, stiff, light elements that contacts
/// throw around). Returns the new vertices and triangles; the input must be a manifold,
/// consistently oriented mesh.
pub(crate) fn decimate(vertices: &[V3], triangles: &[[u32; 3]], max_vertices: usize, min_edge: f64) -> (Vec<V3>, Vec<[u32; 3]>) {
    let n = vertices.len();
    let mut state = State {
        x: vertices.to_vec(),
        faces: triangles.to_vec(),
        alive: vec![true; triangles.len()],
        vertex_faces: vec![Vec::new(); n],
        quadric: vec![Quadric::zeros(); n],
        boundary: vec![false; n],
        version: vec![0; n],
    };
    let mut edge_count: std::collections::BTreeMap<(u32, u32), (usize, usize)> = Default::default();
    for (f, tri) in triangles.iter().enumerate() {
        let [a, b, c] = tri.map(|i| vertices[i as usize]);
        let normal = (b - a).cross(&(c - a));
        let area = 0.5 * normal.norm();
        for &i in tri {
            state.vertex_faces[i as usize].push(f as u32);
            if area > 0.0 {
                state.quadric[i as usize] += plane_quadric(normal.normalize(), a, area);
            }
        }
        for k in 0..3 {
            let (p, q) = (tri[k], tri[(k + 1) % 3]);
            let entry = edge_count.entry((p.min(q), p.max(q))).or_insert((0, f));
            entry.0 += 1;
        }
    }
    // Boundary edges get a heavy plane through the edge, perpendicular to its face, so the
    // outline (hems, sleeve openings) keeps its shape.
    for (&(p, q), &(count, f)) in &edge_count {
        if count != 1 {
            continue;
        }
        state.boundary[p as usize] = true;
        state.boundary[q as usize] = true;
        let tri = triangles[f];
        let [a, b, c] = tri.map(|i| vertices[i as usize]);
        let face_normal = (b - a).cross(&(c - a));
        let (xp, xq) = (vertices[p as usize], vertices[q as usize]);
        let along = xq - xp;
        let side = along.cross(&face_normal);
        if side.norm() > 0.0 {
            let weight = 100.0 * along.norm_squared();
            let quadric = plane_quadric(side.normalize(), xp, weight);
            state.quadric[p as usize] += quadric;
            state.quadric[q as usize] += quadric;
        }
    }
    let mut heap = BinaryHeap::new();
    for &(p, q) in edge_count.keys() {
        if let Some(c) = state.candidate(p, q) {
            heap.push(c);
        }
    }
    collapse_all(&mut state, heap, n.saturating_sub(max_vertices), |state, u, w| state.candidate(u, w));
    // Short edges, shortest first (cost = length), with the same safety checks.
    let lengths: Vec<f64> = edge_count.keys().map(|&(p, q)| (vertices[p as usize] - vertices[q as usize]).norm()).collect();
    let limit = min_edge * lengths.iter().sum::<f64>() / lengths.len().max(1) as f64;
    let short = |state: &State, u: u32, v: u32| -> Option<Candidate> {
        let len = (state.x[u as usize] - state.x[v as usize]).norm();
        (len < limit).then(|| Candidate {
            cost: len,
            u: u.min(v),
            v: u.max(v),
            stamp: (state.version[u.min(v) as usize], state.version[u.max(v) as usize]),
        })
    };
    let mut heap: BinaryHeap<Candidate> = BinaryHeap::new();
    for f in 0..state.faces.len() {
        if !state.alive[f] {
            continue;
        }
        let t = state.faces[f];
        for k in 0..3 {
            if let Some(c) = short(&state, t[k], t[(k + 1) % 3]) {
                heap.push(c);
            }
        }
    }
    collapse_all(&mut state, heap, usize::MAX, short);
    let kept: Vec<[u32; 3]> = state.faces.iter().zip(&state.alive).filter(|(_, &alive)| alive).map(|(t, _)| *t).collect();
    super::mesh::compact(state.x, kept)
}

/// Collapses up to `budget` edges, cheapest first, skipping stale and unsafe candidates and
/// pushing the edges around each merged vertex as `next` rates them.
fn collapse_all(state: &mut State, mut heap: BinaryHeap<Candidate>, budget: usize, next: impl Fn(&State, u32, u32) -> Option<Candidate>) {
    let mut done = 0;
    while done < budget {
        let Some(c) = heap.pop() else { break };
        if (state.version[c.u as usize], state.version[c.v as usize]) != c.stamp
            || state.vertex_faces[c.u as usize].is_empty()
            || state.vertex_faces[c.v as usize].is_empty()
        {
            continue;
        }
        let Some(p) = state.target(c.u, c.v) else { continue };
        if !state.can_collapse(c.u, c.v, p) {
            continue;
        }
        state.collapse(c.u, c.v, p);
        done += 1;
        for w in state.neighbours(c.u) {
            if let Some(candidate) = next(state, c.u, w) {
                heap.push(candidate);
            }
        }
    }
}
