//! The generalized winding number of a triangle mesh (Jacobson et al. 2013), evaluated fast
//! through a bounding hierarchy with a dipole far field (Barill et al. 2018, "Fast Winding
//! Numbers for Soups and Clouds").
//!
//! For a closed, outward-wound mesh the winding number is 1 inside and 0 outside; for an open
//! scan it degrades gracefully: it stays near 1 deep inside and near 0 far outside, and across a
//! hole it moves smoothly from one to the other instead of letting the outside leak in the way a
//! flood fill does. Overlapping pieces add up (2 where two solids overlap), so `|w| > 1/2` is a
//! robust inside test for soups, open scans and self-intersecting meshes alike.

use crate::mesh::{add, cross, dot, norm, scale, sub, TriMesh, Vec3};

/// Triangles per leaf.
const LEAF_SIZE: usize = 8;

/// A node is replaced by its expansion when the query is farther from its centre than this many
/// times its radius (Barill et al. use 2). With the first-order expansion used here the sum
/// stays within a few hundredths of the exact one (the tests bound it), far inside the margin
/// of an inside test that thresholds at 1/2.
const FAR_FACTOR: f64 = 2.0;

const FOUR_PI: f64 = 4.0 * std::f64::consts::PI;

struct Node {
    /// Area-weighted centroid of the node's triangles.
    center: Vec3,
    /// Largest distance from `center` to a vertex of the node's triangles.
    radius: f64,
    /// Sum of the triangles' area vectors (half the edge cross product): the dipole moment.
    dipole: Vec3,
    /// Sum over triangles of `area vector (centroid - center)^T`: the next term of the expansion.
    spread: [[f64; 3]; 3],
    /// `Some((left, right))` node indices, or `None` for a leaf over `tris[start..end]`.
    children: Option<(u32, u32)>,
    start: u32,
    end: u32,
}

/// A mesh prepared for winding-number queries.
pub(crate) struct WindingTree {
    /// Triangles in leaf order.
    tris: Vec<[Vec3; 3]>,
    nodes: Vec<Node>,
}

/// Signed solid angle of triangle `(a, b, c)` seen from the origin, over 4 pi (Van Oosterom and
/// Strackee 1983): positive when the triangle winds counter-clockwise seen from the origin's
/// far side, i.e. when the origin is behind its outward normal.
fn triangle_winding(a: Vec3, b: Vec3, c: Vec3) -> f64 {
    let (la, lb, lc) = (norm(a), norm(b), norm(c));
    let numerator = dot(a, cross(b, c));
    let denominator = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
    2.0 * atan2(numerator, denominator) / FOUR_PI
}

/// `y.atan2(x)` within 5e-8 rad, several times faster than libm's (it took a fifth of the
/// rebuilt route's time): an odd polynomial for atan on [0, 1] (least-squares fit on Chebyshev
/// nodes), then the octant. Signs, zeros included, follow `f64::atan2`.
fn atan2(y: f64, x: f64) -> f64 {
    const C: [f64; 8] = [0.99999944, -0.33330107, 0.19948509, -0.13915802, 0.09656256, -0.05606318, 0.02194661, -0.00407331];
    let (ax, ay) = (x.abs(), y.abs());
    let (small, large) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if large == 0.0 {
        // Both zero: 0 or pi by the sign of x, with the sign of y (as atan2 does).
        let a = if x.is_sign_negative() { std::f64::consts::PI } else { 0.0 };
        return a.copysign(y);
    }
    let t = small / large;
    let t2 = t * t;
    let mut a = t * (C[0] + t2 * (C[1] + t2 * (C[2] + t2 * (C[3] + t2 * (C[4] + t2 * (C[5] + t2 * (C[6] + t2 * C[7])))))));
    if ay > ax {
        a = std::f64::consts::FRAC_PI_2 - a;
    }
    if x.is_sign_negative() {
        a = std::f64::consts::PI - a;
    }
    a.copysign(y)
}

impl WindingTree {
    /// Build the hierarchy (deterministic: the same mesh gives the same tree and the same sums).
    pub(crate) fn new(mesh: &TriMesh) -> WindingTree {
        let mut order: Vec<usize> = (0..mesh.faces.len()).collect();
        let centroids: Vec<Vec3> = (0..mesh.faces.len())
            .map(|f| {
                let [a, b, c] = mesh.triangle(f);
                scale(add(add(a, b), c), 1.0 / 3.0)
            })
            .collect();
        let mut tree = WindingTree { tris: Vec::with_capacity(order.len()), nodes: Vec::new() };
        if !order.is_empty() {
            tree.build(mesh, &centroids, &mut order);
        }
        tree
    }

