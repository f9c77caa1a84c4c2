//! Contact forces inside friction cones, the wrench they exert, and the motion that wrench
//! produces over a short horizon (ManiFM eq. 4).

use nalgebra::{Matrix3, Point3, Rotation3, Vector3, Vector6};
use rand::Rng;

/// A force with normal component `f_n` ~ U[lo, hi] along `normal` (into the object) and a
/// tangential part uniform over the friction disk |f_t| <= mu f_n.
pub(crate) fn sample_in_cone(normal: &Vector3<f64>, mu: f64, range: [f64; 2], rng: &mut impl Rng) -> Vector3<f64> {
    let n = normal.normalize();
    let f_n = rng.random_range(range[0]..=range[1]);
    let (t1, t2) = tangent_basis(&n);
    let r = mu * f_n * rng.random::<f64>().sqrt();
    let phi = rng.random::<f64>() * std::f64::consts::TAU;
    n * f_n + t1 * (r * phi.cos()) + t2 * (r * phi.sin())
}

/// Two unit vectors completing `n` to an orthonormal basis.
pub(crate) fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let t1 = n.cross(&helper).normalize();
    (t1, n.cross(&t1))
}

/// Is `f` inside the friction cone of `normal` (with a relative slack for rounding)?
pub fn in_cone(f: &Vector3<f64>, normal: &Vector3<f64>, mu: f64) -> bool {
    let n = normal.normalize();
    let f_n = f.dot(&n);
    let f_t = (f - n * f_n).norm();
    f_n >= 0.0 && f_t <= mu * f_n * (1.0 + 1e-9) + 1e-12
}

/// Grasp map of one contact: the wrench [f; (p - c) x f] about the centre of mass `c`.
pub(crate) fn contact_wrench(p: &Point3<f64>, f: &Vector3<f64>, com: &Point3<f64>) -> Vector6<f64> {
    let tau = (p - com).cross(f);
    Vector6::new(f.x, f.y, f.z, tau.x, tau.y, tau.z)
}

/// Rigid displacement of the object at rest under a constant wrench for `dt` seconds:
/// dx = F dt^2 / (2 m), dtheta = I^-1 tau dt^2 / 2 (the inverse of eq. 4).
pub struct Motion {
    /// Translation of the centre of mass.
    pub translation: Vector3<f64>,
    /// Rotation vector (axis times angle) about the centre of mass.
    pub rotation: Vector3<f64>,
}

/// The rigid motion a wrench gives a body of `mass` and `inertia` at rest over `dt`.
pub fn motion_from_wrench(w: &Vector6<f64>, mass: f64, inertia: &Matrix3<f64>, dt: f64) -> Motion {
    let f = Vector3::new(w[0], w[1], w[2]);
    let tau = Vector3::new(w[3], w[4], w[5]);
    let inv = inertia.try_inverse().unwrap_or_else(Matrix3::zeros);
    Motion { translation: f * (dt * dt / (2.0 * mass)), rotation: inv * tau * (dt * dt / 2.0) }
}

impl Motion {
    /// Where the point `p` (object frame, origin at the centre of mass) goes.
    pub fn apply(&self, p: &Point3<f64>) -> Point3<f64> {
        Rotation3::new(self.rotation) * p + self.translation
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_forces_are_inside_their_cones() {
        let mut rng = crate::seed::rng(3);
        for i in 0..1000 {
            let n = Vector3::new((i as f64).sin(), (i as f64 * 0.7).cos(), 0.3).normalize();
            let mu = 0.1 + 0.9 * (i as f64 / 1000.0);
            let f = sample_in_cone(&n, mu, [0.1, 1.0], &mut rng);
            assert!(in_cone(&f, &n, mu));
            let f_n = f.dot(&n);
            assert!((0.1..=1.0 + 1e-12).contains(&f_n));
        }
    }

    #[test]
    fn motion_inverts_the_equation_of_motion() {
        let inertia = Matrix3::from_diagonal(&Vector3::new(2.0, 3.0, 4.0));
        let w = Vector6::new(1.0, -2.0, 0.5, 0.3, 0.0, -0.6);
        let m = motion_from_wrench(&w, 1.5, &inertia, 0.1);
        // w = 2/dt^2 [m dx; I dtheta]
        let f = m.translation * (1.5 * 2.0 / 0.01);
        let tau = inertia * m.rotation * (2.0 / 0.01);
        assert!((f - Vector3::new(1.0, -2.0, 0.5)).norm() < 1e-12);
        assert!((tau - Vector3::new(0.3, 0.0, -0.6)).norm() < 1e-12);
    }
}
