//! Rigid contact labels for one object at one scale and one hand (ManiFM's recipe, DESIGN.md
//! section 2): palm poses facing the object, fingertip IK to nearby surface points, rejection of
//! penetrating and self-colliding hands, friction-cone forces, the wrench they sum to, the
//! motion that wrench produces, and the heatmaps a network learns from.

mod closure;
pub mod exact;
pub mod forces;
mod heatmap;
mod nearest;
pub(crate) mod palm;
pub mod scene;
mod workspace;

pub use closure::{force_closure, Closure};
pub use workspace::{Sample, Workspace};

use crate::articulated;
use crate::deadline::{Deadline, TimedOut};
use crate::hand::ik::{self, IkParams};
use crate::hand::spec::PalmSampling;
use crate::hand::HandModel;
use crate::params::{range, require, ParamError};
use crate::seed;
use forces::{contact_wrench, motion_from_wrench, sample_in_cone};
use nalgebra::{Isometry3, Point3, Unit, Vector3, Vector6};
use rand::seq::SliceRandom;
use rand::Rng;
use scene::Scene;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The rigid labels' settings (`[rigid.params]` in a recipe).
pub struct LabelParams {
    /// Examples per (object, scale, hand).
    pub examples: usize,
    /// Palm poses tried per wanted example before giving up on the rest.
    pub attempts_per_example: usize,
    /// Stop early when this many palm poses in a row gave nothing (an object too big for a
    /// gripper, say): the rest of the budget would be spent the same way.
    pub give_up_after: usize,
    /// Friction coefficient range, one draw per example.
    pub friction: [f64; 2],
    /// Normal force range (N), one draw per contact.
    pub normal_force: [f64; 2],
    /// Largest angle between the palm's approach axis and the surface normal (degrees).
    pub approach_jitter_deg: f64,
    /// Fewest contacts an example may have (ignored when `contacts` is given).
    pub min_contacts: usize,
    /// The wanted distribution of contacts per example, as weights per count (e.g. `{ 2 = 1,
    /// 3 = 1 }`: half two-contact, half three-contact examples). Each (object, scale, hand)
    /// splits its `examples` by these weights (largest remainder first) and every example has
    /// exactly its count. `None`: any count of at least `min_contacts`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<ContactCounts>,
    /// A fingertip configuration is a candidate when its tip is this close to touching (m).
    pub reach: f64,
    /// Random configurations per finger group used to find candidates.
    pub workspace_samples: usize,
    /// IK attempts (from different candidates) per finger group and palm pose.
    pub candidates_per_group: usize,
    /// The first finger group solved may also move the palm by up to this much (m).
    pub palm_shift: f64,
    /// Hands deeper than this inside the object are rejected (m).
    pub penetration_tolerance: f64,
    /// Longest horizon of the target motion (s).
    pub dt: f64,
    /// Shorten the horizon so that no cloud point moves farther than this (m).
    pub max_motion: f64,
    /// The finger IK's settings.
    pub ik: IkParams,
    /// Benchmarks only (never read from a recipe): judge hand-object penetration on the
    /// collision samples alone, as the first wave did, to measure what the exact judge costs
    /// and what it catches.
    #[serde(skip)]
    pub sampled_judge_only: bool,
}

impl LabelParams {
    /// Checks every key; the error names it.
    pub fn validate(&self) -> Result<(), ParamError> {
        range("friction", self.friction, 0.0)?;
        require(self.friction[1] <= 10.0, "friction", || format!("must stay within [0, 10], got {:?}", self.friction))?;
        range("normal_force", self.normal_force, 0.0)?;
        require(self.normal_force[1] <= 1e4, "normal_force", || format!("must stay within [0, 1e4] N, got {:?}", self.normal_force))?;
        let count =
            |key: &str, v: usize, lo: usize, hi: usize| require((lo..=hi).contains(&v), key, || format!("must be in {lo}..={hi}, got {v}"));
        count("examples", self.examples, 0, 10_000)?;
        count("attempts_per_example", self.attempts_per_example, 1, 100_000)?;
        count("give_up_after", self.give_up_after, 1, 10_000_000)?;
        count("min_contacts", self.min_contacts, 1, 64)?;
        count("workspace_samples", self.workspace_samples, 1, 1_000_000)?;
        count("candidates_per_group", self.candidates_per_group, 1, 1000)?;
        // Lengths and times: positive where a zero would divide or stall, finite everywhere.
        let positive = |key: &str, v: f64, hi: f64| require(v > 0.0 && v <= hi, key, || format!("must be in (0, {hi}], got {v}"));
        positive("reach", self.reach, 1.0)?;
        positive("dt", self.dt, 100.0)?;
        positive("max_motion", self.max_motion, 1.0)?;
        let at_least_zero = |key: &str, v: f64, hi: f64| require((0.0..=hi).contains(&v), key, || format!("must be in [0, {hi}], got {v}"));
        at_least_zero("palm_shift", self.palm_shift, 1.0)?;
        at_least_zero("penetration_tolerance", self.penetration_tolerance, 0.1)?;
        require((0.0..=90.0).contains(&self.approach_jitter_deg), "approach_jitter_deg", || {
            format!("must be in [0, 90], got {}", self.approach_jitter_deg)
        })?;
        self.ik.validate().map_err(|e| e.within("ik"))
    }
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            examples: 8,
            attempts_per_example: 40,
            give_up_after: 150,
            friction: [0.3, 1.0],
            normal_force: [0.1, 1.0],
            approach_jitter_deg: 30.0,
            min_contacts: 1,
            contacts: None,
            reach: 0.02,
            workspace_samples: 256,
            candidates_per_group: 3,
            palm_shift: 0.02,
            penetration_tolerance: 8e-4,
            dt: 0.1,
            max_motion: 0.005,
            // Candidates start IK near its answer; restarts from random poses rarely pay here.
            ik: IkParams { restarts: 0, normal_weight: 10.0, ..IkParams::default() },
            sampled_judge_only: false,
        }
    }
}

