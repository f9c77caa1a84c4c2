//! Force closure with exact friction cones (an SOCP, solved by Clarabel): does a set of contact
//! forces exist, strictly inside their cones, with normal parts summing to 1 and zero net
//! wrench? Together with a grasp map of rank 6 that is equivalent to force closure, and the
//! forces found are its certificate.

use super::forces::{contact_wrench, tangent_basis};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, Point3, Vector3};

/// A force-closure certificate: forces inside the cones with zero net wrench.
pub struct Closure {
    /// Forces (normal parts summing to 1) with zero net wrench, strictly inside the cones.
    pub forces: Vec<Vector3<f64>>,
    /// How far inside the cones they are: min over contacts of mu f_n - |f_t|.
    pub margin: f64,
}

/// Force closure of point contacts with friction `mu` at `points` (inward `normals`), wrenches
/// about `com`; `None` when the grasp is not force closure.
pub fn force_closure(points: &[Point3<f64>], normals: &[Vector3<f64>], mu: f64, com: &Point3<f64>) -> Option<Closure> {
    let k = points.len();
    if k < 2 {
        return None;
    }
    // Rank of the grasp map: every wrench direction must be reachable.
    let mut g = DMatrix::zeros(6, 3 * k);
    for i in 0..k {
        for (c, e) in [Vector3::x(), Vector3::y(), Vector3::z()].iter().enumerate() {
            g.set_column(3 * i + c, &contact_wrench(&points[i], e, com));
        }
    }
    if g.clone().svd(false, false).singular_values.iter().filter(|&&s| s > 1e-9 * g.norm()).count() < 6 {
        return None;
    }
    // Variables x = [f_1, ..., f_k, t]; minimize -t.
    let n = 3 * k + 1;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    // Zero cone: G f = 0 (6 rows), sum of normal parts = 1.
    for r in 0..6 {
        let mut row = vec![0.0; n];
        row[..3 * k].copy_from_slice(g.row(r).transpose().as_slice());
        rows.push(row);
        b.push(0.0);
    }
    let mut row = vec![0.0; n];
    for i in 0..k {
        let nn = normals[i].normalize();
        row[3 * i..3 * i + 3].copy_from_slice(nn.as_slice());
    }
    rows.push(row);
    b.push(1.0);
    // Nonnegative cone: t <= 1 keeps the problem bounded.
    let mut row = vec![0.0; n];
    row[n - 1] = 1.0;
    rows.push(row);
    b.push(1.0);
    // Second-order cones: (mu n.f - t, t1.f, t2.f) in SOC(3), written s = b - A x.
    for i in 0..k {
        let nn = normals[i].normalize();
        let (t1, t2) = tangent_basis(&nn);
        let mut r0 = vec![0.0; n];
        for c in 0..3 {
            r0[3 * i + c] = -mu * nn[c];
        }
        r0[n - 1] = 1.0;
        rows.push(r0);
        b.push(0.0);
        for t in [t1, t2] {
            let mut r = vec![0.0; n];
            for c in 0..3 {
                r[3 * i + c] = -t[c];
            }
            rows.push(r);
            b.push(0.0);
        }
    }
    let mut cones = vec![SupportedConeT::ZeroConeT(7), SupportedConeT::NonnegativeConeT(1)];
    cones.extend((0..k).map(|_| SupportedConeT::SecondOrderConeT(3)));
    let a = CscMatrix::from(&rows);
    let p = CscMatrix::zeros((n, n));
    let mut q = vec![0.0; n];
    q[n - 1] = -1.0;
    let settings = DefaultSettings { verbose: false, ..DefaultSettings::default() };
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
    solver.solve();
    if solver.solution.status != SolverStatus::Solved {
        return None;
    }
    let x = &solver.solution.x;
    let forces: Vec<Vector3<f64>> = (0..k).map(|i| Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2])).collect();
    let margin = (0..k)
        .map(|i| {
            let nn = normals[i].normalize();
            let f_n = forces[i].dot(&nn);
            mu * f_n - (forces[i] - nn * f_n).norm()
        })
        .fold(f64::INFINITY, f64::min);
    // A margin near the solver's tolerance is not a certificate.
    (margin > 1e-6).then_some(Closure { forces, margin })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on_box(points: &[[f64; 3]]) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
        // Contacts on the faces of the unit cube [-1, 1]^3, inward normals.
        let p: Vec<Point3<f64>> = points.iter().map(|&q| Point3::from(q)).collect();
        let n = points
            .iter()
            .map(|q| {
                let k = (0..3).max_by(|&a, &b| q[a].abs().total_cmp(&q[b].abs())).unwrap();
                let mut v = Vector3::zeros();
                v[k] = -q[k].signum();
                v
            })
            .collect();
        (p, n)
    }

    #[test]
    fn antipodal_pinch_with_a_third_finger_is_force_closure() {
        let (p, n) = on_box(&[[1.0, 0.1, 0.0], [-1.0, 0.1, 0.0], [0.0, -1.0, 0.2]]);
        let c = force_closure(&p, &n, 0.5, &Point3::origin()).expect("force closure");
        let mut w = nalgebra::Vector6::zeros();
        for (pi, fi) in p.iter().zip(&c.forces) {
            w += contact_wrench(pi, fi, &Point3::origin());
        }
        assert!(w.norm() < 1e-7, "net wrench {}", w.norm());
        let normal_sum: f64 = c.forces.iter().zip(&n).map(|(f, nn)| f.dot(nn)).sum();
        assert!((normal_sum - 1.0).abs() < 1e-7);
        assert!(c.margin > 0.0);
    }

    #[test]
    fn contacts_on_one_face_are_not_force_closure() {
        let (p, n) = on_box(&[[1.0, 0.5, 0.5], [1.0, -0.5, 0.5], [1.0, 0.0, -0.5]]);
        assert!(force_closure(&p, &n, 0.5, &Point3::origin()).is_none());
        // Two point contacts cannot resist a torque about the line through them.
        let (p, n) = on_box(&[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]);
        assert!(force_closure(&p, &n, 0.8, &Point3::origin()).is_none());
    }
}
