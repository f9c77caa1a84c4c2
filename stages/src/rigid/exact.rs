//! Hand-object penetration measured on the exact collision geometry (the URDF's primitives,
//! closed meshes and mesh hulls), both ways: how deep the hand's surface reaches into the
//! object, and how deep the object's surface reaches into the hand's shapes. Collision samples
//! only pre-filter; this is the judge, so a thin object edge or a corner between two samples
//! cannot slip through.
//!
//! Per element near the object, each way is a maximisation over a surface, solved by
//! candidates and then projected ascent from the best of them:
//! - *hand into object*, `max -sdf_object(p)` over the element's surface: candidates are the
//!   element's probe points within reach of the object (about 1.5 mm apart, mesh and hull
//!   vertices included); the ascent walks the element's surface away from the object's
//!   nearest surface point;
//! - *object into hand*, `max depth_element(x)` over the object's surface: candidates are the
//!   vertices of nearby object triangles, each triangle's point nearest the element's centre,
//!   and the object surface points nearest to probes that lie inside the object; the ascent
//!   walks the object's surface away from the element's nearest boundary point.
//!
//! Candidates alone do not suffice (the deepest point lies between probes), nor does a
//! shape's support point against each object face (a fingertip across a thin box has it past
//! the box's far side): the ascent from the best candidates does.

use super::scene::Scene;
use crate::hand::collision::{to_pose, Inside, Solid3};
use crate::hand::HandModel;
use nalgebra::{Isometry3, Point3};
use parry3d::bounding_volume::BoundingVolume;
use parry3d::math::Vector as PVec;
use parry3d::query::PointQuery;

fn p3(v: PVec) -> Point3<f64> {
    Point3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn pv(p: &Point3<f64>) -> PVec {
    PVec::new(p.x as f32, p.y as f32, p.z as f32)
}

/// Ascent steps per start; the step halves whenever it fails to go deeper.
const ASCENT_STEPS: usize = 24;
/// First ascent step (m): about the probe spacing, so the ascent can reach past a probe.
const FIRST_STEP: f64 = 1.0e-3;
/// Starts kept per direction: the deepest candidates, each ascended.
const STARTS: usize = 3;
/// Probes farther than this outside the object are not candidates (m): a penetration the
/// probes miss lies within the probe spacing of one of them.
const PROBE_REACH: f64 = 2.0e-3;

/// Depth of `q` (object frame) inside an element at `w` (0 outside), and the nearest boundary
/// point (object frame).
fn depth_in(inside: &Inside, w: &Isometry3<f64>, q: &Point3<f64>) -> (f64, Point3<f64>) {
    let (d, b) = inside.depth(&(w.inverse() * q));
    (d, w * b)
}

/// The deepest penetration (m) between `links` at object-frame poses `world` and the object,
/// measured both ways on the exact geometry; 0 when they do not overlap.
pub fn object_depth(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], links: &[usize]) -> f64 {
    depth_up_to(scene, hand, world, links, f64::INFINITY)
}

/// Does any of `links` reach deeper than `tol` into the object (or the object into it)? Like
/// [`object_depth`] `> tol`, but it stops at the first point found deeper than `tol`.
pub fn penetrates(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], links: &[usize], tol: f64) -> bool {
    depth_up_to(scene, hand, world, links, tol) > tol
}

/// [`object_depth`] when it is at most `stop`; otherwise some depth above `stop` (the first
/// found): a judge against a tolerance gets the exact value of what it accepts, cheaply.
pub(crate) fn depth_up_to(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], links: &[usize], stop: f64) -> f64 {
    let mut deepest: f64 = 0.0;
    for &l in links {
        for solid in hand.exact.solids_of(l) {
            let w = world[l] * solid.local;
            deepest = deepest.max(element_depth(scene, &solid, &w, stop));
            if deepest > stop {
                return deepest;
            }
        }
    }
    deepest
}

