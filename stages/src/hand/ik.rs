//! Fingertip inverse kinematics: damped least squares on the variables of one group of
//! fingertips, projected onto the joint limits, with restarts from random configurations.

use super::HandModel;
use nalgebra::{DMatrix, DVector, Point3};
use rand::Rng;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkParams {
    /// Stop when every tip is this close to its target (m).
    pub tolerance: f64,
    /// A solve counts as reaching its targets within this distance (m).
    pub accept: f64,
    pub max_iterations: usize,
    /// Extra attempts from random configurations after the first one fails.
    pub restarts: usize,
    /// Damping of the least-squares step (m).
    pub damping: f64,
    /// Largest change of one variable per iteration (rad or m).
    pub max_step: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        Self { tolerance: 1e-4, accept: 5e-3, max_iterations: 60, restarts: 3, damping: 5e-3, max_step: 0.35 }
    }
}

#[derive(Clone, Debug)]
pub struct IkSolution {
    pub q: Vec<f64>,
    /// Largest distance of a tip to its target (m).
    pub error: f64,
    pub iterations: usize,
    pub reached: bool,
}

/// Move the variables `vars` of `q` so that each `(tip, target)` (palm frame) is reached.
pub fn solve(hand: &HandModel, vars: &[usize], targets: &[(usize, Point3<f64>)], q0: &[f64], params: &IkParams, rng: &mut impl Rng) -> IkSolution {
    let mut best = descend(hand, vars, targets, q0.to_vec(), params);
    let mut iterations = best.iterations;
    for _ in 0..params.restarts {
        if best.reached {
            break;
        }
        let mut q = q0.to_vec();
        for &v in vars {
            let var = &hand.kin.variables[v];
            q[v] = rng.random_range(var.lower..=var.upper);
        }
        let attempt = descend(hand, vars, targets, q, params);
        iterations += attempt.iterations;
        if attempt.error < best.error {
            best = attempt;
        }
    }
    best.iterations = iterations;
    best
}

fn descend(hand: &HandModel, vars: &[usize], targets: &[(usize, Point3<f64>)], mut q: Vec<f64>, params: &IkParams) -> IkSolution {
    let m = 3 * targets.len();
    let mut error = f64::INFINITY;
    let mut iterations = 0;
    let damping2 = params.damping * params.damping;
    for it in 0..=params.max_iterations {
        let poses = hand.poses(&q);
        let mut e = DVector::zeros(m);
        error = 0.0;
        for (k, (tip, target)) in targets.iter().enumerate() {
            let d = target - hand.tip_position(&poses, *tip);
            error = f64::max(error, d.norm());
            e.fixed_rows_mut::<3>(3 * k).copy_from(&d);
        }
        iterations = it;
        if error < params.tolerance || it == params.max_iterations {
            break;
        }
        let mut full = DMatrix::zeros(m, hand.kin.dof());
        for (k, (tip, _)) in targets.iter().enumerate() {
            let t = &hand.tips[*tip];
            hand.kin.add_point_jacobian(&poses, t.link, &(poses[t.link] * t.offset), &mut full, 3 * k);
        }
        let jac = DMatrix::from_fn(m, vars.len(), |r, c| full[(r, vars[c])]);
        let jjt = &jac * jac.transpose() + DMatrix::identity(m, m) * damping2;
        let Some(chol) = jjt.cholesky() else { break };
        let dq = jac.transpose() * chol.solve(&e);
        let biggest = dq.amax();
        let shrink = if biggest > params.max_step { params.max_step / biggest } else { 1.0 };
        for (c, &v) in vars.iter().enumerate() {
            let var = &hand.kin.variables[v];
            q[v] = (q[v] + shrink * dq[c]).clamp(var.lower, var.upper);
        }
    }
    IkSolution { q, error, iterations, reached: error <= params.accept }
}
