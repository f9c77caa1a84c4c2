//! Wrench-based refinement (paper eqs. 6-18), one convex subproblem per iteration: unknowns are
//! a palm twist, joint steps and contact forces; the objective is the wrench residual
//! ||sum G_i f_i - w||^2 plus the linearized fingertip-to-surface distances; constraints are the
//! exact friction cones, linearized non-penetration of the hand's spheres, joint limits and a
//! trust region. Solved with Clarabel; the pose and joints are updated and the problem rebuilt
//! around them until the residual and the fingertip distances are small.

use super::wrench::{grasp_map, Aim};
use crate::hand::HandModel;
use crate::rigid::forces::tangent_basis;
use crate::rigid::scene::Scene;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

/// Below this wrench residual the forces are re-solved alone at the current contacts.
const POLISH_BELOW: f64 = 1e-3;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The refinement's settings.
pub struct RefineParams {
    /// Most iterations.
    pub max_iterations: usize,
    /// Converged: wrench residual below this ...
    pub residual: f64,
    /// ... and every contacting fingertip within this of the surface (m).
    pub contact_distance: f64,
    /// Weight of the squared fingertip distances against the squared wrench residual.
    pub contact_weight: f64,
    /// Weight of the squared distance of each fingertip to its target contact point (from the
    /// heatmap), which keeps the fingers where the wrench can be made.
    pub target_weight: f64,
    /// Trust region: largest palm translation (m), palm rotation (rad) and joint step per iteration.
    pub step_translation: f64,
    /// Trust region of the palm rotation per iteration (rad).
    pub step_rotation: f64,
    /// Trust region of a joint per iteration (rad or m).
    pub step_joint: f64,
    /// Hand collision samples closer to the surface than this (m) are constrained ...
    pub sample_margin: f64,
    /// ... to sink at most this deep (m); the label generator allows 0.8 mm.
    pub sample_allowance: f64,
    /// Deepest a contacting fingertip may sink into the surface at convergence (m).
    pub tip_penetration: f64,
    /// No returned pose has a hand sample deeper than this in the object (m).
    pub penetration_tolerance: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            residual: 1e-6,
            contact_distance: 5e-3,
            contact_weight: 1e3,
            target_weight: 1e2,
            step_translation: 0.03,
            step_rotation: 0.3,
            step_joint: 0.3,
            sample_margin: 0.01,
            sample_allowance: 8e-4,
            tip_penetration: 5e-4,
            penetration_tolerance: 1e-3,
        }
    }
}

#[derive(Clone, Debug)]
/// The result of a refinement.
pub struct Refined {
    /// Palm pose (object frame).
    pub palm_pose: Isometry3<f64>,
    /// Joint values.
    pub q: Vec<f64>,
    /// Contact forces (object frame), one per contacting fingertip.
    pub forces: Vec<Vector3<f64>>,
    /// Where each contacting fingertip touches (object frame) and the inward normal there.
    pub contact_points: Vec<Point3<f64>>,
    /// Inward normals at the contacts.
    pub contact_normals: Vec<Vector3<f64>>,
    /// Distance of the net wrench from the aim.
    pub residual: f64,
    /// Largest |distance| of a contacting fingertip's sphere to the surface (m).
    pub contact_error: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Whether it reached a grasp with a residual below the tolerance.
    pub converged: bool,
    /// Deepest hand sample inside the object at the returned pose (m, at most the tolerance).
    pub penetration: f64,
    /// The refinement ended in a penetrating pose and fell back to the last one that kept
    /// out: the pose and joints are that one's, and there is no grasp (no forces or contacts).
    pub retreated: bool,
}