/// One labelled grasp, compact: what is drawn and solved. The per-point fields a network
/// reads are derived from it by [`dense`]. Object frame: centre of mass at the origin, metres.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Grasp {
    /// Palm frame in the object frame: x, y, z, qx, qy, qz, qw.
    pub palm_pose: [f64; 7],
    /// Joint positions of the hand's actuated variables.
    pub joint_pos: Vec<f64>,
    /// Per contact: cloud index of the contact point and the fingertip touching it.
    pub contact_ids: Vec<u32>,
    /// Per contact: the fingertip touching it.
    pub fingertip_ids: Vec<u32>,
    /// Per contact: the contact point on the object surface.
    pub contact_points: Vec<[f64; 3]>,
    /// Inward unit normals at the contacts.
    pub contact_normals: Vec<[f64; 3]>,
    /// Point of each fingertip's contact sphere nearest its contact point.
    pub fingertip_points: Vec<[f64; 3]>,
    /// Per contact: the force applied to the object.
    pub forces: Vec<[f64; 3]>,
    /// Friction coefficient of the example.
    pub friction: f64,
    /// Sum over contacts of [f; p x f] about the centre of mass.
    pub wrench: [f64; 6],
    /// `wrench / |wrench|`.
    pub target_wrench: [f64; 6],
    /// Horizon of the target motion (s).
    pub dt: f64,
    /// Rigid motion over `dt`: translation and rotation vector (axis * angle).
    pub translation: [f64; 3],
    /// Rotation vector of the motion over `dt`.
    pub rotation: [f64; 3],
    /// The region mask is all ones (else only the regions holding contacts).
    pub(crate) all_regions: bool,
    /// Articulated objects: the wrench projected on the joint, and what it does there. Then
    /// `translation`/`rotation` are the moving part's motion (p' = R p + t), not the object's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<JointLabel>,
    /// When the contacts are force closure (rigid objects): forces strictly inside the cones,
    /// normal parts summing to 1, with zero net wrench (Clarabel SOCP; the certificate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closure_forces: Option<Vec<[f64; 3]>>,
    /// Deepest hand sample inside the object (m, 0 when none).
    pub penetration: f64,
}

/// Halvings of a label's horizon at most before it is dropped for failing its physics check.
const HORIZON_HALVINGS: usize = 3;

/// The label's own physics check asks for this share of the tolerance readers use, so that a
/// reader's f32 copy of the cloud and target passes too.
const PHYSICS_MARGIN: f64 = 0.5;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
/// An articulated object's label in joint space.
pub struct JointLabel {
    /// P^J: generalized force = P^J . wrench.
    pub projection: [f64; 6],
    /// Generalized force about the joint.
    pub effort: f64,
    /// Joint displacement over dt (rad or m).
    pub displacement: f64,
}

/// Per-point fields of a grasp.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Where the motion takes each cloud point, minus where it is.
    pub target_motion: Vec<[f32; 3]>,
    /// Per cloud point: contact heatmap (1 at a contact, falling off along the surface).
    pub heatmap: Vec<f32>,
    /// Per cloud point: force map (the nearest contact's force, scaled by the heatmap).
    pub force_map: Vec<[f32; 3]>,
    /// Per cloud point: 1 where its region holds a contact (or all ones).
    pub region_mask: Vec<u8>,
    /// The hand's collision samples at the grasp, object frame.
    pub hand_points: Vec<[f32; 3]>,
}

/// The object cloud as the dense fields need it.
pub struct CloudView<'a> {
    /// Cloud points (object frame).
    pub points: &'a [Point3<f64>],
    /// Region of each point.
    pub regions: &'a [u16],
    /// k-NN graph over the points (neighbour, distance).
    pub graph: &'a [Vec<(u32, f64)>],
    /// Longest bounding-box edge of the cloud; heatmap sigma = extent / 25.
    pub extent: f64,
    /// Articulated objects: which points move with the part (the others stay put).
    pub moving: Option<&'a [u8]>,
}

/// The per-point fields of a grasp on the cloud: heatmap, force map, region mask, hand points.
pub fn dense(g: &Grasp, cloud: &CloudView, hand: &HandModel) -> Dense {
    let ids: Vec<usize> = g.contact_ids.iter().map(|&i| i as usize).collect();
    let weights = heatmap::contact_weights(cloud.graph, &ids, cloud.extent / 25.0);
    let n = cloud.points.len();
    let forces: Vec<Vector3<f64>> = g.forces.iter().map(|f| Vector3::from(*f)).collect();
    let motion = forces::Motion { translation: Vector3::from(g.translation), rotation: Vector3::from(g.rotation) };
    let held: Vec<u16> = ids.iter().map(|&i| cloud.regions[i]).collect();
    let pose = palm_isometry(&g.palm_pose);
    let world: Vec<Isometry3<f64>> = hand.poses(&g.joint_pos).into_iter().map(|p| pose * p).collect();
    let all_links: Vec<usize> = (0..hand.kin.links.len()).collect();
    Dense {
        target_motion: cloud
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| if cloud.moving.is_some_and(|m| m[i] == 0) { [0.0; 3] } else { (motion.apply(p) - p).map(|c| c as f32).into() })
            .collect(),
        heatmap: heatmap::heatmap(&weights, n),
        force_map: heatmap::force_map(&weights, &forces, n),
        region_mask: cloud.regions.iter().map(|r| u8::from(g.all_regions || held.contains(r))).collect(),
        hand_points: posed_points(hand, &world, &all_links).map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
    }
}

/// The palm pose as an isometry (x, y, z, qx, qy, qz, qw).
pub fn palm_isometry(p: &[f64; 7]) -> Isometry3<f64> {
    let q = nalgebra::Quaternion::new(p[6], p[3], p[4], p[5]);
    Isometry3::from_parts(nalgebra::Translation3::new(p[0], p[1], p[2]), nalgebra::UnitQuaternion::from_quaternion(q))
}

/// Weights of the contact counts per example, from a recipe table such as `{ 1 = 1, 3 = 2 }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "BTreeMap<String, f64>", into = "BTreeMap<String, f64>")]
pub struct ContactCounts {
    /// (count, weight), counts ascending, weights positive.
    weights: Vec<(usize, f64)>,
}

