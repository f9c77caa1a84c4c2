//! Refinement pieces: the friction-cone force step checked against its optimality conditions,
//! force-closure recognition, and the rapier physics check against the closed-form motion.

use contactforge_stages::refine::{physics, wrench};
use contactforge_stages::rigid::forces::{motion_from_wrench, Motion};
use contactforge_stages::seed;
use nalgebra::{DVector, Matrix3, Point3, Vector3, Vector6};
use rand::Rng;

/// Contacts on the faces of the box [-a, a]^3 with inward normals.
fn box_contacts(pts: &[[f64; 3]], a: f64) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let p: Vec<Point3<f64>> = pts.iter().map(|q| Point3::from(*q) * a).collect();
    let n = pts
        .iter()
        .map(|q| {
            let k = (0..3).max_by(|&x, &y| q[x].abs().total_cmp(&q[y].abs())).unwrap();
            let mut v = Vector3::zeros();
            v[k] = -q[k].signum();
            v
        })
        .collect();
    (p, n)
}

/// KKT conditions of `min 1/2 x'Px + q'x s.t. Ax + s = b, s in K`, K = {0}^z x SOC(3)^k.
fn kkt_violation(pr: &wrench::Problem) -> (f64, f64, f64, f64) {
    let stationarity = (&pr.p * &pr.x + &pr.q + pr.a.transpose() * &pr.z).amax();
    let slack = &pr.b - &pr.a * &pr.x;
    let primal = (&slack - &pr.s).amax();
    let mut cone = 0.0f64;
    for c in 0..(pr.s.len() - pr.zero_rows) / 3 {
        let r = pr.zero_rows + 3 * c;
        for v in [&slack, &pr.z] {
            cone = cone.max((v[r + 1].hypot(v[r + 2]) - v[r]).max(0.0));
        }
    }
    for r in 0..pr.zero_rows {
        cone = cone.max(slack[r].abs());
    }
    let complementarity = slack.dot(&pr.z).abs();
    (stationarity, primal, cone, complementarity)
}

#[test]
fn force_step_satisfies_its_optimality_conditions() {
    let mut rng = seed::rng(7);
    for trial in 0..40 {
        let k = 2 + trial % 3;
        let raw: Vec<[f64; 3]> = (0..k)
            .map(|_| {
                let mut q = [rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8)];
                let axis = rng.random_range(0..3);
                q[axis] = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                q
            })
            .collect();
        let (p, n) = box_contacts(&raw, 0.05);
        let w = Vector6::from_fn(|i, _| rng.random_range(-1.0..1.0) * if i < 3 { 1.0 } else { 0.05 });
        let mu = rng.random_range(0.2..1.0);
        let step = wrench::solve(&p, &n, mu, &Point3::origin(), &wrench::Aim::Wrench(w)).expect("solved");
        let (st, pf, cone, comp) = kkt_violation(&step.problem);
        let scale = 1.0 + step.problem.q.amax();
        assert!(st < 1e-6 * scale, "stationarity {st}");
        assert!(pf < 1e-9 && cone < 1e-7 && comp < 1e-7, "primal {pf}, cone {cone}, complementarity {comp}");
        // No feasible perturbation does better (a brute-force look around the optimum).
        let g = wrench::grasp_map(&p, &Point3::origin());
        let x = DVector::from_iterator(3 * k, step.forces.iter().flat_map(|f| [f.x, f.y, f.z]));
        let best = (&g * &x - w).norm();
        for _ in 0..200 {
            let dx = DVector::from_fn(3 * k, |_, _| rng.random_range(-1e-3..1e-3));
            let y = &x + dx;
            let inside = (0..k).all(|i| {
                let f = Vector3::new(y[3 * i], y[3 * i + 1], y[3 * i + 2]);
                let fn_ = f.dot(&n[i]);
                (f - n[i] * fn_).norm() <= mu * fn_
            });
            if inside {
                assert!((&g * &y - w).norm() >= best - 1e-9, "a feasible point beats the solver");
            }
        }
        let again = wrench::solve(&p, &n, mu, &Point3::origin(), &wrench::Aim::Wrench(w)).unwrap();
        assert_eq!(again.forces, step.forces, "deterministic");
    }
}

#[test]
fn force_closure_mode_tells_closure_from_non_closure() {
    // Antipodal pinch across x plus a support from below: closure (zero residual).
    let (p, n) = box_contacts(&[[1.0, 0.1, 0.0], [-1.0, 0.1, 0.0], [0.0, -1.0, 0.2]], 0.05);
    let fc = wrench::solve(&p, &n, 0.5, &Point3::origin(), &wrench::Aim::ForceClosure).unwrap();
    assert!(fc.residual < 1e-7, "closure grasp left residual {}", fc.residual);
    // Three contacts on one face push the box away: no balanced normalized forces.
    let (p, n) = box_contacts(&[[1.0, 0.5, 0.5], [1.0, -0.5, 0.5], [1.0, 0.0, -0.5]], 0.05);
    let open = wrench::solve(&p, &n, 0.5, &Point3::origin(), &wrench::Aim::ForceClosure).unwrap();
    assert!(open.residual > 0.1, "non-closure grasp balanced: residual {}", open.residual);
}

#[test]
fn physics_check_reproduces_the_label_motion() {
    let a = 0.05;
    let mass = 0.8;
    let inertia = Matrix3::from_diagonal(&Vector3::repeat(mass * (2.0 * a) * (2.0 * a) / 6.0));
    let (contacts, normals) = box_contacts(&[[1.0, 0.3, 0.0], [0.0, -1.0, 0.4]], a);
    let forces = vec![normals[0] * 0.6 + Vector3::new(0.0, 0.1, 0.0), normals[1] * 0.4];
    let mut w = Vector6::zeros();
    for (p, f) in contacts.iter().zip(&forces) {
        let t = p.coords.cross(f);
        w += Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z);
    }
    let dt = 0.1;
    let motion: Motion = motion_from_wrench(&w, mass, &inertia, dt);
    let mut rng = seed::rng(3);
    let points: Vec<Point3<f64>> =
        (0..500).map(|_| Point3::new(rng.random_range(-a..a), rng.random_range(-a..a), rng.random_range(-a..a))).collect();
    let target: Vec<Point3<f64>> = points.iter().map(|p| motion.apply(p)).collect();
    let ok = physics::check(&points, &target, mass, &inertia, &contacts, &forces, dt, 200, 1e-3);
    assert!(ok.success && ok.mean_error < 2e-4, "mean error {} m", ok.mean_error);
    // Twice the forces overshoot the target by far more than a millimetre.
    let doubled: Vec<Vector3<f64>> = forces.iter().map(|f| f * 2.0).collect();
    let bad = physics::check(&points, &target, mass, &inertia, &contacts, &doubled, dt, 200, 1e-3);
    assert!(!bad.success, "doubled forces passed: mean error {}", bad.mean_error);
}