/// Refine from `palm_pose`, joints `q` and `tips[k]` touching near contact `k`, towards `aim`
/// (a wrench, force closure, or a generalized force about an articulated object's joint).
///
/// Returns the first iterate that converges; else the best grasp met on the way (fingertips
/// on the surface, no hand sample deeper than the tolerance, no finger-finger collision, the
/// lowest wrench residual), unconverged; else the last iterate when it keeps out of the
/// object, or the last pose that did, `retreated` and without a grasp.
#[allow(clippy::too_many_arguments)]
pub fn refine(
    scene: &Scene,
    hand: &HandModel,
    mut palm_pose: Isometry3<f64>,
    mut q: Vec<f64>,
    tips: &[usize],
    goals: &[Point3<f64>],
    mu: f64,
    aim: &Aim,
    params: &RefineParams,
) -> Refined {
    let k = tips.len();
    let (aim_rows, aim_values) = aim.residual_rows();
    let mut best: Option<Refined> = None;
    let mut last: Option<Refined> = None;
    // The last pose known to keep out of the object; a penetrating end falls back to it.
    let mut safe: Option<(Isometry3<f64>, Vec<f64>, f64)> = None;
    let mut known = SampleDistances::new(hand);
    let all_links: Vec<usize> = (0..hand.kin.links.len()).collect();
    for it in 0..=params.max_iterations {
        let world: Vec<Isometry3<f64>> = hand.poses(&q).into_iter().map(|p| palm_pose * p).collect();
        let origin = Point3::from(palm_pose.translation.vector);
        let tip_contacts = TipContacts::at(scene, hand, &world, &origin, tips);
        let aims = tip_aims(scene, hand, tips, goals, &tip_contacts);
        let samples = SampleRows::at(scene, hand, &world, &origin, &mut known, params);
        if samples.depth <= params.penetration_tolerance {
            safe = Some((palm_pose, q.clone(), samples.depth));
        }
        let contact_error = tip_contacts.phis.iter().map(|p| p.abs()).fold(0.0, f64::max);
        // A fingertip may hover up to `contact_distance` away, but not sink in further than
        // the penetration tolerance.
        let deepest_tip = tip_contacts.phis.iter().copied().fold(0.0, f64::min);
        // The aimed-at rows of the net wrench as a linear map of the forces.
        let g_map = &aim_rows * grasp_map(&tip_contacts.points, &Point3::origin());
        let at = Linearization {
            world: &world,
            origin: &origin,
            q: &q,
            contacts: &tip_contacts,
            aims: &aims,
            samples: &samples,
            g_map: &g_map,
            w: &aim_values,
        };
        let Some((dx, forces)) = subproblem(hand, &at, mu, aim.is_force_closure(), params) else {
            break;
        };
        let fvec = nalgebra::DVector::from_iterator(3 * k, forces.iter().flat_map(|f| [f.x, f.y, f.z]));
        let (residual, forces) = polish((&g_map * fvec - &aim_values).norm(), forces, &tip_contacts, mu, aim, params);
        let candidate = contact_error < params.contact_distance
            && deepest_tip > -params.tip_penetration
            && samples.depth <= params.penetration_tolerance
            && !hand.self_collides(&world);
        // The samples only pre-filter: a grasp is judged on the exact geometry, as labels are.
        let depth =
            if candidate { samples.depth.max(crate::rigid::exact::object_depth(scene, hand, &world, &all_links)) } else { samples.depth };
        let grasp = candidate && depth <= params.penetration_tolerance;
        let current = Refined {
            palm_pose,
            q: q.clone(),
            forces: forces.clone(),
            contact_points: tip_contacts.points,
            contact_normals: tip_contacts.normals,
            residual,
            contact_error,
            iterations: it,
            converged: grasp && residual < params.residual,
            penetration: depth,
            retreated: false,
        };
        if current.converged {
            return current;
        }
        if grasp && best.as_ref().is_none_or(|b| residual < b.residual) {
            best = Some(Refined { iterations: it, ..current.clone() });
        }
        last = Some(current);
        if it == params.max_iterations {
            break;
        }
        palm_pose = apply_step(hand, &palm_pose, &mut q, &dx);
    }
    let iterations = last.as_ref().map_or(0, |l| l.iterations);
    if let Some(b) = best {
        return Refined { iterations, ..b };
    }
    if let Some(l) = last.filter(|l| l.penetration <= params.penetration_tolerance) {
        return l;
    }
    // Never hand back a penetrating pose: return the last one that kept out, without a grasp.
    match safe {
        Some((pose, qs, depth)) => Refined::without_grasp(pose, qs, depth, iterations, true),
        None => Refined::without_grasp(palm_pose, q, f64::INFINITY, iterations, false),
    }
}

