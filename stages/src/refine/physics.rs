//! The physics check (paper section III-B, "rigid success"): push the object with the contact
//! forces in rapier — its true mass and inertia, no gravity — for the motion's horizon, then
//! compare where its points went with the target cloud.

use nalgebra::{Matrix3, Point3, Vector3};
use rapier3d::prelude::*;

#[derive(Clone, Debug)]
pub struct PhysicsCheck {
    pub mean_error: f64,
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
    let v = |x: Vector3<f64>| Vector::new(x.x as f32, x.y as f32, x.z as f32);
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    world.integration_parameters.dt = (dt / steps as f64) as f32;
    let i = Matrix::from_cols_array(&[
        inertia[(0, 0)] as f32, inertia[(1, 0)] as f32, inertia[(2, 0)] as f32,
        inertia[(0, 1)] as f32, inertia[(1, 1)] as f32, inertia[(2, 1)] as f32,
        inertia[(0, 2)] as f32, inertia[(1, 2)] as f32, inertia[(2, 2)] as f32,
    ]);
    let props = MassProperties::with_inertia_matrix(Vector::ZERO, mass as f32, i);
    let body = RigidBodyBuilder::dynamic().additional_mass_properties(props).can_sleep(false).build();
    let handle = world.insert_body(body);
    {
        let b = &mut world.bodies[handle];
        b.add_force(v(force), true);
        b.add_torque(v(torque), true);
    }
    for _ in 0..steps {
        world.step();
    }
    let pose = *world.bodies[handle].position();
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    for (p, t) in points.iter().zip(target) {
        let moved = pose.transform_point(Vector::new(p.x as f32, p.y as f32, p.z as f32));
        let d = ((moved.x as f64 - t.x).powi(2) + (moved.y as f64 - t.y).powi(2) + (moved.z as f64 - t.z).powi(2)).sqrt();
        sum += d;
        max = max.max(d);
    }
    let mean_error = sum / points.len().max(1) as f64;
    PhysicsCheck { mean_error, max_error: max, success: mean_error <= tolerance }
}