/// Both ways for one element at pose `w` (object frame); returns early with any depth above
/// `stop` it meets.
fn element_depth(scene: &Scene, solid: &Solid3, w: &Isometry3<f64>, stop: f64) -> f64 {
    let pose = to_pose(w);
    let aabb = solid.hull.compute_aabb(&pose);
    if !aabb.intersects(&scene.aabb().loosened(PROBE_REACH as f32)) {
        return 0.0;
    }
    let centre = p3(aabb.center());
    // The signed distance is 1-Lipschitz: a point at distance `r` from the centre lies at least
    // `sd(centre) - r` outside the object. An element wholly outside neither reaches into the
    // object nor holds any of it, and a cell (or probe) farther out than the reach is no
    // candidate: both are skipped without a query.
    let reach_of_box = (aabb.half_extents().length()) as f64;
    let (centre_sd, _) = scene.closest(&centre);
    if centre_sd > reach_of_box {
        return 0.0;
    }
    // Hand-surface candidates (depth in the object, point) and object-surface ones (depth in
    // the element, point).
    let mut hand_points: Vec<(f64, Point3<f64>)> = Vec::new();
    let mut object_points: Vec<(f64, Point3<f64>)> = Vec::new();
    // Object side: the vertices of nearby triangles, and each one's point nearest the centre.
    for tri in scene.triangles_in(&aabb) {
        let nearest = p3(tri.project_local_point(pv(&centre), true).point);
        for x in [p3(tri.a), p3(tri.b), p3(tri.c), nearest] {
            let d = depth_in(solid.inside, w, &x).0;
            if d > stop {
                return d;
            }
            object_points.push((d, x));
        }
    }
    // Hand side: probes within reach of the object, a cell at a time (a cell whose centre is
    // farther from the object than its radius plus the reach holds no such probe).
    for cell in solid.cells {
        let c = p3(pose * cell.centre);
        let radius = cell.radius as f64;
        if centre_sd - (c - centre).norm() > radius + PROBE_REACH {
            continue;
        }
        let (cell_sd, _) = scene.closest(&c);
        if cell_sd > radius + PROBE_REACH {
            continue;
        }
        for p in &solid.probes[cell.start..cell.end] {
            let q = p3(pose * *p);
            if cell_sd - (q - c).norm() > PROBE_REACH {
                continue;
            }
            let (sd, nearest) = scene.closest(&q);
            if sd > PROBE_REACH {
                continue;
            }
            if -sd > stop {
                return -sd;
            }
            hand_points.push((-sd, q));
            if sd < 0.0 {
                object_points.push((depth_in(solid.inside, w, &nearest).0, nearest));
            }
        }
    }
    let into_object =
        best_starts(&mut hand_points).into_iter().map(|start| ascend_hand_surface(scene, solid, w, start)).fold(0.0, f64::max);
    let into_hand = best_starts(&mut object_points)
        .into_iter()
        .filter(|s| s.0 > 0.0)
        .map(|start| ascend_object_surface(scene, solid, w, start))
        .fold(0.0, f64::max);
    into_object.max(into_hand)
}

/// The `STARTS` deepest candidates.
fn best_starts(points: &mut [(f64, Point3<f64>)]) -> Vec<(f64, Point3<f64>)> {
    points.sort_by(|x, y| y.0.total_cmp(&x.0));
    points.iter().take(STARTS).copied().collect()
}

/// Ascent of the depth inside the object over the element's surface, from `start` (depth, point
/// on the element's surface, object frame); returns the depth reached (0 if never inside).
fn ascend_hand_surface(scene: &Scene, solid: &Solid3, w: &Isometry3<f64>, start: (f64, Point3<f64>)) -> f64 {
    let (mut depth, mut p) = start;
    let mut step = FIRST_STEP.max(depth.abs());
    let to_shape = w.inverse();
    for _ in 0..ASCENT_STEPS {
        let (sd, c) = scene.closest(&p);
        // Deeper into the object: away from its nearest surface point when inside, towards it
        // when outside.
        let Some(dir) = ((p - c) * if sd < 0.0 { 1.0 } else { -1.0 }).try_normalize(1e-12) else { break };
        let moved = to_shape * (p + dir * step);
        let next = w * p3(solid.surface.project_local_point(pv(&moved), false).point);
        let d = -scene.signed_distance(&next);
        if d > depth {
            depth = d;
            p = next;
        } else {
            step *= 0.5;
        }
    }
    depth.max(0.0)
}

/// Ascent of the depth inside the element over the object's surface, from `start` (depth > 0,
/// point on the object's surface).
fn ascend_object_surface(scene: &Scene, solid: &Solid3, w: &Isometry3<f64>, start: (f64, Point3<f64>)) -> f64 {
    let (mut depth, mut x) = start;
    let mut step = FIRST_STEP.max(depth);
    for _ in 0..ASCENT_STEPS {
        let (_, boundary) = depth_in(solid.inside, w, &x);
        // Deeper is away from the element's nearest boundary point.
        let Some(dir) = (x - boundary).try_normalize(1e-12) else { break };
        let next = scene.closest(&(x + dir * step)).1;
        let (d, _) = depth_in(solid.inside, w, &next);
        if d > depth {
            depth = d;
            x = next;
        } else {
            step *= 0.5;
        }
    }
    depth
}