impl Refined {
    fn without_grasp(palm_pose: Isometry3<f64>, q: Vec<f64>, penetration: f64, iterations: usize, retreated: bool) -> Refined {
        Refined {
            palm_pose,
            q,
            forces: Vec::new(),
            contact_points: Vec::new(),
            contact_normals: Vec::new(),
            residual: f64::INFINITY,
            contact_error: f64::INFINITY,
            iterations,
            converged: false,
            penetration,
            retreated,
        }
    }
}

/// Where each tip centre should move: to its radius out from its goal contact point.
fn tip_aims(scene: &Scene, hand: &HandModel, tips: &[usize], goals: &[Point3<f64>], contacts: &TipContacts) -> Vec<Vector3<f64>> {
    (0..tips.len())
        .map(|kk| {
            let goal = goals[kk];
            let n_goal = scene.nearest_point(&goal).map_or(Vector3::zeros(), |(i, _)| scene.normals[i]);
            (goal - n_goal * hand.tips[tips[kk]].radius) - contacts.centres[kk]
        })
        .collect()
}

/// Near convergence, the configuration's residual is the force step's alone: in the joint
/// subproblem the wrench term shares the solver's relative accuracy with the contact terms,
/// which leaves it a few 1e-6 short when fingertips still hover.
fn polish(
    residual: f64,
    forces: Vec<Vector3<f64>>,
    contacts: &TipContacts,
    mu: f64,
    aim: &Aim,
    params: &RefineParams,
) -> (f64, Vec<Vector3<f64>>) {
    if residual >= params.residual && residual < POLISH_BELOW {
        if let Some(step) = super::wrench::solve(&contacts.points, &contacts.normals, mu, &Point3::origin(), aim) {
            if step.residual < residual {
                return (step.residual, step.forces);
            }
        }
    }
    (residual, forces)
}

/// The pose after a step: the palm twisted about its origin, then the joints moved and clamped.
fn apply_step(hand: &HandModel, palm_pose: &Isometry3<f64>, q: &mut [f64], dx: &[f64]) -> Isometry3<f64> {
    let dp = Vector3::new(dx[0], dx[1], dx[2]);
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(dx[3], dx[4], dx[5]));
    for v in 0..hand.kin.dof() {
        q[v] += dx[6 + v];
    }
    hand.kin.clamp(q);
    Isometry3::from_parts(Translation3::from(palm_pose.translation.vector + dp), rot * palm_pose.rotation)
}

/// The contacting fingertips at one configuration: sphere centres, where they touch (object
/// frame), inward normals there, signed surface distances of the spheres, and the gradients
/// of those distances in [palm twist, joints].
struct TipContacts {
    centres: Vec<Point3<f64>>,
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    phis: Vec<f64>,
    /// Outward surface gradient at each tip.
    grads: Vec<Vector3<f64>>,
    jacobians: Vec<DMatrix<f64>>,
}

impl TipContacts {
    fn at(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], origin: &Point3<f64>, tips: &[usize]) -> TipContacts {
        let mut out = TipContacts {
            centres: Vec::new(),
            points: Vec::new(),
            normals: Vec::new(),
            phis: Vec::new(),
            grads: Vec::new(),
            jacobians: Vec::new(),
        };
        for &t in tips {
            let tip = &hand.tips[t];
            let c = world[tip.link] * tip.offset;
            let (d, proj) = scene.closest(&c);
            let away = c - proj;
            let g = if away.norm() > 1e-12 {
                away.normalize() * d.signum()
            } else {
                -scene.normals[scene.nearest_point(&c).map_or(0, |x| x.0)]
            };
            out.phis.push(d - tip.radius);
            out.grads.push(g);
            out.normals.push(-g);
            out.points.push(c - g * tip.radius);
            out.jacobians.push(point_jacobian(hand, world, tip.link, &c, origin));
            out.centres.push(c);
        }
        out
    }
}

/// Linearized non-penetration of the hand's collision samples near the surface, the very
/// points the penetration check judges: row `a` and bound `b` say `a' dx <= b`. Also the
/// deepest sample (m, 0 when none is inside), which is the configuration's penetration.
struct SampleRows {
    rows: Vec<(nalgebra::DVector<f64>, f64)>,
    depth: f64,
}