/// A contact-count table that cannot be used.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ContactCountsError {
    #[error("contact count `{0}` is not a whole number")]
    /// A table key is not a whole number.
    NotACount(String),
    #[error("a contact count must be at least 1")]
    /// A contact count of 0.
    Zero,
    #[error("weight of {count} contacts must be a finite number >= 0 (got {weight})")]
    /// A weight that is negative or not finite.
    BadWeight { count: usize, weight: f64 },
    #[error("give at least one contact count a positive weight")]
    /// No count has a positive weight.
    NoWeight,
}

impl TryFrom<BTreeMap<String, f64>> for ContactCounts {
    type Error = ContactCountsError;
    fn try_from(table: BTreeMap<String, f64>) -> Result<Self, ContactCountsError> {
        let mut weights = Vec::new();
        for (key, w) in table {
            let count: usize = key.trim().parse().map_err(|_| ContactCountsError::NotACount(key.clone()))?;
            if count == 0 {
                return Err(ContactCountsError::Zero);
            }
            if !(w.is_finite() && w >= 0.0) {
                return Err(ContactCountsError::BadWeight { count, weight: w });
            }
            if w > 0.0 {
                weights.push((count, w));
            }
        }
        if weights.is_empty() {
            return Err(ContactCountsError::NoWeight);
        }
        weights.sort_by_key(|w| w.0);
        Ok(ContactCounts { weights })
    }
}

impl From<ContactCounts> for BTreeMap<String, f64> {
    fn from(c: ContactCounts) -> Self {
        c.weights.into_iter().map(|(k, w)| (k.to_string(), w)).collect()
    }
}

impl ContactCounts {
    /// The largest count asked for.
    pub fn most(&self) -> usize {
        self.weights.last().map_or(0, |w| w.0)
    }

    /// `(count, weight share)` per count, ascending.
    pub(crate) fn shares(&self) -> Vec<(usize, f64)> {
        let total: f64 = self.weights.iter().map(|w| w.1).sum();
        self.weights.iter().map(|&(k, w)| (k, w / total)).collect()
    }

    /// How many of `examples` get each count: the floor of each share, then one more to the
    /// largest remainders (the smaller count first on ties). Sums to `examples`.
    pub fn quotas(&self, examples: usize) -> Vec<(usize, usize)> {
        let shares = self.shares();
        let mut out: Vec<(usize, usize)> = shares.iter().map(|&(k, s)| (k, (s * examples as f64).floor() as usize)).collect();
        let mut left = examples - out.iter().map(|q| q.1).sum::<usize>();
        let mut order: Vec<usize> = (0..shares.len()).collect();
        let rem = |i: usize| shares[i].1 * examples as f64 - out[i].1 as f64;
        order.sort_by(|&a, &b| rem(b).total_cmp(&rem(a)).then(a.cmp(&b)));
        for i in order {
            if left == 0 {
                break;
            }
            out[i].1 += 1;
            left -= 1;
        }
        out
    }
}

/// Why palm poses were rejected, and how IK fared.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Stats {
    /// Palm poses tried.
    pub attempts: u64,
    /// Examples accepted.
    pub accepted: u64,
    /// Accepted examples whose contacts are force closure.
    #[serde(default)]
    pub force_closure: u64,
    pub(crate) palm_collision: u64,
    pub(crate) finger_penetration: u64,
    pub(crate) idle_finger_penetration: u64,
    /// Candidates rejected for self-collision.
    pub self_collision: u64,
    pub(crate) too_few_contacts: u64,
    /// Labels whose forces missed their own target motion in rapier even with the horizon
    /// halved (not made).
    #[serde(default)]
    pub physics_rejected: u64,
    /// Accepted examples per contact count: `contacts[k]` have `k` contacts. (A list, not a
    /// map: run logs flatten these stats, and serde cannot read integer map keys back there.)
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub contacts: Vec<u64>,
    /// Finger IK solves.
    pub ik_calls: u64,
    /// Finger IK solves that reached their point.
    pub ik_reached: u64,
    /// Finger IK iterations in all.
    pub ik_iterations: u64,
}

impl Stats {
    /// Adds another tally to this one.
    pub fn add(&mut self, o: &Stats) {
        self.attempts += o.attempts;
        self.accepted += o.accepted;
        self.force_closure += o.force_closure;
        self.palm_collision += o.palm_collision;
        self.finger_penetration += o.finger_penetration;
        self.idle_finger_penetration += o.idle_finger_penetration;
        self.self_collision += o.self_collision;
        self.too_few_contacts += o.too_few_contacts;
        self.physics_rejected += o.physics_rejected;
        for (k, &n) in o.contacts.iter().enumerate() {
            self.count_contacts(k, n);
        }
        self.ik_calls += o.ik_calls;
        self.ik_reached += o.ik_reached;
        self.ik_iterations += o.ik_iterations;
    }

    /// Counts `n` more accepted examples with `k` contacts.
    pub(crate) fn count_contacts(&mut self, k: usize, n: u64) {
        if self.contacts.len() <= k {
            self.contacts.resize(k + 1, 0);
        }
        self.contacts[k] += n;
    }

    /// Rejections by reason, for reports.
    pub fn rejections(&self) -> [(&'static str, u64); 6] {
        [
            ("palm_collision", self.palm_collision),
            ("finger_penetration", self.finger_penetration),
            ("idle_finger_penetration", self.idle_finger_penetration),
            ("self_collision", self.self_collision),
            ("too_few_contacts", self.too_few_contacts),
            ("physics_rejected", self.physics_rejected),
        ]
    }
}

/// Cell of the scene's nearest-point grid for this hand: a fingertip within `reach` of touching
/// has its centre at most this far from its contact point.
pub fn grid_cell(hand: &HandModel, params: &LabelParams) -> f64 {
    params.reach + hand.tips.iter().map(|t| t.radius).fold(0.0, f64::max)
}

/// The hand data label generation needs besides the model: reachable configurations and which
/// links each finger group moves.
pub struct HandContext<'a> {
    /// The hand.
    pub hand: &'a HandModel,
    /// Its reachable configurations, sampled once.
    pub workspace: Workspace,
    group_links: Vec<Vec<usize>>,
    pub(crate) group_spheres: Vec<Vec<usize>>,
    /// Per group, which links it moves (indexed by link): its exact self-collision pairs are
    /// those with a link in here.
    group_moves: Vec<Vec<bool>>,
    pub(crate) palm_links: Vec<usize>,
    /// Per fingertip, the links from it up to the root (the finger, as a checker reading the
    /// shard sees it): a tip without a contact is an idle finger even when its group has one.
    tip_chains: Vec<Vec<usize>>,
}

