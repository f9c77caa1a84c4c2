//! The physics check (paper section III-B, "rigid success"): push the object with the contact
//! forces in rapier — its true mass and inertia, no gravity — for the motion's horizon, then
//! compare where its points went with the target cloud.

use nalgebra::{Matrix3, Point3, Vector3};
use rapier3d::prelude::*;

/// The paper's rigid success: the pushed object's points within this mean distance of the
/// target cloud (m) ...
pub const SUCCESS_TOLERANCE: f64 = 1e-3;
/// ... simulated in this many steps over the motion's horizon.
pub const SUCCESS_STEPS: usize = 200;

#[derive(Clone, Debug)]
/// The outcome of pushing the object with the forces in rapier.
pub struct PhysicsCheck {
    /// Mean distance of the cloud from the target at the end (m).
    pub mean_error: f64,
    /// Largest distance of a cloud point from the target at the end (m).
    pub max_error: f64,
    /// Mean point distance within the tolerance.
    pub success: bool,
}

/// Apply `forces` at `contacts` (object frame, origin at the centre of mass) as a constant
/// wrench for `dt` seconds in `steps` steps; compare the moved `points` with `target`.
#[allow(clippy::too_many_arguments)]
pub fn check(
    points: &[Point3<f64>],
    target: &[Point3<f64>],
    mass: f64,
    inertia: &Matrix3<f64>,
    contacts: &[Point3<f64>],
    forces: &[Vector3<f64>],
    dt: f64,
    steps: usize,
    tolerance: f64,
) -> PhysicsCheck {
    let force: Vector3<f64> = forces.iter().sum();
    let torque: Vector3<f64> = contacts.iter().zip(forces).map(|(p, f)| p.coords.cross(f)).sum();
    let mut world = empty_world(dt, steps);
    let props = MassProperties::with_inertia_matrix(Vector::ZERO, mass as f32, to_rapier(inertia));
    let body = RigidBodyBuilder::dynamic().additional_mass_properties(props).can_sleep(false).build();
    let handle = world.insert_body(body);
    let pose = push(&mut world, handle, &force, &torque, steps);
    compare(points, target, |_| true, &pose, tolerance)
}

/// Apply a constant force and torque (about the body's centre of mass) to `body` and step the
/// world `steps` times; where the body ends up.
fn push(world: &mut PhysicsWorld, body: RigidBodyHandle, force: &Vector3<f64>, torque: &Vector3<f64>, steps: usize) -> Pose {
    let v = |x: &Vector3<f64>| Vector::new(x.x as f32, x.y as f32, x.z as f32);
    let b = &mut world.bodies[body];
    b.add_force(v(force), true);
    b.add_torque(v(torque), true);
    for _ in 0..steps {
        world.step();
    }
    *world.bodies[body].position()
}

/// No gravity (the labels' motions come from the contact forces alone), `steps` steps over `dt`.
fn empty_world(dt: f64, steps: usize) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    world.integration_parameters.dt = (dt / steps as f64) as f32;
    world
}

fn to_rapier(m: &Matrix3<f64>) -> Matrix {
    Matrix::from_cols_array(&[
        m[(0, 0)] as f32,
        m[(1, 0)] as f32,
        m[(2, 0)] as f32,
        m[(0, 1)] as f32,
        m[(1, 1)] as f32,
        m[(2, 1)] as f32,
        m[(0, 2)] as f32,
        m[(1, 2)] as f32,
        m[(2, 2)] as f32,
    ])
}

/// Distances from the points moved by `pose` (those for which `moves` says so; the others
/// stay) to their targets.
fn compare(points: &[Point3<f64>], target: &[Point3<f64>], moves: impl Fn(usize) -> bool, pose: &Pose, tolerance: f64) -> PhysicsCheck {
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    for (i, (p, t)) in points.iter().zip(target).enumerate() {
        let q = Vector::new(p.x as f32, p.y as f32, p.z as f32);
        let moved = if moves(i) { pose.transform_point(q) } else { q };
        let d = ((moved.x as f64 - t.x).powi(2) + (moved.y as f64 - t.y).powi(2) + (moved.z as f64 - t.z).powi(2)).sqrt();
        sum += d;
        max = max.max(d);
    }
    let mean_error = sum / points.len().max(1) as f64;
    PhysicsCheck { mean_error, max_error: max, success: mean_error <= tolerance }
}

/// A one-joint object as the physics check needs it, all in the object frame: the joint, and
/// the moving part's mass, centre of mass and inertia about that centre.
pub struct JointBody {
    /// Whether the joint turns (else it slides).
    pub revolute: bool,
    /// Unit joint axis.
    pub axis: Vector3<f64>,
    /// A point on the axis.
    pub origin: Point3<f64>,
    /// Mass of the moving part.
    pub part_mass: f64,
    /// Centre of mass of the moving part.
    pub part_com: Point3<f64>,
    /// Inertia of the moving part about its centre of mass.
    pub part_inertia: Matrix3<f64>,
}