/// Where each collision sample was when its surface distance was last computed, and that
/// distance. The signed distance is 1-Lipschitz, so a sample that has since moved by `m`
/// is still at least `d - m` out: while that exceeds the margin it needs no new query, which
/// spares most queries once the steps get small.
struct SampleDistances {
    seen: Vec<Vec<(Point3<f64>, f64)>>,
}

impl SampleDistances {
    fn new(hand: &HandModel) -> SampleDistances {
        SampleDistances { seen: hand.link_points.iter().map(|pts| vec![(Point3::origin(), f64::NEG_INFINITY); pts.len()]).collect() }
    }
}

impl SampleRows {
    fn at(
        scene: &Scene,
        hand: &HandModel,
        world: &[Isometry3<f64>],
        origin: &Point3<f64>,
        known: &mut SampleDistances,
        params: &RefineParams,
    ) -> SampleRows {
        let mut out = SampleRows { rows: Vec::new(), depth: 0.0 };
        for link in 0..hand.kin.links.len() {
            let Some((centre, reach)) = hand.link_bounds[link] else { continue };
            if scene.signed_distance(&(world[link] * centre)) > reach + params.sample_margin {
                continue;
            }
            for (sample, seen) in hand.link_points[link].iter().zip(known.seen[link].iter_mut()) {
                let c = world[link] * sample;
                if seen.1 - (c - seen.0).norm() > params.sample_margin {
                    continue;
                }
                let (d, proj) = scene.closest(&c);
                *seen = (c, d);
                out.depth = out.depth.max(-d);
                let away = c - proj;
                if d > params.sample_margin || away.norm() < 1e-12 {
                    continue;
                }
                // d + g' J dx >= -allowance. A sample already deeper must not get deeper, so
                // dx = 0 always satisfies every row and the subproblem stays feasible.
                let g = away.normalize() * d.signum();
                let bound = (d + params.sample_allowance).max(0.0);
                let a = point_jacobian(hand, world, link, &c, origin).transpose() * g;
                out.rows.push((-a, bound));
            }
        }
        out
    }
}

/// [`refine`], and when that does not converge to a collision-free grasp, once more from the
/// palm pose that fits the rest-pose fingertips onto the goals ([`super::init::fit`]) with the
/// fingers at rest. A start far off (30 cm away and turned, as in the paper's Table II) can
/// leave the fingers caught on the wrong side; the fitted pose starts them at their contacts.
/// Returns the converged attempt, else the better of the two.
#[allow(clippy::too_many_arguments)]
pub fn refine_with_restart(
    scene: &Scene,
    hand: &HandModel,
    palm_pose: Isometry3<f64>,
    q: Vec<f64>,
    tips: &[usize],
    goals: &[Point3<f64>],
    mu: f64,
    aim: &Aim,
    params: &RefineParams,
) -> Refined {
    let first = refine(scene, hand, palm_pose, q, tips, goals, mu, aim, params);
    if first.converged {
        return first;
    }
    let normals: Vec<Vector3<f64>> =
        goals.iter().map(|g| scene.nearest_point(g).map_or(Vector3::zeros(), |(i, _)| scene.normals[i])).collect();
    let fitted = super::init::fit(hand, goals, &normals, tips);
    let second = refine(scene, hand, fitted, hand.rest.clone(), tips, goals, mu, aim, params);
    // Converged beats a grasp that stopped short, which beats none; then the lower residual.
    let rank = |r: &Refined| (r.converged, r.has_grasp(params), -r.residual);
    if rank(&second) > rank(&first) {
        second
    } else {
        first
    }
}

impl Refined {
    /// Fingertips on the surface, with forces, at a pose that keeps out of the object.
    pub fn has_grasp(&self, params: &RefineParams) -> bool {
        !self.retreated
            && !self.forces.is_empty()
            && self.contact_error < params.contact_distance
            && self.penetration <= params.penetration_tolerance
    }
}

