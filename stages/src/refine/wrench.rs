//! The force step of refinement (paper eq. 6): f* = argmin ||S sum_i G_i f_i - t||^2 with every
//! f_i in its exact friction cone, an SOCP solved by Clarabel. For a target wrench S = I and
//! t = w; force-closure mode asks for w = 0 with the normal parts summing to 1 (else f = 0
//! would do); articulated mode reaches a generalized force about the object's joint, S the
//! joint's projection row, the fixed base taking the rest of the wrench.

use crate::rigid::forces::{contact_wrench, tangent_basis};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector, Point3, Vector3, Vector6};

/// The forces of the exact-cone force step and what the solver saw.
pub struct ForceStep {
    /// One force per contact (object frame).
    pub forces: Vec<Vector3<f64>>,
    /// ||S sum G_i f_i - t||: the net wrench's distance from the aim.
    pub residual: f64,
    /// What the solver saw and returned, for checking optimality: `min 1/2 x'Px + q'x s.t.
    /// Ax + s = b, s in K` with the primal `x`, slacks `s` and duals `z`.
    pub problem: Problem,
}

/// A solved Clarabel problem, kept so tests can check its optimality conditions.
pub struct Problem {
    /// Quadratic cost.
    pub p: DMatrix<f64>,
    /// Linear cost.
    pub q: DVector<f64>,
    /// Constraint matrix.
    pub a: DMatrix<f64>,
    /// Constraint right-hand side.
    pub b: DVector<f64>,
    /// Rows of A per cone, in order: (zero rows, then one SOC of 3 rows per contact).
    pub zero_rows: usize,
    /// Primal solution.
    pub x: DVector<f64>,
    /// Slacks.
    pub s: DVector<f64>,
    /// Duals.
    pub z: DVector<f64>,
}

/// The grasp map G (6 x 3k): column block i maps f_i at `points[i]` to its wrench about `com`.
pub fn grasp_map(points: &[Point3<f64>], com: &Point3<f64>) -> DMatrix<f64> {
    let mut g = DMatrix::zeros(6, 3 * points.len());
    for (i, p) in points.iter().enumerate() {
        for (c, e) in [Vector3::x(), Vector3::y(), Vector3::z()].iter().enumerate() {
            g.set_column(3 * i + c, &contact_wrench(p, e, com));
        }
    }
    g
}

/// What the forces (and the refinement) aim at.
#[derive(Clone, Copy, Debug)]
pub enum Aim {
    /// This net wrench on the object, about the centre of mass: [force; torque].
    Wrench(Vector6<f64>),
    /// Zero net wrench with the normal parts summing to 1.
    ForceClosure,
    /// Articulated objects: the generalized force `projection . w` of the net wrench about the
    /// joint equals `effort`; the fixed base takes the rest.
    Joint {
        /// `P^J`: the generalized force is `projection . wrench`.
        projection: Vector6<f64>,
        /// The generalized force to reach.
        effort: f64,
    },
}

impl Aim {
    /// The residual is `S w - t` for the net wrench `w`: rows `S` and values `t`.
    pub(crate) fn residual_rows(&self) -> (DMatrix<f64>, DVector<f64>) {
        match self {
            Aim::Wrench(w) => (DMatrix::identity(6, 6), DVector::from_column_slice(w.as_slice())),
            Aim::ForceClosure => (DMatrix::identity(6, 6), DVector::zeros(6)),
            Aim::Joint { projection, effort } => (DMatrix::from_row_slice(1, 6, projection.as_slice()), DVector::from_element(1, *effort)),
        }
    }

    pub(crate) fn is_force_closure(&self) -> bool {
        matches!(self, Aim::ForceClosure)
    }
}

/// Solve the force step.
pub fn solve(points: &[Point3<f64>], normals: &[Vector3<f64>], mu: f64, com: &Point3<f64>, aim: &Aim) -> Option<ForceStep> {
    let k = points.len();
    if k == 0 {
        return None;
    }
    let n = 3 * k;
    let (rows, t) = aim.residual_rows();
    let g = &rows * grasp_map(points, com);
    // 1/2 x'Px + q'x = ||S G x - t||^2 - ||t||^2.
    let p = g.transpose() * &g * 2.0;
    let q = -(g.transpose() * &t) * 2.0;
    let mut a_rows: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    let mut zero_rows = 0;
    if aim.is_force_closure() {
        let mut row = vec![0.0; n];
        for i in 0..k {
            row[3 * i..3 * i + 3].copy_from_slice(normals[i].normalize().as_slice());
        }
        a_rows.push(row);
        b.push(1.0);
        zero_rows = 1;
    }
    for i in 0..k {
        let nn = normals[i].normalize();
        let (t1, t2) = tangent_basis(&nn);
        for (dir, scale) in [(nn, mu), (t1, 1.0), (t2, 1.0)] {
            let mut row = vec![0.0; n];
            for c in 0..3 {
                row[3 * i + c] = -scale * dir[c];
            }
            a_rows.push(row);
            b.push(0.0);
        }
    }
    let mut cones = Vec::new();
    if zero_rows > 0 {
        cones.push(SupportedConeT::ZeroConeT(zero_rows));
    }
    cones.extend((0..k).map(|_| SupportedConeT::SecondOrderConeT(3)));
    let dense_rows: Vec<Vec<f64>> = (0..n).map(|r| (0..n).map(|c| if c >= r { p[(r, c)] } else { 0.0 }).collect()).collect();
    let p_csc = CscMatrix::from(&dense_rows);
    let a_csc = CscMatrix::from(&a_rows);
    let settings =
        DefaultSettings { verbose: false, tol_gap_abs: 1e-10, tol_gap_rel: 1e-10, tol_feas: 1e-10, ..DefaultSettings::default() };
    let mut solver = DefaultSolver::new(&p_csc, q.as_slice(), &a_csc, &b, &cones, settings).ok()?;
    solver.solve();
    if !matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return None;
    }
    let x = DVector::from_column_slice(&solver.solution.x);
    let forces: Vec<Vector3<f64>> = (0..k).map(|i| Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2])).collect();
    let residual = (&g * &x - t).norm();
    let m = a_rows.len();
    let problem = Problem {
        p,
        q,
        a: DMatrix::from_fn(m, n, |r, c| a_rows[r][c]),
        b: DVector::from_vec(b),
        zero_rows,
        x,
        s: DVector::from_column_slice(&solver.solution.s),
        z: DVector::from_column_slice(&solver.solution.z),
    };
    Some(ForceStep { forces, residual, problem })
}
