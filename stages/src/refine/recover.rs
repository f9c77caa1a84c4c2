//! A grasp from a heatmap alone, what a trained network's output goes through: NMS contacts,
//! seats for the hand on them ([`super::seat`]; a wider search when the first finds none),
//! refinement from each seat in turn until one passes the caller's test (physics, say), then, when no seat holds, refinement from the palm
//! pose fitting the rest-pose fingertips ([`super::init`]) with its restart. No ground-truth
//! pose is used anywhere.

use super::optimize::{refine, refine_with_restart, RefineParams, Refined};
use super::seat::{seat_each, SeatParams};
use super::wrench::Aim;
use super::{init, nms};
use crate::rigid::scene::Scene;
use crate::rigid::{HandContext, LabelParams};
use nalgebra::{Point3, Vector3};
use rand::Rng;

#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The recovery's settings.
pub struct RecoverParams {
    /// Contacts from NMS: peaks at least this fraction of the cloud's extent apart ...
    pub nms: NmsParams,
    /// Seating the hand on the contacts.
    pub seat: SeatParams,
    /// The refinement from each start.
    pub refine: RefineParams,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
/// Non-maximum suppression on the heatmap.
pub struct NmsParams {
    /// Peaks at least this fraction of the cloud's longest extent apart.
    pub radius: f64,
    /// Only points at least this hot.
    pub threshold: f32,
}

impl Default for NmsParams {
    fn default() -> Self {
        Self { radius: 0.05, threshold: 0.5 }
    }
}

/// What the recovery did and found.
#[derive(Clone, Debug)]
pub struct Recovery {
    /// Cloud indices NMS picked.
    pub contacts: Vec<usize>,
    /// Seats found for the hand on them (and refined) before one passed.
    pub seats: usize,
    /// Whether the coolest contact was dropped for a second round of seats (a spurious blob).
    pub dropped: bool,
    /// Refinements run.
    pub refinements: usize,
    /// The accepted refinement, else the best one met (converged, then a grasp, then the
    /// lowest residual); `None` when there was nothing to refine (no contacts).
    pub refined: Option<Refined>,
    /// The fingertip on each contact in `refined`.
    pub tips: Vec<usize>,
    /// Whether `refined` passed the caller's test.
    pub accepted: bool,
    /// Soft IoU of the rest-pose fit's predicted heatmap, when that fallback ran.
    pub fallback_iou: Option<f64>,
}

/// Recovers a grasp of `scene` by `ctx`'s hand from the per-point `heat` alone, towards `aim`
/// with friction `mu`. `accept` judges a refined grasp that has its fingertips on the surface
/// (the caller's physics check): the first accepted one is returned. Deterministic for a given
/// `rng` state.
#[allow(clippy::too_many_arguments)]
pub fn recover<R: Rng>(
    scene: &Scene,
    ctx: &HandContext,
    label: &LabelParams,
    heat: &[f32],
    mu: f64,
    aim: &Aim,
    params: &RecoverParams,
    mut accept: impl FnMut(&Refined) -> bool,
    rng: &mut R,
) -> Recovery {
    let hand = ctx.hand;
    let extent = extent(&scene.points);
    let contacts = nms::nms(&scene.points, &scene.graph, heat, hand.tips.len(), extent * params.nms.radius, params.nms.threshold);
    let mut out = Recovery {
        contacts: contacts.clone(),
        seats: 0,
        dropped: false,
        refinements: 0,
        refined: None,
        tips: Vec::new(),
        accepted: false,
        fallback_iou: None,
    };
    if contacts.is_empty() {
        return out;
    }
    let goals: Vec<Point3<f64>> = contacts.iter().map(|&i| scene.points[i]).collect();
    let mut consider = |r: Refined, tips: &[usize], out: &mut Recovery| {
        out.refinements += 1;
        let ok = r.has_grasp(&params.refine) && accept(&r);
        let better = out.refined.as_ref().is_none_or(|b| rank(&r, &params.refine) > rank(b, &params.refine));
        if ok || (better && !out.accepted) {
            out.refined = Some(r);
            out.tips = tips.to_vec();
            out.accepted = ok;
        }
        ok
    };
    // A seat already touches its contacts: its forces alone (one subproblem, no step) often
    // pass, and cost a fraction of a refinement. Seats are refined as they are found, so the
    // search stops at the first that passes.
    let as_seated = RefineParams { max_iterations: 0, ..params.refine.clone() };
    // When no seat is found at all, a second, wider look (more turns about the free axis,
    // more tries) before anything else: it costs only the labels that need it.
    let wider = params.seat.wider();
    let mut try_seats = |contacts: &[usize], out: &mut Recovery, rng: &mut R| {
        let goals: Vec<Point3<f64>> = contacts.iter().map(|&i| scene.points[i]).collect();
        for seat_params in [&params.seat, &wider] {
            let found = out.seats;
            seat_each(scene, ctx, label, contacts, seat_params, rng, |s| {
                out.seats += 1;
                [&as_seated, &params.refine].into_iter().any(|p| {
                    let r = refine(scene, hand, s.palm_pose, s.q.clone(), &s.tips, &goals, mu, aim, p);
                    consider(r, &s.tips, out)
                })
            });
            if out.accepted || out.seats > found {
                break;
            }
        }
        out.accepted
    };
    if try_seats(&contacts, &mut out, rng) {
        return out;
    }
    // A network's spurious blob becomes an extra contact, most often cooler than the real
    // ones: when no seat held and the coolest contact is clearly cooler than the hottest, the
    // seats are tried once more without it. (A label's own heatmap peaks at 1 on every
    // contact, so this never runs on one.)
    let (hottest, coolest) = (heat[contacts[0]], heat[contacts[contacts.len() - 1]]);
    if contacts.len() >= 2 && coolest < SPURIOUS_BELOW * hottest {
        out.dropped = true;
        if try_seats(&contacts[..contacts.len() - 1], &mut out, rng) {
            return out;
        }
    }
    // No seat held (or none refined into an accepted grasp): the rest-pose fit, as before seats.
    if let Some(start) = init::initialize(hand, &scene.points, &scene.normals, heat, &contacts, extent / 25.0) {
        out.fallback_iou = Some(start.iou);
        let r = refine_with_restart(scene, hand, start.palm_pose, hand.rest.clone(), &start.assignment, &goals, mu, aim, &params.refine);
        consider(r, &start.assignment, &mut out);
    }
    out
}

/// A contact this much cooler than the hottest may be a spurious blob.
const SPURIOUS_BELOW: f32 = 0.9;

/// Converged beats a grasp that stopped short, which beats none; then the lower residual.
fn rank(r: &Refined, params: &RefineParams) -> (bool, bool, f64) {
    (r.converged, r.has_grasp(params), -r.residual)
}

/// Longest edge of the points' bounding box.
pub fn extent(points: &[Point3<f64>]) -> f64 {
    let (lo, hi) =
        points.iter().fold((Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)), |(a, b), p| (a.inf(&p.coords), b.sup(&p.coords)));
    (hi - lo).max()
}
