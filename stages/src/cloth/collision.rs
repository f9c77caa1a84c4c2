//! Contact for cloth: a ground plane with Coulomb friction, and self-collision between vertices
//! and triangles and between edges, kept apart by a thickness, with Coulomb friction between
//! the layers.
//!
//! Self-collision is resolved on positions after the projective-dynamics solve. Each pair keeps
//! the side it was on at the start of the step, so a vertex that tunnelled through a triangle
//! within one step is put back on its side rather than pushed further through.

use super::mesh::ClothMesh;
use super::V3;
use serde::{Deserialize, Serialize};

/// A plane `normal · x = offset` with free space on the side the normal points to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plane {
    /// Unit normal pointing to the free side.
    pub normal: [f64; 3],
    /// The plane holds the points `x` with `normal . x = offset`.
    pub offset: f64,
}

impl Plane {
    /// The plane `z = height`, facing up.
    pub fn horizontal(height: f64) -> Plane {
        Plane { normal: [0.0, 1.0, 0.0], offset: height }
    }

    pub(crate) fn unit_normal(&self) -> V3 {
        V3::from(self.normal).normalize()
    }
}

/// Pushes free vertices out of the plane to `margin` above it; returns for each vertex the
/// distance it was pushed (0 when not in contact).
pub(crate) fn clamp_to_plane(plane: &Plane, margin: f64, x: &mut [V3], pinned: &[bool], pushed: &mut [f64]) {
    let n = plane.unit_normal();
    for i in 0..x.len() {
        pushed[i] = 0.0;
        if pinned[i] {
            continue;
        }
        let d = n.dot(&x[i]) - plane.offset - margin;
        if d < 0.0 {
            x[i] -= n * d;
            pushed[i] = -d;
        }
    }
}

/// Coulomb friction on the tangential motion of this step: a vertex pushed a distance `dn` out
/// of the plane may lose up to `mu · dn` of tangential displacement (velocity times dt), and
/// sticks when that covers all of it.
pub(crate) fn apply_friction(plane: &Plane, mu: f64, start: &[V3], x: &mut [V3], pushed: &[f64]) {
    let n = plane.unit_normal();
    for i in 0..x.len() {
        if pushed[i] <= 0.0 {
            continue;
        }
        let d = x[i] - start[i];
        let tangential = d - n * n.dot(&d);
        let len = tangential.norm();
        let allowed = mu * pushed[i];
        if len <= allowed {
            x[i] -= tangential;
        } else {
            x[i] -= tangential * (allowed / len);
        }
    }
}

/// Closest point on triangle (a, b, c) to p, as barycentric weights (Ericson, Real-Time Collision
/// Detection §5.1.5).
pub(crate) fn closest_on_triangle(p: V3, a: V3, b: V3, c: V3) -> [f64; 3] {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [1.0 - v - w, v, w]
}

