//! Hand-object penetration measured on the exact collision geometry (the URDF's primitives and
//! mesh hulls), both ways: how deep the hand's surface reaches into the object, and how deep the
//! object's surface reaches into the hand's shapes. Collision samples only pre-filter; this is
//! the judge, so a thin object edge or a corner between two samples cannot slip through.
//!
//! For every object triangle near a link shape:
//! - *hand into object*: the shape's support point against the triangle's outward normal is
//!   the shape's point deepest behind the triangle's plane; its true depth comes from the
//!   object's exact signed distance (so concave objects are judged right);
//! - *object into hand*: the triangle's vertices, and the point of the triangle deepest inside
//!   the shape, found by projected ascent of the depth (a concave function inside a convex
//!   shape, so the ascent does not stall on a false maximum).
//!
//! A triangle whose plane the shape does not cross can take part in neither, and is skipped.

use super::scene::Scene;
use crate::hand::collision::{to_pose, Inside};
use crate::hand::HandModel;
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::Vector as PVec;
use parry3d::query::PointQuery;

fn p3(v: PVec) -> Point3<f64> {
    Point3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn pv(p: &Point3<f64>) -> PVec {
    PVec::new(p.x as f32, p.y as f32, p.z as f32)
}

/// Ascent steps for the deepest point of a triangle inside a shape.
const ASCENT_STEPS: usize = 12;

/// Depth of `q` (object frame) inside an element at `w` (0 outside), and the nearest boundary
/// point (object frame).
fn depth_in(inside: &Inside, w: &Isometry3<f64>, q: &Point3<f64>) -> (f64, Point3<f64>) {
    let (d, b) = inside.depth(&(w.inverse() * q));
    (d, w * b)
}

/// The deepest penetration (m) between `links` at object-frame poses `world` and the object,
/// measured both ways on the exact geometry; 0 when they do not overlap.
pub fn object_depth(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], links: &[usize]) -> f64 {
    let mut deepest: f64 = 0.0;
    for &l in links {
        for (local, shape, inside) in hand.exact.solids_of(l) {
            let w = world[l] * local;
            let pose = to_pose(&w);
            let aabb = shape.compute_aabb(&pose);
            let support = shape.as_support_map().expect("link shapes are convex");
            for tri in scene.triangles_in(&aabb) {
                let (a, b, c) = (p3(tri.a), p3(tri.b), p3(tri.c));
                let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-12) else { continue };
                // Hand into object: the shape's point deepest behind the triangle's plane.
                let dir = w.rotation.inverse() * (-n);
                let s = w * p3(support.local_support_point(PVec::new(dir.x as f32, dir.y as f32, dir.z as f32)));
                if (a - s).dot(&n) <= 0.0 {
                    continue;
                }
                let sd = scene.signed_distance(&s);
                deepest = deepest.max(-sd);
                // Object into hand: vertices, then ascent from the best start.
                let mut best = (0.0, a);
                for v in [a, b, c] {
                    let (d, _) = depth_in(inside, &w, &v);
                    if d > best.0 {
                        best = (d, v);
                    }
                }
                let centre = w * Point3::origin();
                let start = closest_on_triangle(&tri, &centre);
                let (d, _) = depth_in(inside, &w, &start);
                if d >= best.0 {
                    best = (d, start);
                }
                deepest = deepest.max(ascend(inside, &w, &tri, &n, best));
            }
        }
    }
    deepest
}

fn closest_on_triangle(tri: &parry3d::shape::Triangle, p: &Point3<f64>) -> Point3<f64> {
    p3(tri.project_local_point(pv(p), true).point)
}

/// Projected ascent of the depth inside the shape over the triangle, from `start` (its depth,
/// its point). The step halves whenever it fails to go deeper.
fn ascend(inside: &Inside, w: &Isometry3<f64>, tri: &parry3d::shape::Triangle, n: &Vector3<f64>, start: (f64, Point3<f64>)) -> f64 {
    let (mut depth, mut q) = start;
    if depth <= 0.0 {
        return 0.0;
    }
    let mut step = depth;
    for _ in 0..ASCENT_STEPS {
        let (_, boundary) = depth_in(inside, w, &q);
        // Deeper is away from the nearest boundary point, within the triangle's plane.
        let away = q - boundary;
        let along = away - n * away.dot(n);
        let Some(dir) = along.try_normalize(1e-12) else { break };
        let next = closest_on_triangle(tri, &(q + dir * step));
        let (d, _) = depth_in(inside, w, &next);
        if d > depth {
            depth = d;
            q = next;
        } else {
            step *= 0.5;
        }
    }
    depth
}