impl<'a> HandContext<'a> {
    /// The workspace samples are drawn from the hand's own seed, so every tool that builds a
    /// context for a hand sees the same samples.
    pub fn new(hand: &'a HandModel, params: &LabelParams) -> HandContext<'a> {
        let seed_value = seed::derive(hand.seed, &["workspace"]);
        let link_vars: Vec<Vec<usize>> = (0..hand.kin.links.len()).map(|l| hand.kin.variables_of(l)).collect();
        let group_links: Vec<Vec<usize>> = hand
            .groups
            .iter()
            .map(|g| (0..link_vars.len()).filter(|&l| link_vars[l].iter().any(|v| g.vars.contains(v))).collect())
            .collect();
        let palm_links = (0..link_vars.len()).filter(|&l| link_vars[l].is_empty()).collect();
        let group_spheres: Vec<Vec<usize>> = hand
            .groups
            .iter()
            .map(|g| (0..hand.spheres.len()).filter(|&s| link_vars[hand.spheres[s].link].iter().any(|v| g.vars.contains(v))).collect())
            .collect();
        let group_moves = group_links.iter().map(|own: &Vec<usize>| (0..link_vars.len()).map(|l| own.contains(&l)).collect()).collect();
        let mut parent = vec![None; hand.kin.links.len()];
        for j in &hand.kin.joints {
            parent[j.child] = Some(j.parent);
        }
        let tip_chains = hand
            .tips
            .iter()
            .map(|t| std::iter::successors(Some(t.link), |&l| parent[l]).filter(|&l| parent[l].is_some()).collect())
            .collect();
        HandContext {
            tip_chains,
            hand,
            workspace: Workspace::new(hand, params.workspace_samples, seed_value),
            group_links,
            group_spheres,
            group_moves,
            palm_links,
        }
    }
}

pub(crate) struct Contact {
    pub(crate) tip: usize,
    pub(crate) point: usize,
}

/// Generate up to `params.examples` labels (split by `params.contacts` when given).
/// Deterministic for a given `rng` state.
pub fn generate(scene: &Scene, ctx: &HandContext, params: &LabelParams, rng: &mut impl Rng) -> (Vec<Grasp>, Stats) {
    generate_within(scene, ctx, params, rng, Deadline::none()).expect("no time limit")
}

/// [`generate`], giving up between attempts once `deadline` has passed (the labels made so far
/// are dropped with it: a stage's output never depends on the machine's speed).
pub fn generate_within(
    scene: &Scene,
    ctx: &HandContext,
    params: &LabelParams,
    rng: &mut impl Rng,
    deadline: Deadline,
) -> Result<(Vec<Grasp>, Stats), TimedOut> {
    let mut stats = Stats::default();
    let mut out = Vec::new();
    let plan: Vec<(Option<usize>, usize)> = match &params.contacts {
        None => vec![(None, params.examples)],
        Some(c) => c.quotas(params.examples).into_iter().map(|(k, n)| (Some(k), n)).collect(),
    };
    for (want, examples) in plan {
        let (mut made, mut tried, mut fruitless) = (0, 0, 0);
        while made < examples && tried < examples * params.attempts_per_example && fruitless < params.give_up_after {
            deadline.check()?;
            stats.attempts += 1;
            tried += 1;
            fruitless += 1;
            if let Some(example) = attempt(scene, ctx, params, want, rng, &mut stats) {
                stats.accepted += 1;
                stats.force_closure += u64::from(example.closure_forces.is_some());
                stats.count_contacts(example.contact_points.len(), 1);
                fruitless = 0;
                made += 1;
                out.push(example);
            }
        }
    }
    Ok((out, stats))
}

/// Where a fingertip's centre goes to touch cloud point `i`: its radius out along the normal.
pub(crate) fn target_centre(scene: &Scene, hand: &HandModel, tip: usize, i: usize) -> Point3<f64> {
    scene.points[i] - scene.normals[i] * hand.tips[tip].radius
}

/// Is any sample of `links` deeper than `tol` inside the object? The scan stops at the first
/// deep sample. The signed distance is 1-Lipschitz, so one query at the centre of a sphere
/// holding samples proves all of them clear when it is at least the radius minus `tol`: links
/// and then cells that are clear are passed over without a query per sample.
pub(crate) fn links_penetrate(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], links: &[usize], tol: f64) -> bool {
    links.iter().any(|&l| {
        let Some((c, r)) = hand.link_bounds[l] else { return false };
        let link_centre = world[l] * c;
        let link_sd = scene.signed_distance(&link_centre);
        if link_sd > r {
            return false;
        }
        hand.link_cells[l].iter().any(|cell| {
            let centre = world[l] * cell.centre;
            if link_sd - (centre - link_centre).norm() - cell.radius >= -tol {
                return false;
            }
            let cell_sd = scene.signed_distance(&centre);
            if cell_sd - cell.radius >= -tol {
                return false;
            }
            cell.points.iter().any(|p| {
                let p = world[l] * p;
                cell_sd - (p - centre).norm() < -tol && scene.signed_distance(&p) < -tol
            })
        })
    })
}

/// Depth of the deepest sample of `links` inside the object (0 when none is inside).
pub(crate) fn links_depth(scene: &Scene, hand: &HandModel, world: &[Isometry3<f64>], links: &[usize]) -> f64 {
    links
        .iter()
        .filter(|&&l| hand.link_bounds[l].is_some_and(|(c, r)| scene.signed_distance(&(world[l] * c)) <= r))
        .map(|&l| scene.penetration(hand.link_points[l].iter().map(|p| world[l] * p), 0.0))
        .fold(0.0, f64::max)
}

fn posed_points<'p>(hand: &'p HandModel, world: &'p [Isometry3<f64>], links: &'p [usize]) -> impl Iterator<Item = Point3<f64>> + 'p {
    links.iter().flat_map(move |&l| hand.link_points[l].iter().map(move |p| world[l] * p))
}