/// d(point)/d[palm translation, palm rotation (about the palm origin), joints], 3 x (6 + dof).
fn point_jacobian(hand: &HandModel, world: &[Isometry3<f64>], link: usize, p: &Point3<f64>, origin: &Point3<f64>) -> DMatrix<f64> {
    let dof = hand.kin.dof();
    let mut j = DMatrix::zeros(3, 6 + dof);
    j.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
    let r = p - origin;
    // d(p)/d(theta) = -[r]x
    let skew = Matrix3::new(0.0, r.z, -r.y, -r.z, 0.0, r.x, r.y, -r.x, 0.0);
    j.view_mut((0, 3), (3, 3)).copy_from(&skew);
    let mut jq = DMatrix::zeros(3, dof);
    hand.kin.add_point_jacobian(world, link, p, &mut jq, 0);
    j.view_mut((0, 6), (3, dof)).copy_from(&jq);
    j
}

/// One step's linear model of the grasp at the current configuration: what the subproblem is
/// built from.
struct Linearization<'a> {
    world: &'a [Isometry3<f64>],
    origin: &'a Point3<f64>,
    q: &'a [f64],
    contacts: &'a TipContacts,
    /// Where each tip centre should move (its goal minus its position).
    aims: &'a [Vector3<f64>],
    samples: &'a SampleRows,
    /// The aimed-at rows of the net wrench as a linear map of the forces.
    g_map: &'a DMatrix<f64>,
    /// The aimed-at wrench values.
    w: &'a nalgebra::DVector<f64>,
}

/// The step of one iteration: `[palm twist, joints]` and the contact forces, from one SOCP.
fn subproblem(
    hand: &HandModel,
    at: &Linearization,
    mu: f64,
    closure: bool,
    params: &RefineParams,
) -> Option<(Vec<f64>, Vec<Vector3<f64>>)> {
    let nx = 6 + hand.kin.dof();
    let k = at.contacts.phis.len();
    let n = nx + 3 * k;
    let (p, lin) = objective(at, nx, n, params);
    let mut c = Constraints::new(n);
    if closure {
        // Force closure: the normal components of the forces add up to one (sets the scale).
        let coeffs: Vec<(usize, f64)> = (0..k).flat_map(|kk| (0..3).map(move |i| (nx + 3 * kk + i, at.contacts.normals[kk][i]))).collect();
        c.push(&coeffs, 1.0);
        c.close(SupportedConeT::ZeroConeT(1));
    }
    step_bounds(hand, at, &mut c, params);
    c.close(SupportedConeT::NonnegativeConeT(c.open));
    for kk in 0..k {
        let nn = at.contacts.normals[kk];
        let (t1, t2) = tangent_basis(&nn);
        for (dir, scale) in [(nn, mu), (t1, 1.0), (t2, 1.0)] {
            let coeffs: Vec<(usize, f64)> = (0..3).map(|i| (nx + 3 * kk + i, -scale * dir[i])).collect();
            c.push(&coeffs, 0.0);
        }
        c.close(SupportedConeT::SecondOrderConeT(3));
    }
    let upper: Vec<Vec<f64>> = (0..n).map(|r| (0..n).map(|col| if col >= r { p[(r, col)] } else { 0.0 }).collect()).collect();
    let settings = DefaultSettings { verbose: false, ..DefaultSettings::default() };
    let mut solver =
        DefaultSolver::new(&CscMatrix::from(&upper), lin.as_slice(), &CscMatrix::from(&c.rows), &c.b, &c.cones, settings).ok()?;
    solver.solve();
    if !matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return None;
    }
    let x = &solver.solution.x;
    let forces = (0..k).map(|kk| Vector3::new(x[nx + 3 * kk], x[nx + 3 * kk + 1], x[nx + 3 * kk + 2])).collect();
    Some((x[..nx].to_vec(), forces))
}

