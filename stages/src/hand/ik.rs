//! Fingertip inverse kinematics: damped least squares on the variables of one group of
//! fingertips, projected onto the joint limits, with restarts from random configurations.

use super::HandModel;
use nalgebra::{DMatrix, DVector, Matrix3, Point3, Vector3};
use rand::Rng;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The damped least-squares fingertip IK's settings.
pub struct IkParams {
    /// Stop when every tip is this close to its target (m).
    pub tolerance: f64,
    /// A solve counts as reaching its targets within this distance (m).
    pub accept: f64,
    /// Most iterations of one solve.
    pub max_iterations: usize,
    /// Extra attempts from random configurations after the first one fails.
    pub restarts: usize,
    /// Damping of the least-squares step (m).
    pub damping: f64,
    /// Largest change of one variable per iteration (rad or m).
    pub max_step: f64,
    /// Weight of the error along a target's surface normal relative to the tangential error:
    /// when a finger cannot reach its point exactly, it should miss sideways, not sink in.
    pub normal_weight: f64,
}

impl IkParams {
    /// Checks every key; the error names it.
    pub fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::require;
        let within = |key: &str, v: f64, lo: f64, hi: f64| require(v > lo && v <= hi, key, || format!("must be in ({lo}, {hi}], got {v}"));
        within("tolerance", self.tolerance, 0.0, 0.1)?;
        within("accept", self.accept, 0.0, 0.1)?;
        within("damping", self.damping, 0.0, 10.0)?;
        within("max_step", self.max_step, 0.0, 10.0)?;
        require(self.normal_weight >= 0.0 && self.normal_weight <= 1e3, "normal_weight", || {
            format!("must be in [0, 1000], got {}", self.normal_weight)
        })?;
        require((1..=10_000).contains(&self.max_iterations), "max_iterations", || {
            format!("must be in 1..=10000, got {}", self.max_iterations)
        })?;
        require(self.restarts <= 1000, "restarts", || format!("must be at most 1000, got {}", self.restarts))
    }
}

impl Default for IkParams {
    fn default() -> Self {
        Self { tolerance: 1e-4, accept: 5e-3, max_iterations: 60, restarts: 3, damping: 5e-3, max_step: 0.35, normal_weight: 1.0 }
    }
}

#[derive(Clone, Debug)]
/// The result of one IK solve.
pub struct IkSolution {
    /// The solved joint values.
    pub q: Vec<f64>,
    /// Palm translation (palm frame) found along with `q`, zero unless allowed.
    pub shift: Vector3<f64>,
    /// Largest distance of a tip to its target (m).
    pub error: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Whether every tip came within `accept` of its target.
    pub reached: bool,
}

/// What one fingertip should reach: its centre at `point`, and the surface normal there
/// (palm frame) when the normal error is weighted.
#[derive(Clone, Debug)]
pub struct Target {
    /// The fingertip.
    pub tip: usize,
    /// Where its centre should go (palm frame).
    pub point: Point3<f64>,
    /// The surface's normal there (palm frame), when the normal error is weighted.
    pub normal: Option<Vector3<f64>>,
}

/// Move the variables `vars` of `q` so that each `(tip, target)` (palm frame) is reached.
pub fn solve(
    hand: &HandModel,
    vars: &[usize],
    targets: &[(usize, Point3<f64>)],
    q0: &[f64],
    params: &IkParams,
    rng: &mut impl Rng,
) -> IkSolution {
    let targets: Vec<Target> = targets.iter().map(|&(tip, point)| Target { tip, point, normal: None }).collect();
    solve_with_shift(hand, vars, &targets, q0, 0.0, params, rng)
}

/// Like [`solve`], but the palm may also translate by up to `shift_limit` (m): low-DOF hands
/// (a parallel gripper moves its tips along a line) then reach points their fingers alone miss.
pub(crate) fn solve_with_shift(
    hand: &HandModel,
    vars: &[usize],
    targets: &[Target],
    q0: &[f64],
    shift_limit: f64,
    params: &IkParams,
    rng: &mut impl Rng,
) -> IkSolution {
    let descend = |q: Vec<f64>| descend(hand, vars, targets, q, shift_limit, params);
    let mut best = descend(q0.to_vec());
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
        let attempt = descend(q);
        iterations += attempt.iterations;
        if attempt.error < best.error {
            best = attempt;
        }
    }
    best.iterations = iterations;
    best
}

fn descend(hand: &HandModel, vars: &[usize], targets: &[Target], mut q: Vec<f64>, shift_limit: f64, params: &IkParams) -> IkSolution {
    let m = 3 * targets.len();
    let shifting = shift_limit > 0.0;
    let columns = vars.len() + if shifting { 3 } else { 0 };
    let mut shift = Vector3::zeros();
    // Residual weights W = I + (w - 1) n n^T per target.
    let weights: Vec<Matrix3<f64>> = targets
        .iter()
        .map(|t| match t.normal {
            Some(n) => Matrix3::identity() + n.normalize() * n.normalize().transpose() * (params.normal_weight - 1.0),
            None => Matrix3::identity(),
        })
        .collect();
    let mut error = f64::INFINITY;
    let mut iterations = 0;
    let damping2 = params.damping * params.damping;
    for it in 0..=params.max_iterations {
        let poses = hand.poses(&q);
        let mut e = DVector::zeros(m);
        error = 0.0;
        for (k, t) in targets.iter().enumerate() {
            let d = t.point - (hand.tip_position(&poses, t.tip) + shift);
            error = f64::max(error, d.norm());
            e.fixed_rows_mut::<3>(3 * k).copy_from(&(weights[k] * d));
        }
        iterations = it;
        if error < params.tolerance || it == params.max_iterations {
            break;
        }
        let mut full = DMatrix::zeros(m, hand.kin.dof());
        for (k, target) in targets.iter().enumerate() {
            let t = &hand.tips[target.tip];
            hand.kin.add_point_jacobian(&poses, t.link, &(poses[t.link] * t.offset), &mut full, 3 * k);
        }
        // A palm shift moves every tip by the same vector: identity columns.
        let mut jac =
            DMatrix::from_fn(m, columns, |r, c| if c < vars.len() { full[(r, vars[c])] } else { f64::from(r % 3 == c - vars.len()) });
        for (k, w) in weights.iter().enumerate() {
            let block = w * jac.rows(3 * k, 3);
            jac.rows_mut(3 * k, 3).copy_from(&block);
        }
        let jjt = &jac * jac.transpose() + DMatrix::identity(m, m) * damping2;
        let Some(chol) = jjt.cholesky() else { break };
        let dq = jac.transpose() * chol.solve(&e);
        let biggest = dq.amax();
        let shrink = if biggest > params.max_step { params.max_step / biggest } else { 1.0 };
        for (c, &v) in vars.iter().enumerate() {
            let var = &hand.kin.variables[v];
            q[v] = (q[v] + shrink * dq[c]).clamp(var.lower, var.upper);
        }
        if shifting {
            shift += Vector3::new(dq[vars.len()], dq[vars.len() + 1], dq[vars.len() + 2]) * shrink;
            let n = shift.norm();
            if n > shift_limit {
                shift *= shift_limit / n;
            }
        }
    }
    IkSolution { q, shift, error, iterations, reached: error <= params.accept }
}