/// How far an idle finger may overlap the object (m): nothing, up to rounding.
const IDLE_CLEARANCE: f64 = 1e-5;

/// Where an idle finger group goes: its rest values, else opened towards its lower or its upper
/// limits (25, 50, 75 and 100 % of the way), the first that keeps every link of the group out of
/// the object and out of every other link. `None` when none does.
pub(crate) fn idle_configuration(
    scene: &Scene,
    hand: &HandModel,
    ctx: &HandContext,
    g: usize,
    palm_pose: &Isometry3<f64>,
    q: &[f64],
    tol: f64,
) -> Option<Vec<f64>> {
    let group = &hand.groups[g];
    let mut tries = vec![hand.rest.clone()];
    for t in [0.25, 0.5, 0.75, 1.0] {
        for limit in [0, 1] {
            let mut qi = hand.rest.clone();
            for &v in &group.vars {
                let var = &hand.kin.variables[v];
                let end = if limit == 0 { var.lower } else { var.upper };
                qi[v] = hand.rest[v] + t * (end - hand.rest[v]);
            }
            tries.push(qi);
        }
    }
    tries.into_iter().find_map(|candidate| {
        let mut qi = q.to_vec();
        for &v in &group.vars {
            qi[v] = candidate[v];
        }
        idle_clear(scene, hand, ctx, g, palm_pose, &qi, tol).then_some(qi)
    })
}

/// Does idle group `g` touch nothing at this palm pose and these joints: no collision sample
/// inside the object, no exact overlap with it, no link pair overlap beyond `tol`?
pub(crate) fn idle_clear(
    scene: &Scene,
    hand: &HandModel,
    ctx: &HandContext,
    g: usize,
    palm_pose: &Isometry3<f64>,
    q: &[f64],
    tol: f64,
) -> bool {
    let links = &ctx.group_links[g];
    let local = hand.poses(q);
    let world: Vec<Isometry3<f64>> = local.iter().map(|p| palm_pose * p).collect();
    !links_penetrate(scene, hand, &world, links, 0.0)
        && !exact::penetrates(scene, hand, &world, links, IDLE_CLEARANCE)
        && !hand.exact.collides(&local, Some(&ctx.group_moves[g]), tol)
}

/// The targets a workspace sample of group `g` offers at this palm pose: each of its tips
/// whose nearest free surface point it can touch within reach, from outside the tangent plane
/// (a tip starting inside would drag its finger through the object on the way out) and, for a
/// flat pad, facing it within the pad's cone.
fn reachable_targets(
    scene: &Scene,
    hand: &HandModel,
    params: &LabelParams,
    g: usize,
    sample: &workspace::Sample,
    palm_pose: &Isometry3<f64>,
    contacts: &[Contact],
) -> Vec<TipTarget> {
    let mut targets = Vec::new();
    for (slot, &tip) in hand.groups[g].tips.iter().enumerate() {
        let centre = palm_pose * sample.tips[slot];
        let Some((i, _)) = scene.nearest_point(&centre) else { continue };
        if contacts.iter().any(|c| c.point == i) || !scene.can_touch(i) {
            continue;
        }
        let target = scene.points[i] - scene.normals[i] * hand.tips[tip].radius;
        let outside = (centre - scene.points[i]).dot(&scene.normals[i]) < 0.0;
        let facing = match (sample.pads[slot], hand.tips[tip].pad) {
            (Some(pad), Some((_, cos_cone))) => (palm_pose.rotation * pad).dot(&scene.normals[i]) >= cos_cone,
            _ => true,
        };
        if outside && facing && (target - centre).norm() <= params.reach {
            targets.push((tip, i, target));
        }
    }
    targets
}

/// Links on the chain of a fingertip without a contact in a group with one (idle groups were
/// judged whole already), and on no contacting tip's chain.
fn idle_finger_links(ctx: &HandContext, contacts: &[Contact]) -> Vec<usize> {
    let touching = |l: &usize| contacts.iter().any(|c| ctx.tip_chains[c.tip].contains(l));
    let has_contact = |t: &usize| contacts.iter().any(|c| c.tip == *t);
    let partial: Vec<usize> =
        ctx.hand.groups.iter().filter(|g| g.tips.iter().any(has_contact)).flat_map(|g| g.tips.iter().copied()).collect();
    let mut links: Vec<usize> =
        partial.into_iter().filter(|t| !has_contact(t)).flat_map(|t| ctx.tip_chains[t].iter().copied()).filter(|l| !touching(l)).collect();
    links.sort_unstable();
    links.dedup();
    links
}

/// A fingertip aimed at a cloud point: (tip, point index, where the tip's centre goes).
pub(crate) type TipTarget = (usize, usize, Point3<f64>);

/// One palm pose and its fingers; `want` asks for exactly that many contacts.
fn attempt(
    scene: &Scene,
    ctx: &HandContext,
    params: &LabelParams,
    want: Option<usize>,
    rng: &mut impl Rng,
    stats: &mut Stats,
) -> Option<Grasp> {
    let hand = ctx.hand;
    let tol = params.penetration_tolerance;

    // 1. Palm pose facing a random surface point.
    let start = palm_start(scene, ctx, params, rng);
    let mut partial = Partial { palm_pose: start.pose, q: hand.rest.clone(), contacts: Vec::new() };
    if links_penetrate(scene, hand, &world_of(hand, &partial.palm_pose, &partial.q), &ctx.palm_links, tol) {
        stats.palm_collision += 1;
        return None;
    }

    // 2. Each finger group, in random order: reach for nearby surface points, else stay idle.
    let mut order: Vec<usize> = (0..hand.groups.len()).collect();
    order.shuffle(rng);
    let mut idle: Vec<usize> = Vec::new();
    for &g in &order {
        let forced = start.forced.as_ref().filter(|f| f.0 == g).map(|(_, k, targets)| (*k, targets.clone()));
        if reach(scene, ctx, params, want, g, forced, &mut partial, stats, rng) {
            continue;
        }
        // Idle: the finger rests, else opens along its limits (towards each limit in turn, a
        // quarter of the way at a time), and must then touch nothing: not the object, not
        // the palm, not another finger.
        match idle_configuration(scene, hand, ctx, g, &partial.palm_pose, &partial.q, tol) {
            Some(qi) => partial.q = qi,
            None => {
                stats.idle_finger_penetration += 1;
                return None;
            }
        }
        idle.push(g);
    }
    // A later finger may have shifted the palm: idle fingers must still touch nothing there.
    for &g in &idle {
        if !idle_clear(scene, hand, ctx, g, &partial.palm_pose, &partial.q, tol) {
            match idle_configuration(scene, hand, ctx, g, &partial.palm_pose, &partial.q, tol) {
                Some(qi) => partial.q = qi,
                None => {
                    stats.idle_finger_penetration += 1;
                    return None;
                }
            }
        }
    }

    // 3. The whole hand, judged on the exact geometry.
    let (world, penetration) = judge(scene, ctx, params, want, &partial, stats)?;
    let Partial { palm_pose, q, mut contacts } = partial;
    contacts.sort_by_key(|c| c.tip);
    label(scene, hand, params, palm_pose, q, &world, &contacts, penetration, stats, rng)
}