/// The quadratic objective `1/2 x'Px + lin'x` over `x = [dx, forces]`:
/// `||S G f - t||^2 + rho sum (phi_k + g_k' J_k dx)^2 + target |J_k dx - aim_k|^2 + eps |dx|^2`.
fn objective(at: &Linearization, nx: usize, n: usize, params: &RefineParams) -> (DMatrix<f64>, nalgebra::DVector<f64>) {
    let (phis, grads, jacs) = (&at.contacts.phis, &at.contacts.grads, &at.contacts.jacobians);
    let k = phis.len();
    let mut p = DMatrix::zeros(n, n);
    let mut lin = nalgebra::DVector::zeros(n);
    // The wrench residual at the current contacts: linear in the forces. (Linearizing it in
    // the pose as well, through the torque arms, was tried: it pulled tips off their goals
    // and lowered the Table II success rates, so the pose follows the contact terms alone.)
    let mut a_wrench = DMatrix::zeros(at.g_map.nrows(), n);
    a_wrench.view_mut((0, nx), (at.g_map.nrows(), 3 * k)).copy_from(at.g_map);
    p += a_wrench.transpose() * &a_wrench * 2.0;
    lin += a_wrench.transpose() * at.w * -2.0;
    for kk in 0..k {
        let a = jacs[kk].transpose() * grads[kk]; // nx
        let outer = &a * a.transpose() * (2.0 * params.contact_weight);
        let mut block = p.view_mut((0, 0), (nx, nx));
        block += outer;
        let mut head = lin.rows_mut(0, nx);
        head += &a * (2.0 * params.contact_weight * phis[kk]);
        // target_weight |J dx - aim|^2
        let jt = jacs[kk].transpose();
        let outer = &jt * &jacs[kk] * (2.0 * params.target_weight);
        let mut block = p.view_mut((0, 0), (nx, nx));
        block += outer;
        let mut head = lin.rows_mut(0, nx);
        head -= &jt * at.aims[kk] * (2.0 * params.target_weight);
    }
    for i in 0..nx {
        p[(i, i)] += 1e-6;
    }
    (p, lin)
}

/// The constraint rows `A x <= b` (Clarabel's `b - A x` in a cone), grouped into cones.
struct Constraints {
    n: usize,
    rows: Vec<Vec<f64>>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    /// Rows pushed since the last cone was closed.
    open: usize,
}

impl Constraints {
    fn new(n: usize) -> Constraints {
        Constraints { n, rows: Vec::new(), b: Vec::new(), cones: Vec::new(), open: 0 }
    }

    fn push(&mut self, coeffs: &[(usize, f64)], rhs: f64) {
        let mut row = vec![0.0; self.n];
        for &(i, v) in coeffs {
            row[i] += v;
        }
        self.rows.push(row);
        self.b.push(rhs);
        self.open += 1;
    }

    fn close(&mut self, cone: SupportedConeT<f64>) {
        self.cones.push(cone);
        self.open = 0;
    }
}

/// The nonnegative rows on the step: trust region, joint limits, sample clearance from the
/// object, and finger-finger sphere clearance.
fn step_bounds(hand: &HandModel, at: &Linearization, c: &mut Constraints, params: &RefineParams) {
    let dof = hand.kin.dof();
    let nx = 6 + dof;
    for i in 0..nx {
        let s = if i < 3 {
            params.step_translation
        } else if i < 6 {
            params.step_rotation
        } else {
            params.step_joint
        };
        c.push(&[(i, 1.0)], s);
        c.push(&[(i, -1.0)], s);
    }
    for v in 0..dof {
        let var = &hand.kin.variables[v];
        c.push(&[(6 + v, 1.0)], var.upper - at.q[v]);
        c.push(&[(6 + v, -1.0)], at.q[v] - var.lower);
    }
    for (a, bound) in &at.samples.rows {
        let coeffs: Vec<(usize, f64)> = (0..nx).map(|i| (i, a[i])).collect();
        c.push(&coeffs, *bound);
    }
    // Finger against finger: keep self-collision sphere pairs apart, linearized along the line
    // between their centres. Pairs already overlapping must not get worse (always feasible).
    for &(ia, ib) in &hand.sphere_pairs {
        let (sa, sb) = (&hand.spheres[ia], &hand.spheres[ib]);
        let (ca, cb) = (at.world[sa.link] * sa.center, at.world[sb.link] * sb.center);
        let d = (ca - cb).norm();
        let gap = d - sa.radius - sb.radius;
        if gap > 0.01 || d < 1e-9 {
            continue;
        }
        let u = (ca - cb) / d;
        let ja = point_jacobian(hand, at.world, sa.link, &ca, at.origin);
        let jb = point_jacobian(hand, at.world, sb.link, &cb, at.origin);
        let a = (ja - jb).transpose() * u;
        let coeffs: Vec<(usize, f64)> = (0..nx).map(|i| (i, -a[i])).collect();
        c.push(&coeffs, gap.max(0.0));
    }
}