    /// Append the node over `faces` (and its subtree); returns its index.
    fn build(&mut self, mesh: &TriMesh, centroids: &[Vec3], faces: &mut [usize]) -> u32 {
        let index = self.nodes.len() as u32;
        let (mut dipole, mut weighted, mut area) = ([0.0; 3], [0.0; 3], 0.0);
        for &f in faces.iter() {
            let half_cross = scale(mesh.face_cross(f), 0.5);
            let a = norm(half_cross);
            dipole = add(dipole, half_cross);
            weighted = add(weighted, scale(centroids[f], a));
            area += a;
        }
        let center = if area > 0.0 {
            scale(weighted, 1.0 / area)
        } else {
            scale(faces.iter().fold([0.0; 3], |s, &f| add(s, centroids[f])), 1.0 / faces.len() as f64)
        };
        let radius = faces.iter().flat_map(|&f| mesh.triangle(f)).map(|v| norm(sub(v, center))).fold(0.0, f64::max);
        let mut spread = [[0.0; 3]; 3];
        for &f in faces.iter() {
            let (n, d) = (scale(mesh.face_cross(f), 0.5), sub(centroids[f], center));
            for (row, nj) in spread.iter_mut().zip(n) {
                for (m, dk) in row.iter_mut().zip(d) {
                    *m += nj * dk;
                }
            }
        }
        self.nodes.push(Node { center, radius, dipole, spread, children: None, start: 0, end: 0 });
        if faces.len() <= LEAF_SIZE {
            let start = self.tris.len() as u32;
            self.tris.extend(faces.iter().map(|&f| mesh.triangle(f)));
            let node = &mut self.nodes[index as usize];
            (node.start, node.end) = (start, self.tris.len() as u32);
            return index;
        }
        // Split at the median centroid along the widest axis of the centroids' bounds.
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for &f in faces.iter() {
            for k in 0..3 {
                lo[k] = lo[k].min(centroids[f][k]);
                hi[k] = hi[k].max(centroids[f][k]);
            }
        }
        let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).unwrap_or(0);
        let mid = faces.len() / 2;
        faces.select_nth_unstable_by(mid, |&a, &b| centroids[a][axis].total_cmp(&centroids[b][axis]).then(a.cmp(&b)));
        let (left_faces, right_faces) = faces.split_at_mut(mid);
        let left = self.build(mesh, centroids, left_faces);
        let right = self.build(mesh, centroids, right_faces);
        self.nodes[index as usize].children = Some((left, right));
        index
    }

    /// The winding number at `q`.
    pub(crate) fn winding_number(&self, q: Vec3) -> f64 {
        if self.nodes.is_empty() {
            return 0.0;
        }
        let mut total = 0.0;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i as usize];
            let r = sub(node.center, q);
            let distance = norm(r);
            if distance > FAR_FACTOR * node.radius {
                // Far field: each triangle is a dipole `a n` at its centroid c, seen through the
                // kernel f(c) = (c - q) / (4 pi |c - q|^3); expanding f about the node's centre,
                // f(c) ~ f(center) + J (c - center) with J = (I - 3 u u^T) / (4 pi |r|^3).
                let r3 = distance * distance * distance;
                let u = scale(r, 1.0 / distance);
                let m = &node.spread;
                let trace = m[0][0] + m[1][1] + m[2][2];
                let umu: f64 = (0..3).map(|j| u[j] * dot(m[j], u)).sum();
                total += (dot(node.dipole, r) + trace - 3.0 * umu) / (FOUR_PI * r3);
                continue;
            }
            match node.children {
                Some((left, right)) => {
                    stack.push(right);
                    stack.push(left);
                }
                None => {
                    for &[a, b, c] in &self.tris[node.start as usize..node.end as usize] {
                        total += triangle_winding(sub(a, q), sub(b, q), sub(c, q));
                    }
                }
            }
        }
        total
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A UV sphere of radius `r` with outward winding, `n` rings.
    pub(crate) fn sphere(r: f64, n: usize) -> TriMesh {
        let mut vertices = vec![[0.0, 0.0, r]];
        for i in 1..n {
            let theta = std::f64::consts::PI * i as f64 / n as f64;
            for j in 0..2 * n {
                let phi = std::f64::consts::PI * j as f64 / n as f64;
                vertices.push([r * theta.sin() * phi.cos(), r * theta.sin() * phi.sin(), r * theta.cos()]);
            }
        }
        vertices.push([0.0, 0.0, -r]);
        let ring = |i: usize, j: usize| (1 + (i - 1) * 2 * n + j % (2 * n)) as u32;
        let bottom = vertices.len() as u32 - 1;
        let mut faces = Vec::new();
        for j in 0..2 * n {
            faces.push([0, ring(1, j), ring(1, j + 1)]);
            faces.push([bottom, ring(n - 1, j + 1), ring(n - 1, j)]);
        }
        for i in 1..n - 1 {
            for j in 0..2 * n {
                faces.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
                faces.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
            }
        }
        TriMesh { vertices, faces }
    }

    fn exact(mesh: &TriMesh, q: Vec3) -> f64 {
        (0..mesh.faces.len())
            .map(|f| {
                let [a, b, c] = mesh.triangle(f);
                triangle_winding(sub(a, q), sub(b, q), sub(c, q))
            })
            .sum()
    }

    fn probes() -> Vec<Vec3> {
        (0..400)
            .map(|i| {
                let t = i as f64;
                [((t * 0.618).fract() - 0.5) * 2.4, ((t * 0.414).fract() - 0.5) * 2.4, ((t * 0.732).fract() - 0.5) * 2.4]
            })
            .collect()
    }

    #[test]
    fn the_fast_atan2_matches_the_library_s() {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut worst = 0.0_f64;
        for _ in 0..200_000 {
            let (y, x) = (next() * 10f64.powf(3.0 * next()), next() * 10f64.powf(3.0 * next()));
            worst = worst.max((atan2(y, x) - y.atan2(x)).abs());
        }
        assert!(worst < 1e-7, "{worst}");
        for (y, x) in [(0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0), (0.0, -1.0), (-0.0, -1.0), (1.0, 0.0), (-1.0, -0.0), (2.0, 2.0)]
        {
            let (ours, libm): (f64, f64) = (atan2(y, x), y.atan2(x));
            assert!((ours - libm).abs() < 1e-7 && ours.is_sign_negative() == libm.is_sign_negative(), "atan2({y}, {x}): {ours} vs {libm}");
        }
    }

    #[test]
    fn a_closed_sphere_is_one_inside_and_zero_outside() {
        let s = sphere(0.8, 24);
        let tree = WindingTree::new(&s);
        for q in probes() {
            let w = tree.winding_number(q);
            let d = norm(q);
            if d < 0.75 {
                assert!((w - 1.0).abs() < 0.05, "inside at {q:?}: {w}");
            } else if d > 0.85 {
                assert!(w.abs() < 0.05, "outside at {q:?}: {w}");
            }
        }
    }

    #[test]
    fn the_far_field_stays_close_to_the_exact_sum() {
        let s = sphere(0.8, 24);
        let tree = WindingTree::new(&s);
        let worst = probes().into_iter().map(|q| (tree.winding_number(q) - exact(&s, q)).abs()).fold(0.0, f64::max);
        // The inside test thresholds at 1/2; a tenth of that margin is plenty.
        assert!(worst < 0.05, "largest error against the exact sum: {worst}");
    }

    #[test]
    fn a_hole_in_the_top_keeps_the_inside_inside() {
        // Remove every face above z = 0.6 r (a cap of about 20 % of the area).
        let mut s = sphere(1.0, 24);
        let vertices = s.vertices.clone();
        s.faces.retain(|t| t.iter().any(|&i| vertices[i as usize][2] < 0.6));
        let tree = WindingTree::new(&s);
        assert!(tree.winding_number([0.0, 0.0, 0.0]) > 0.75, "the centre is inside");
        assert!(tree.winding_number([0.0, 0.0, -0.5]) > 0.9, "the bottom half is inside");
        assert!(tree.winding_number([0.0, 0.0, 2.0]) < 0.25, "above the hole is outside");
        assert!(tree.winding_number([0.0, 0.0, -2.0]).abs() < 0.05, "below is outside");
    }
}