/// Where an attempt starts: a palm pose and, with pad sampling, the finger group, workspace
/// sample and targets that pose was chosen for.
struct PalmStart {
    pose: Isometry3<f64>,
    forced: Option<(usize, usize, Vec<TipTarget>)>,
}

/// Step 1 of an attempt: a palm pose facing a random surface point (with approach sampling,
/// backed off along the normal; with pad sampling, a pad on the point and the other pad aimed
/// where the closing axis leaves the object).
fn palm_start(scene: &Scene, ctx: &HandContext, params: &LabelParams, rng: &mut impl Rng) -> PalmStart {
    let hand = ctx.hand;
    let s = match &scene.contactable {
        Some(ids) => ids[rng.random_range(0..ids.len())],
        None => rng.random_range(0..scene.points.len()),
    };
    let into = palm::jitter(&Unit::new_normalize(scene.normals[s]), params.approach_jitter_deg.to_radians(), rng);
    let roll = rng.random_range(0.0..std::f64::consts::TAU);
    // Pad sampling already knows which configuration and targets its finger group gets.
    let mut forced: Option<(usize, usize, Vec<TipTarget>)> = None;
    let pose = match hand.palm_sampling {
        PalmSampling::Approach => {
            let back = rng.random_range(hand.backoff[0]..=hand.backoff[1]);
            palm::facing(&hand.approach, &into, roll, scene.points[s] - scene.normals[s] * back)
        }
        PalmSampling::Pad => {
            // Put a pad on the point, pushing along its normal: a gripper's closing axis then
            // runs through the object, and the other pad is aimed at where that axis leaves it.
            let g = rng.random_range(0..hand.groups.len());
            let group = &hand.groups[g];
            let slot = rng.random_range(0..group.tips.len());
            let samples = &ctx.workspace.groups[g];
            let far = scene.exit_point(&scene.points[s], &scene.normals[s]).and_then(|p| scene.nearest_point(&p)).filter(|&(i, _)| i != s);
            let k = match (far, group.tips.len()) {
                (Some((i, _)), 2) => {
                    // The opening that fits: tip centres as far apart as the two targets.
                    let other = group.tips[1 - slot];
                    let want = (target_centre(scene, hand, group.tips[slot], s) - target_centre(scene, hand, other, i)).norm();
                    let gap = |k: usize| ((samples[k].tips[0] - samples[k].tips[1]).norm() - want).abs();
                    (0..samples.len()).min_by(|&a, &b| gap(a).total_cmp(&gap(b))).unwrap()
                }
                _ => rng.random_range(0..samples.len()),
            };
            let sample = &samples[k];
            // A flat pad tilted on the surface digs its edge in: no jitter here.
            let into = Unit::new_normalize(scene.normals[s]);
            let Some(pad) = sample.pads[slot] else { unreachable!("pad sampling needs pads on every tip (checked by the hand config)") };
            // Roll so the approach axis points roughly at the centre of mass (within 60 deg):
            // the palm then stays outside, behind the fingers.
            let base = palm::facing(&Unit::new_normalize(pad), &into, 0.0, Point3::origin()).rotation;
            let towards = -scene.points[s].coords;
            let d = towards - into.into_inner() * towards.dot(&into);
            let a = base * hand.approach.into_inner();
            let aim = if d.norm() > 1e-9 { a.cross(&d).dot(&into).atan2(a.dot(&d)) } else { roll };
            let spread = std::f64::consts::FRAC_PI_3;
            let rotation = nalgebra::UnitQuaternion::from_axis_angle(&into, aim + rng.random_range(-spread..=spread)) * base;
            let tip = rotation * sample.tips[slot];
            let mut targets = vec![(group.tips[slot], s, target_centre(scene, hand, group.tips[slot], s))];
            if let (Some((i, _)), 2) = (far, group.tips.len()) {
                targets.push((group.tips[1 - slot], i, target_centre(scene, hand, group.tips[1 - slot], i)));
            }
            forced = Some((g, k, targets));
            Isometry3::from_parts(nalgebra::Translation3::from(scene.points[s] - tip), rotation)
        }
    };
    PalmStart { pose, forced }
}

/// Where an attempt stands: the palm pose (fingers may shift it), the joint values and the
/// contacts made so far.
pub(crate) struct Partial {
    pub(crate) palm_pose: Isometry3<f64>,
    pub(crate) q: Vec<f64>,
    pub(crate) contacts: Vec<Contact>,
}

/// Every link's world pose with the palm at `pose`.
pub(crate) fn world_of(hand: &HandModel, pose: &Isometry3<f64>, q: &[f64]) -> Vec<Isometry3<f64>> {
    hand.poses(q).into_iter().map(|p| pose * p).collect()
}