/// Closest points of segments p0p1 and q0q1 as parameters (s, t) in [0, 1].
pub(crate) fn closest_on_segments(p0: V3, p1: V3, q0: V3, q1: V3) -> (f64, f64) {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let c = d1.dot(&r);
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let mut s = if denom > 1e-20 { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
    let mut t = if e > 1e-20 { (b * s + f) / e } else { 0.0 };
    if t < 0.0 {
        t = 0.0;
        s = if a > 1e-20 { (-c / a).clamp(0.0, 1.0) } else { 0.0 };
    } else if t > 1.0 {
        t = 1.0;
        s = if a > 1e-20 { ((b - c) / a).clamp(0.0, 1.0) } else { 0.0 };
    }
    (s, t)
}

/// Broad phase: a uniform grid over swept boxes, hashed into buckets filled by a counting sort
/// (linear time, elements in index order within a bucket), so candidate lists come out in the
/// same order on every run without sorting.
struct SweptGrid {
    cell: f64,
    mask: u64,
    /// Bucket b holds entries[starts[b]..starts[b + 1]], each (cell key, element).
    starts: Vec<u32>,
    entries: Vec<(u64, u32)>,
    /// Per element, the last query that reported it (dedupes without sorting).
    seen: Vec<u32>,
    query_id: u32,
}

fn cell_key(c: [i64; 3]) -> u64 {
    // Large odd multipliers mix the three cell coordinates; collisions only add candidates.
    (c[0].wrapping_mul(73_856_093) ^ c[1].wrapping_mul(19_349_663) ^ c[2].wrapping_mul(83_492_791)) as u64
}

fn cells_of(lo: V3, hi: V3, cell: f64) -> impl Iterator<Item = u64> {
    let a = [lo.x, lo.y, lo.z].map(|v| (v / cell).floor() as i64);
    let b = [hi.x, hi.y, hi.z].map(|v| (v / cell).floor() as i64);
    (a[0]..=b[0]).flat_map(move |i| (a[1]..=b[1]).flat_map(move |j| (a[2]..=b[2]).map(move |k| cell_key([i, j, k]))))
}

fn bucket(key: u64, mask: u64) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32 & mask) as usize
}

impl SweptGrid {
    fn build(boxes: &[(V3, V3)], cell: f64) -> SweptGrid {
        let keys: Vec<(u64, u32)> =
            boxes.iter().enumerate().flat_map(|(e, (lo, hi))| cells_of(*lo, *hi, cell).map(move |k| (k, e as u32))).collect();
        let buckets = (2 * keys.len()).next_power_of_two().max(16);
        let mask = (buckets - 1) as u64;
        let mut starts = vec![0u32; buckets + 1];
        for (k, _) in &keys {
            starts[bucket(*k, mask) + 1] += 1;
        }
        for b in 0..buckets {
            starts[b + 1] += starts[b];
        }
        let mut fill = starts.clone();
        let mut entries = vec![(0u64, 0u32); keys.len()];
        for (k, e) in keys {
            let b = bucket(k, mask);
            entries[fill[b] as usize] = (k, e);
            fill[b] += 1;
        }
        SweptGrid { cell, mask, starts, entries, seen: vec![u32::MAX; boxes.len()], query_id: 0 }
    }

    /// Elements whose cells meet the box, each once, in a fixed order.
    fn query(&mut self, lo: V3, hi: V3, out: &mut Vec<u32>) {
        out.clear();
        self.query_id = self.query_id.wrapping_add(1);
        for key in cells_of(lo, hi, self.cell) {
            let b = bucket(key, self.mask);
            for &(k, e) in &self.entries[self.starts[b] as usize..self.starts[b + 1] as usize] {
                if k == key && self.seen[e as usize] != self.query_id {
                    self.seen[e as usize] = self.query_id;
                    out.push(e);
                }
            }
        }
    }
}

fn swept_box(points: impl Iterator<Item = V3>, pad: f64) -> (V3, V3) {
    let mut lo = V3::repeat(f64::INFINITY);
    let mut hi = V3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    (lo - V3::repeat(pad), hi + V3::repeat(pad))
}

fn overlaps(a: &(V3, V3), b: &(V3, V3)) -> bool {
    (0..3).all(|k| a.0[k] <= b.1[k] && b.0[k] <= a.1[k])
}

/// One proximity constraint `Σ cᵢ xᵢ · n ≥ thickness` over four vertices (the first coefficient
/// belongs to the vertex or first edge, the others carry the opposite sign).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Contact {
    v: [u32; 4],
    c: [f64; 4],
    /// Reference direction from the start of the step; the pair must stay on this side.
    n: V3,
    /// Whether `n` is re-derived from the current triangle (vertex-triangle) on each pass.
    triangle: bool,
}

