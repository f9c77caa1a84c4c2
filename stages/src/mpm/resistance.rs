//! Rolling resistance of the table, applied to particle velocities after the gather.
//!
//! A round elastic body on a rigid, frictional ground rolls on for seconds with no loss but
//! the air. A real table and a real soft body lose energy in the contact patch (hysteresis): a
//! torque of C_rr N r against the rolling. Here it decelerates the body's rotation about its
//! contact point, so a body that rolls without slipping keeps doing so while it slows (Coulomb
//! friction on the grid still handles sliding). The rotation is that of the body's best-fit
//! rigid motion, which a deformable body has as well as its deformation.

use super::sim::{Particle, Settings};
use super::Real;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// Particles per parallel work item; fixed so the sums add in one order on any thread count.
const CHUNK: usize = 256;

/// Sums over particles (unit mass each) that give the body's best-fit rigid motion.
#[derive(Clone, Copy)]
struct Moments {
    count: f64,
    x: Vector3<f64>,
    v: Vector3<f64>,
    x_cross_v: Vector3<f64>,
    x_xt: Matrix3<f64>,
    lowest: f64,
}

impl Moments {
    fn zero() -> Moments {
        Moments {
            count: 0.0,
            x: Vector3::zeros(),
            v: Vector3::zeros(),
            x_cross_v: Vector3::zeros(),
            x_xt: Matrix3::zeros(),
            lowest: f64::MAX,
        }
    }

    fn add(self, o: Moments) -> Moments {
        Moments {
            count: self.count + o.count,
            x: self.x + o.x,
            v: self.v + o.v,
            x_cross_v: self.x_cross_v + o.x_cross_v,
            x_xt: self.x_xt + o.x_xt,
            lowest: self.lowest.min(o.lowest),
        }
    }
}

/// The body's rigid rotation: centre of mass and angular velocity.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RigidMotion {
    pub com: Vector3<f64>,
    pub omega: Vector3<f64>,
    /// Inertia tensor about the centre of mass, per unit particle mass.
    pub inertia: Matrix3<f64>,
    /// Particles in the body.
    pub count: f64,
    /// Lowest particle height.
    pub lowest: f64,
}

/// The least-squares rigid motion of the particles (all of equal mass): the velocity field
/// v + omega x (x - com) with the particles' linear and angular momentum.
pub(crate) fn rigid_motion(particles: &[Particle]) -> Option<RigidMotion> {
    let partial: Vec<Moments> = particles
        .par_chunks(CHUNK)
        .map(|chunk| {
            chunk.iter().fold(Moments::zero(), |mut m, p| {
                let x = p.x.cast::<f64>();
                let v = p.v.cast::<f64>();
                m.count += 1.0;
                m.x += x;
                m.v += v;
                m.x_cross_v += x.cross(&v);
                m.x_xt += x * x.transpose();
                m.lowest = m.lowest.min(x[1]);
                m
            })
        })
        .collect();
    let m = partial.into_iter().fold(Moments::zero(), Moments::add);
    if m.count == 0.0 {
        return None;
    }
    let com = m.x / m.count;
    let velocity = m.v / m.count;
    let angular = m.x_cross_v - com.cross(&velocity) * m.count;
    let spread = m.x_xt - com * com.transpose() * m.count;
    let inertia = Matrix3::identity() * spread.trace() - spread;
    // A body on a line (a single row of particles) has no inertia about its own axis.
    let omega = inertia.try_inverse().map(|inv| inv * angular).unwrap_or_else(Vector3::zeros);
    Some(RigidMotion { com, omega, inertia, count: m.count, lowest: m.lowest })
}

/// Applies the settings' rolling resistance over one step of `dt`: the body's spin slows by at
/// most the spin it has, as a rotation about the contact point below its centre of mass. The
/// body touches the ground when its lowest particle is within `touch` of it; `mass` is one
/// particle's mass.
pub(crate) fn resist(particles: &mut [Particle], settings: &Settings, touch: f64, dt: f64, mass: Real) {
    let rolling = settings.rolling_resistance;
    if rolling <= 0.0 {
        return;
    }
    let Some(fit) = rigid_motion(particles) else { return };
    // Rolling: slow the rotation about the contact point below the centre of mass.
    let mut spin_change = Vector3::zeros();
    let mut pivot = fit.com;
    if let Some(ground) = settings.ground.filter(|&g| fit.lowest <= g + touch) {
        let lever = (fit.com[1] - ground).max(0.0);
        pivot = Vector3::new(fit.com[0], ground, fit.com[2]);
        let d = fit.com - pivot;
        let about_contact = fit.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * fit.count;
        let speed = fit.omega.norm();
        if speed > 0.0 {
            let axis = fit.omega / speed;
            let inertia = (axis.transpose() * about_contact * axis)[0];
            let gravity = settings.gravity.iter().map(|g| g * g).sum::<f64>().sqrt();
            let deceleration = rolling * fit.count * gravity * lever / inertia.max(f64::MIN_POSITIVE);
            spin_change = -axis * speed.min(deceleration * dt);
        }
    }
    if spin_change == Vector3::zeros() {
        return;
    }
    let (spin_change, pivot) = (spin_change.cast::<Real>(), pivot.cast::<Real>());
    // A rigid rotation: its velocity gradient joins the affine field C (and the transfer m C).
    let w = skew(&spin_change);
    particles.par_chunks_mut(CHUNK).for_each(|chunk| {
        for p in chunk {
            p.v += spin_change.cross(&(p.x - pivot));
            p.c += w;
            p.affine += w * mass;
        }
    });
}

fn skew(w: &Vector3<Real>) -> Matrix3<Real> {
    Matrix3::new(0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0)
}