/// Step 2 for finger group `g`: tries its candidate configurations (`forced` first) until IK
/// reaches targets with no penetration and no self-collision, then adds its contacts to
/// `partial`. False when none works (the finger then stays idle).
#[allow(clippy::too_many_arguments)]
fn reach(
    scene: &Scene,
    ctx: &HandContext,
    params: &LabelParams,
    want: Option<usize>,
    g: usize,
    forced: Option<(usize, Vec<TipTarget>)>,
    partial: &mut Partial,
    stats: &mut Stats,
    rng: &mut impl Rng,
) -> bool {
    let hand = ctx.hand;
    let group = &hand.groups[g];
    // Candidate configurations, in random order and found as needed: some tip within
    // reach of touching a free surface point (a forced one first).
    let mut order: Vec<usize> = (0..ctx.workspace.groups[g].len()).collect();
    order.shuffle(rng);
    let mut forced_here = forced;
    let mut next = order.iter();
    let mut tried = 0;
    while tried < params.candidates_per_group {
        let (k, targets) = match forced_here.take() {
            Some(c) => c,
            None => {
                let Some(&k) = next.next() else { break };
                let targets = reachable_targets(scene, hand, params, g, &ctx.workspace.groups[g][k], &partial.palm_pose, &partial.contacts);
                if targets.is_empty() {
                    continue;
                }
                (k, targets)
            }
        };
        // With a wanted count, a finger whose contacts would go past it stays idle.
        if want.is_some_and(|want| partial.contacts.len() + targets.len() > want) {
            continue;
        }
        let mut q0 = partial.q.clone();
        for &v in &group.vars {
            q0[v] = ctx.workspace.groups[g][k].q[v];
        }
        // A start whose finger already lies inside the object would end there too (IK
        // only closes the last centimetres): skip it if a link sphere centre is inside.
        if group_starts_inside(scene, ctx, g, &world_of(hand, &partial.palm_pose, &q0)) {
            continue;
        }
        tried += 1;
        if seat_group(scene, ctx, params, g, &targets, q0, true, partial, stats, rng) {
            return true;
        }
    }
    false
}

/// Does a collision sphere of finger group `g` have its centre inside the object, with the hand's
/// links at `world`? Such a start ends inside too (IK only closes the last centimetres); the
/// generator and the refinement's seats skip it.
pub(crate) fn group_starts_inside(scene: &Scene, ctx: &HandContext, g: usize, world: &[Isometry3<f64>]) -> bool {
    ctx.group_spheres[g].iter().any(|&si| {
        let sp = &ctx.hand.spheres[si];
        scene.signed_distance(&(world[sp.link] * sp.center)) < 0.0
    })
}

/// IK of finger group `g` from `q0` (the other groups' values as in `partial`) onto `targets`;
/// the first group placed may also shift the palm when `may_shift`. Accepted when every target is reached, the
/// group's links (and a shifted palm) keep out of the object and no link pair outside the
/// allowed-collision matrix overlaps; then `partial` takes the pose, the joints and the
/// contacts. The label generator and the refinement's seats (`refine::seat`) place fingers through this one function.
#[allow(clippy::too_many_arguments)]
pub(crate) fn seat_group(
    scene: &Scene,
    ctx: &HandContext,
    params: &LabelParams,
    g: usize,
    targets: &[TipTarget],
    q0: Vec<f64>,
    may_shift: bool,
    partial: &mut Partial,
    stats: &mut Stats,
    rng: &mut impl Rng,
) -> bool {
    let (hand, tol) = (ctx.hand, params.penetration_tolerance);
    let group = &hand.groups[g];
    let links = &ctx.group_links[g];
    let inverse = partial.palm_pose.inverse();
    let local: Vec<ik::Target> =
        targets.iter().map(|&(tip, i, t)| ik::Target { tip, point: inverse * t, normal: Some(inverse * scene.normals[i]) }).collect();
    let shift_limit = if partial.contacts.is_empty() && may_shift { params.palm_shift } else { 0.0 };
    let sol = ik::solve_with_shift(hand, &group.vars, &local, &q0, shift_limit, &params.ik, rng);
    stats.ik_calls += 1;
    stats.ik_iterations += sol.iterations as u64;
    if !sol.reached {
        return false;
    }
    stats.ik_reached += 1;
    let pose = partial.palm_pose * nalgebra::Translation3::from(sol.shift);
    let world = world_of(hand, &pose, &sol.q);
    if links_penetrate(scene, hand, &world, links, tol) {
        stats.finger_penetration += 1;
        return false;
    }
    if sol.shift != Vector3::zeros() && links_penetrate(scene, hand, &world, &ctx.palm_links, tol) {
        stats.palm_collision += 1;
        return false;
    }
    // Fingers must not cross the palm, the ones already placed (or resting), or
    // themselves: exact link geometry, every pair outside the allowed-collision matrix.
    let local = hand.poses(&sol.q);
    if hand.exact.collides(&local, Some(&ctx.group_moves[g]), tol) {
        stats.self_collision += 1;
        return false;
    }
    partial.palm_pose = pose;
    partial.q = sol.q;
    partial.contacts.extend(targets.iter().map(|&(tip, point, _)| Contact { tip, point }));
    true
}

/// Step 3: the finished hand as a whole. Enough contacts, no self-collision, idle jaws touching
/// nothing, and the judge (exact geometry both ways) within the tolerance. Returns the link
/// poses and the penetration depth.
pub(crate) fn judge(
    scene: &Scene,
    ctx: &HandContext,
    params: &LabelParams,
    want: Option<usize>,
    partial: &Partial,
    stats: &mut Stats,
) -> Option<(Vec<Isometry3<f64>>, f64)> {
    let (hand, tol) = (ctx.hand, params.penetration_tolerance);
    let enough = match want {
        Some(want) => partial.contacts.len() == want,
        None => partial.contacts.len() >= params.min_contacts.max(1),
    };
    if !enough {
        stats.too_few_contacts += 1;
        return None;
    }
    let local_poses = hand.poses(&partial.q);
    if hand.exact.collides(&local_poses, None, tol) {
        stats.self_collision += 1;
        return None;
    }
    let world = world_of(hand, &partial.palm_pose, &partial.q);
    // A finger without a contact in a group that has one (a gripper's second jaw) touches
    // nothing either: the links on its chain and on no contact's chain.
    let idle_links = idle_finger_links(ctx, &partial.contacts);
    if !idle_links.is_empty() && links_penetrate(scene, hand, &world, &idle_links, 0.0)
        || exact::penetrates(scene, hand, &world, &idle_links, IDLE_CLEARANCE)
    {
        stats.idle_finger_penetration += 1;
        return None;
    }
    let all_links: Vec<usize> = (0..hand.kin.links.len()).collect();
    // The judge: exact geometry both ways (the samples above only pre-filtered).
    let sampled = links_depth(scene, hand, &world, &all_links);
    let penetration =
        if params.sampled_judge_only { sampled } else { sampled.max(exact::depth_up_to(scene, hand, &world, &all_links, tol)) };
    if penetration > tol {
        stats.finger_penetration += 1;
        return None;
    }
    Some((world, penetration))
}