/// Finds pairs closer than the thickness (or crossed since `start`) and pushes them apart with
/// inverse-mass weighted position corrections, `passes` Gauss-Seidel sweeps in a fixed order.
/// After each sweep the ground (if any) pushes back what the sweep pushed into it, so a layer
/// lying on the ground holds still and the layer above it is the one that moves. Then Coulomb
/// friction `friction` acts on each pushed pair's relative tangential motion since `start`, and
/// the ground once more. Returns the number of contacts found.
#[allow(clippy::too_many_arguments)]
pub(crate) fn resolve_self_collisions(
    mesh: &ClothMesh,
    start: &[V3],
    x: &mut [V3],
    inv_mass: &[f64],
    pinned: &[bool],
    cell: f64,
    thickness: f64,
    passes: usize,
    friction: f64,
    ground: Option<(&Plane, f64)>,
) -> usize {
    let contacts = find_contacts(mesh, start, x, inv_mass, cell, thickness);
    let mut pushed = vec![0.0; x.len()];
    // Total gap correction of each contact this step: the budget of its friction.
    let mut corrected = vec![0.0; contacts.len()];
    for _ in 0..passes {
        let mut worst: f64 = 0.0;
        for (contact, total) in contacts.iter().zip(&mut corrected) {
            let correction = project_contact(contact, x, inv_mass, thickness);
            *total += correction;
            worst = worst.max(correction);
        }
        if let Some((plane, margin)) = ground {
            clamp_to_plane(plane, margin, x, pinned, &mut pushed);
        }
        if worst < 1e-3 * thickness {
            break;
        }
    }
    if friction > 0.0 {
        for (contact, &total) in contacts.iter().zip(&corrected) {
            if total > 0.0 {
                apply_contact_friction(contact, start, x, inv_mass, friction, total);
            }
        }
    }
    if let Some((plane, margin)) = ground {
        clamp_to_plane(plane, margin, x, pinned, &mut pushed);
    }
    contacts.len()
}