/// The joint-space physics check: the base is fixed, the part hangs on a rapier impulse joint;
/// `forces` act at `contacts` on the part for `dt`; the moved cloud (`part[i]` says which
/// points move) is compared with `target`. (rapier 0.36's multibody revolute joint turned the
/// part about 2θ² too far here, 6 % at θ = 0.03 rad, where its impulse joint is within 0.15 %
/// of the closed form; see the test below.)
#[allow(clippy::too_many_arguments)]
pub fn check_joint(
    points: &[Point3<f64>],
    part: &[bool],
    target: &[Point3<f64>],
    joint: &JointBody,
    contacts: &[Point3<f64>],
    forces: &[Vector3<f64>],
    dt: f64,
    steps: usize,
    tolerance: f64,
) -> PhysicsCheck {
    let v = |x: Vector3<f64>| Vector::new(x.x as f32, x.y as f32, x.z as f32);
    let mut world = empty_world(dt, steps);
    let base = world.insert_body(RigidBodyBuilder::fixed().build());
    let props = MassProperties::with_inertia_matrix(v(joint.part_com.coords), joint.part_mass as f32, to_rapier(&joint.part_inertia));
    let moving = world.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(props).can_sleep(false).build());
    let (axis, anchor) = (v(joint.axis.normalize()), v(joint.origin.coords));
    if joint.revolute {
        world.insert_impulse_joint(base, moving, RevoluteJointBuilder::new(axis).local_anchor1(anchor).local_anchor2(anchor));
    } else {
        world.insert_impulse_joint(base, moving, PrismaticJointBuilder::new(axis).local_anchor1(anchor).local_anchor2(anchor));
    }
    // Force and torque about the part's centre of mass, computed here: before the first step
    // rapier has not placed the body's world centre of mass yet, so `add_force_at_point`
    // would take torques about the origin.
    let force: Vector3<f64> = forces.iter().sum();
    let torque: Vector3<f64> = contacts.iter().zip(forces).map(|(p, f)| (p - joint.part_com).cross(f)).sum();
    let pose = push(&mut world, moving, &force, &torque, steps);
    compare(points, target, |i| part[i], &pose, tolerance)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};

    #[test]
    fn a_hinged_part_turns_as_the_closed_form_says() {
        // A part hinged on the z axis through the origin, its centre of mass 0.2 m out; one
        // force of 1 N along y at x = 0.3: effort 0.3 N m about the axis.
        let (mass, com) = (1.0, Point3::new(0.2, 0.0, 0.0));
        let inertia = Matrix3::from_diagonal_element(0.01);
        let body = JointBody {
            revolute: true,
            axis: Vector3::z(),
            origin: Point3::origin(),
            part_mass: mass,
            part_com: com,
            part_inertia: inertia,
        };
        let axis_inertia = 0.01 + mass * 0.2 * 0.2;
        let dt = 0.1;
        let angle = 0.3 * dt * dt / (2.0 * axis_inertia);
        let points: Vec<Point3<f64>> =
            (0..50).map(|i| Point3::new(0.1 + 0.01 * i as f64, 0.02 * (i % 3) as f64, 0.01 * (i % 5) as f64)).collect();
        let part: Vec<bool> = (0..50).map(|i| i % 4 != 0).collect();
        let turn = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::z()), angle);
        let target: Vec<Point3<f64>> = points.iter().zip(&part).map(|(p, &on)| if on { turn * p } else { *p }).collect();
        let moved_most = target.iter().zip(&points).map(|(t, p)| (t - p).norm()).fold(0.0, f64::max);
        let check = check_joint(&points, &part, &target, &body, &[Point3::new(0.3, 0.0, 0.0)], &[Vector3::y()], dt, 200, 1e-3);
        assert!(moved_most > 5e-3, "the test motion is too small to tell ({moved_most})");
        assert!(check.max_error < 0.01 * moved_most, "max error {} for a motion of {moved_most}", check.max_error);
    }

    #[test]
    fn a_sliding_part_moves_as_the_closed_form_says() {
        let body = JointBody {
            revolute: false,
            axis: Vector3::new(1.0, 1.0, 0.0),
            origin: Point3::new(0.0, 0.1, 0.0),
            part_mass: 0.5,
            part_com: Point3::new(0.1, 0.0, 0.0),
            part_inertia: Matrix3::from_diagonal_element(0.01),
        };
        let (dt, f) = (0.1, Vector3::new(0.0, 2.0, 0.5));
        // Only the force's component along the axis drives the slide.
        let along = body.axis.normalize();
        let shift = along * (f.dot(&along) * dt * dt / (2.0 * body.part_mass));
        let points: Vec<Point3<f64>> = (0..20).map(|i| Point3::new(0.01 * i as f64, 0.05, 0.0)).collect();
        let part = vec![true; 20];
        let target: Vec<Point3<f64>> = points.iter().map(|p| p + shift).collect();
        let check = check_joint(&points, &part, &target, &body, &[Point3::new(0.15, 0.0, 0.0)], &[f], dt, 200, 1e-3);
        assert!(check.max_error < 0.01 * shift.norm(), "max error {} for a slide of {}", check.max_error, shift.norm());
    }
}