#[allow(clippy::too_many_arguments)]
fn label(
    scene: &Scene,
    hand: &HandModel,
    params: &LabelParams,
    palm_pose: Isometry3<f64>,
    q: Vec<f64>,
    world: &[Isometry3<f64>],
    contacts: &[Contact],
    penetration: f64,
    stats: &mut Stats,
    rng: &mut impl Rng,
) -> Option<Grasp> {
    let mu = rng.random_range(params.friction[0]..=params.friction[1]);
    let com = Point3::origin();
    let mut wrench = Vector6::zeros();
    let mut forces = Vec::new();
    let mut fingertip_points = Vec::new();
    for c in contacts {
        let p = scene.points[c.point];
        let n = scene.normals[c.point];
        let f = sample_in_cone(&n, mu, params.normal_force, rng);
        wrench += contact_wrench(&p, &f, &com);
        forces.push(f);
        let tip = &hand.tips[c.tip];
        let centre = world[tip.link] * tip.offset;
        let towards = p - centre;
        let on_tip = if towards.norm() > 1e-12 { centre + towards.normalize() * tip.radius } else { centre };
        fingertip_points.push(on_tip);
    }
    // The horizon: the recipe's dt, shortened so no cloud point moves more than `max_motion`
    // (displacements grow with dt^2). A short push keeps the rigid motion model (a constant
    // wrench from rest) close to what a simulator does with it.
    let reach = scene.points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
    let bound = |t: &Vector3<f64>, r: &Vector3<f64>| t.norm() + r.norm() * reach;
    let unit = motion_from_wrench(&wrench, scene.mass, &scene.inertia, 1.0);
    let mut dt = params.dt;
    let joint_unit = scene.joint.as_ref().map(|(j, inertia)| {
        let projection = articulated::projection(j);
        let effort: f64 = projection.iter().zip(wrench.iter()).map(|(a, b)| a * b).sum();
        let (t, r) = articulated::part_motion(j, articulated::displacement(effort, *inertia, 1.0));
        (projection, effort, *inertia, bound(&t, &r))
    });
    let unit_bound = joint_unit.as_ref().map_or(bound(&unit.translation, &unit.rotation), |j| j.3);
    if unit_bound * dt * dt > params.max_motion {
        dt = (params.max_motion / unit_bound).sqrt();
    }
    let mut motion = motion_from_wrench(&wrench, scene.mass, &scene.inertia, dt);
    if joint_unit.is_none() {
        // The motion model keeps the inertia fixed while the body turns; a lopsided body that
        // turns far enough leaves it within the horizon, and the label would fail the physics
        // check every reader can run (rapier, `validate`). Such a label gets half the horizon
        // (its motion a quarter, the model's error about a sixteenth) until the check passes,
        // at most `HORIZON_HALVINGS` times; else it is not made.
        let contact_points: Vec<Point3<f64>> = contacts.iter().map(|c| scene.points[c.point]).collect();
        let mut halvings = 0;
        loop {
            let target: Vec<Point3<f64>> = scene.points.iter().map(|p| motion.apply(p)).collect();
            let check = crate::refine::physics::check(
                &scene.points,
                &target,
                scene.mass,
                &scene.inertia,
                &contact_points,
                &forces,
                dt,
                crate::refine::physics::SUCCESS_STEPS,
                PHYSICS_MARGIN * crate::refine::physics::SUCCESS_TOLERANCE,
            );
            if check.success {
                break;
            }
            if halvings == HORIZON_HALVINGS {
                stats.physics_rejected += 1;
                return None;
            }
            halvings += 1;
            dt /= 2.0;
            motion = motion_from_wrench(&wrench, scene.mass, &scene.inertia, dt);
        }
    }
    let joint = joint_unit.map(|(projection, effort, inertia, _)| {
        let displacement = articulated::displacement(effort, inertia, dt);
        let (t, r) = articulated::part_motion(&scene.joint.as_ref().unwrap().0, displacement);
        motion = forces::Motion { translation: t, rotation: r };
        JointLabel { projection, effort, displacement }
    });
    let ids: Vec<usize> = contacts.iter().map(|c| c.point).collect();
    let norm = wrench.norm();
    let v3 = |v: &Vector3<f64>| [v.x, v.y, v.z];
    let p3 = |p: &Point3<f64>| [p.x, p.y, p.z];
    let t = palm_pose.translation.vector;
    let r = palm_pose.rotation.coords; // (i, j, k, w)
    Some(Grasp {
        palm_pose: [t.x, t.y, t.z, r[0], r[1], r[2], r[3]],
        joint_pos: q,
        contact_ids: ids.iter().map(|&i| i as u32).collect(),
        fingertip_ids: contacts.iter().map(|c| c.tip as u32).collect(),
        contact_points: ids.iter().map(|&i| p3(&scene.points[i])).collect(),
        contact_normals: ids.iter().map(|&i| v3(&scene.normals[i])).collect(),
        fingertip_points: fingertip_points.iter().map(p3).collect(),
        forces: forces.iter().map(v3).collect(),
        friction: mu,
        wrench: wrench.into(),
        target_wrench: if norm > 0.0 { (wrench / norm).into() } else { [0.0; 6] },
        dt,
        translation: v3(&motion.translation),
        rotation: v3(&motion.rotation),
        all_regions: rng.random_bool(0.5),
        closure_forces: if joint.is_none() {
            let pts: Vec<Point3<f64>> = ids.iter().map(|&i| scene.points[i]).collect();
            let nrm: Vec<Vector3<f64>> = ids.iter().map(|&i| scene.normals[i]).collect();
            closure::force_closure(&pts, &nrm, mu, &com).map(|c| c.forces.iter().map(v3).collect())
        } else {
            None
        },
        joint,
        penetration,
    })
}