fn find_contacts(mesh: &ClothMesh, start: &[V3], x: &[V3], inv_mass: &[f64], cell: f64, thickness: f64) -> Vec<Contact> {
    let tri_boxes: Vec<(V3, V3)> =
        mesh.triangles.iter().map(|t| swept_box(t.iter().flat_map(|&v| [start[v as usize], x[v as usize]]), thickness)).collect();
    let mut grid = SweptGrid::build(&tri_boxes, cell);
    let mut contacts = Vec::new();
    let mut candidates = Vec::new();
    for v in 0..x.len() {
        let vbox = swept_box([start[v], x[v]].into_iter(), thickness);
        grid.query(vbox.0, vbox.1, &mut candidates);
        for &t in &candidates {
            let tri = mesh.triangles[t as usize];
            if tri.contains(&(v as u32)) || !overlaps(&vbox, &tri_boxes[t as usize]) {
                continue;
            }
            if inv_mass[v] == 0.0 && tri.iter().all(|&i| inv_mass[i as usize] == 0.0) {
                continue;
            }
            let [a, b, c] = tri.map(|i| x[i as usize]);
            let w = closest_on_triangle(x[v], a, b, c);
            let q = a * w[0] + b * w[1] + c * w[2];
            // How far the vertex moved against the triangle this step.
            let relative = ((x[v] - start[v]) - (0..3).map(|k| (x[tri[k] as usize] - start[tri[k] as usize]) * w[k]).sum::<V3>()).norm();
            // Most candidates are neighbours in the same sheet, farther than a contact or a
            // crossing can be (a crossing lies over the triangle, so its depth is this
            // distance): drop them before the tests below. The margin keeps rounding from
            // dropping a pair those tests would take.
            if (x[v] - q).norm() > (thickness + relative) * (1.0 + 1e-9) {
                continue;
            }
            let [a0, b0, c0] = tri.map(|i| start[i as usize]);
            let n0 = (b0 - a0).cross(&(c0 - a0));
            let n = (b - a).cross(&(c - a));
            if n0.norm_squared() < 1e-30 || n.norm_squared() < 1e-30 {
                continue;
            }
            let (n0, n) = (n0.normalize(), n.normalize());
            // The side comes from the start of the step when the vertex was then clearly off the
            // triangle's plane (its offset mostly along the normal) and near enough to reach it
            // within the step. Otherwise — arriving edge-on or around an edge — only a vertex over
            // the triangle now is a contact, on the side it is on now.
            let w0 = closest_on_triangle(start[v], a0, b0, c0);
            let offset0 = start[v] - (a0 * w0[0] + b0 * w0[1] + c0 * w0[2]);
            let before = offset0.dot(&n0);
            let remembered =
                before.abs() > 0.25 * thickness && before.abs() >= 0.5 * offset0.norm() && offset0.norm() < 2.0 * thickness + relative;
            let interior = w.iter().all(|&wi| wi > 1e-9);
            let side = if remembered {
                before.signum()
            } else if interior {
                if (x[v] - q).dot(&n) >= 0.0 {
                    1.0
                } else {
                    -1.0
                }
            } else {
                continue;
            };
            let n = n * side;
            let gap = (x[v] - q).dot(&n);
            // A crossing this step can be at most as deep as the pair's relative motion; a deeper
            // "crossing" is a triangle that turned over, not a vertex that went through.
            let crossed = remembered && gap < 0.0 && interior && -gap < thickness + relative;
            if ((x[v] - q).norm() < thickness || crossed) && !touching_at_rest_vt(mesh, v, tri, thickness) {
                contacts.push(Contact { v: [v as u32, tri[0], tri[1], tri[2]], c: [1.0, w[0], w[1], w[2]], n, triangle: true });
            }
        }
    }
    // Edge pairs only act when closer than the thickness now, so their boxes are the current
    // positions padded by half of it (much tighter than swept boxes).
    let edge_boxes: Vec<(V3, V3)> = mesh.edges.iter().map(|e| swept_box(e.v.iter().map(|&v| x[v as usize]), 0.5 * thickness)).collect();
    let mut grid = SweptGrid::build(&edge_boxes, cell);
    for (i, e) in mesh.edges.iter().enumerate() {
        grid.query(edge_boxes[i].0, edge_boxes[i].1, &mut candidates);
        for &j in candidates.iter().filter(|&&j| j as usize > i) {
            let f = mesh.edges[j as usize];
            if f.v.iter().any(|v| e.v.contains(v)) || !overlaps(&edge_boxes[i], &edge_boxes[j as usize]) {
                continue;
            }
            let ids = [e.v[0], e.v[1], f.v[0], f.v[1]];
            if ids.iter().all(|&k| inv_mass[k as usize] == 0.0) {
                continue;
            }
            let [p0, p1, q0, q1] = ids.map(|k| x[k as usize]);
            let (s, t) = closest_on_segments(p0, p1, q0, q1);
            let d = (p0 + (p1 - p0) * s) - (q0 + (q1 - q0) * t);
            if d.norm() >= thickness {
                continue;
            }
            if touching_at_rest_ee(mesh, ids, thickness) {
                continue;
            }
            let [sp0, sp1, sq0, sq1] = ids.map(|k| start[k as usize]);
            let (s0, t0) = closest_on_segments(sp0, sp1, sq0, sq1);
            let d0 = (sp0 + (sp1 - sp0) * s0) - (sq0 + (sq1 - sq0) * t0);
            let reference = if d0.norm() > 0.25 * thickness { d0 } else { d };
            if reference.norm_squared() < 1e-24 {
                continue;
            }
            contacts.push(Contact { v: ids, c: [1.0 - s, s, 1.0 - t, t], n: reference.normalize(), triangle: false });
        }
    }
    contacts
}

/// Pairs already closer than the thickness in the rest shape (seams, tight folds of a draped
/// garment) are not contacts: pushing them apart would fight the rest shape every step.
fn touching_at_rest_vt(mesh: &ClothMesh, v: usize, tri: [u32; 3], thickness: f64) -> bool {
    let [a, b, c] = tri.map(|i| mesh.rest[i as usize]);
    let w = closest_on_triangle(mesh.rest[v], a, b, c);
    (mesh.rest[v] - (a * w[0] + b * w[1] + c * w[2])).norm() < thickness
}

fn touching_at_rest_ee(mesh: &ClothMesh, ids: [u32; 4], thickness: f64) -> bool {
    let [p0, p1, q0, q1] = ids.map(|k| mesh.rest[k as usize]);
    let (s, t) = closest_on_segments(p0, p1, q0, q1);
    ((p0 + (p1 - p0) * s) - (q0 + (q1 - q0) * t)).norm() < thickness
}

/// The contact's current normal (vertex-triangle: re-derived from the triangle, on the side the
/// pair started on) and the sign of each of its four vertices in the gap.
fn normal_and_signs(contact: &Contact, x: &[V3]) -> Option<(V3, [f64; 4])> {
    let [_, i1, i2, i3] = contact.v.map(|v| v as usize);
    if contact.triangle {
        let cur = (x[i2] - x[i1]).cross(&(x[i3] - x[i1]));
        if cur.norm_squared() < 1e-30 {
            return None;
        }
        let cur = cur.normalize();
        Some((if cur.dot(&contact.n) >= 0.0 { cur } else { -cur }, [1.0, -1.0, -1.0, -1.0]))
    } else {
        Some((contact.n, [1.0, 1.0, -1.0, -1.0]))
    }
}

/// Moves the four vertices of one contact so its gap reaches the thickness; returns the
/// correction made (0 when already apart).
fn project_contact(contact: &Contact, x: &mut [V3], inv_mass: &[f64], thickness: f64) -> f64 {
    let Some((n, sign)) = normal_and_signs(contact, x) else { return 0.0 };
    let ids = contact.v.map(|v| v as usize);
    let c = contact.c;
    let gap: f64 = (0..4).map(|k| x[ids[k]].dot(&n) * (sign[k] * c[k])).sum();
    let violation = thickness - gap;
    if violation <= 0.0 {
        return 0.0;
    }
    let weight: f64 = (0..4).map(|k| c[k] * c[k] * inv_mass[ids[k]]).sum();
    if weight <= 0.0 {
        return 0.0;
    }
    let lambda = violation / weight;
    for k in 0..4 {
        x[ids[k]] += n * (sign[k] * c[k] * inv_mass[ids[k]] * lambda);
    }
    violation
}

/// Coulomb friction between the two sides of a contact, on this step's relative tangential
/// motion: a contact whose gap was corrected by `pushed` may lose up to `mu · pushed` of it,
/// and sticks when that covers all of it (as the ground does). Without it, layers slide on
/// each other freely and a garment lying on itself keeps creeping (the real T-shirt after a
/// 6 s settle: 0.0013 du/s over 0.2 s without, 0.0002 with μ = 0.4).
fn apply_contact_friction(contact: &Contact, start: &[V3], x: &mut [V3], inv_mass: &[f64], mu: f64, pushed: f64) {
    let Some((n, sign)) = normal_and_signs(contact, x) else { return };
    let ids = contact.v.map(|v| v as usize);
    let c = contact.c;
    let relative: V3 = (0..4).map(|k| (x[ids[k]] - start[ids[k]]) * (sign[k] * c[k])).sum();
    let tangential = relative - n * n.dot(&relative);
    let len = tangential.norm();
    let weight: f64 = (0..4).map(|k| c[k] * c[k] * inv_mass[ids[k]]).sum();
    if len <= 1e-15 || weight <= 0.0 {
        return;
    }
    let removed = tangential * ((mu * pushed).min(len) / len);
    for k in 0..4 {
        x[ids[k]] -= removed * (sign[k] * c[k] * inv_mass[ids[k]] / weight);
    }
}
