//! Rigid contact labels for one object at one scale and one hand (ManiFM's recipe, DESIGN.md
//! section 2): palm poses facing the object, fingertip IK to nearby surface points, rejection of
//! penetrating and self-colliding hands, friction-cone forces, the wrench they sum to, the
//! motion that wrench produces, and the heatmaps a network learns from.

pub mod forces;
pub mod heatmap;
pub mod palm;
pub mod scene;
pub mod workspace;

use crate::hand::ik::{self, IkParams};
use crate::hand::HandModel;
use forces::{contact_wrench, motion_from_wrench, sample_in_cone};
use nalgebra::{Isometry3, Point3, Unit, Vector3, Vector6};
use rand::seq::SliceRandom;
use rand::Rng;
use scene::Scene;
use serde::{Deserialize, Serialize};
use workspace::Workspace;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelParams {
    /// Examples per (object, scale, hand).
    pub examples: usize,
    /// Palm poses tried per wanted example before giving up on the rest.
    pub attempts_per_example: usize,
    /// Friction coefficient range, one draw per example.
    pub friction: [f64; 2],
    /// Normal force range (N), one draw per contact.
    pub normal_force: [f64; 2],
    /// Largest angle between the palm's approach axis and the surface normal (degrees).
    pub approach_jitter_deg: f64,
    pub min_contacts: usize,
    /// A fingertip configuration is a candidate when its tip is this close to touching (m).
    pub reach: f64,
    /// Random configurations per finger group used to find candidates.
    pub workspace_samples: usize,
    /// IK attempts (from different candidates) per finger group and palm pose.
    pub candidates_per_group: usize,
    /// Hands deeper than this inside the object are rejected (m).
    pub penetration_tolerance: f64,
    /// Horizon of the target motion (s).
    pub dt: f64,
    pub ik: IkParams,
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            examples: 8,
            attempts_per_example: 40,
            friction: [0.3, 1.0],
            normal_force: [0.1, 1.0],
            approach_jitter_deg: 30.0,
            min_contacts: 1,
            reach: 0.02,
            workspace_samples: 256,
            candidates_per_group: 3,
            penetration_tolerance: 8e-4,
            dt: 0.1,
            ik: IkParams::default(),
        }
    }
}

/// One labelled grasp. Object frame: the object's centre of mass at the origin, metres.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Example {
    /// Palm frame in the object frame: x, y, z, qx, qy, qz, qw.
    pub palm_pose: [f64; 7],
    pub joint_pos: Vec<f64>,
    /// Per contact: cloud index of the contact point and the fingertip touching it.
    pub contact_ids: Vec<u32>,
    pub fingertip_ids: Vec<u32>,
    pub contact_points: Vec<[f64; 3]>,
    /// Inward unit normals at the contacts.
    pub contact_normals: Vec<[f64; 3]>,
    /// Point of each fingertip's contact sphere nearest its contact point.
    pub fingertip_points: Vec<[f64; 3]>,
    pub forces: Vec<[f64; 3]>,
    pub friction: f64,
    /// Sum over contacts of [f; p x f] about the centre of mass.
    pub wrench: [f64; 6],
    /// `wrench / |wrench|`.
    pub target_wrench: [f64; 6],
    pub dt: f64,
    /// Rigid motion over `dt`: translation and rotation vector (axis * angle).
    pub translation: [f64; 3],
    pub rotation: [f64; 3],
    /// Per cloud point: where the motion takes it, minus where it is.
    pub target_motion: Vec<[f32; 3]>,
    pub heatmap: Vec<f32>,
    pub force_map: Vec<[f32; 3]>,
    pub region_mask: Vec<u8>,
    /// The hand's collision samples at the grasp, object frame.
    pub hand_points: Vec<[f32; 3]>,
    /// Deepest hand sample inside the object (m, 0 when none).
    pub penetration: f64,
}

/// Why palm poses were rejected, and how IK fared.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Stats {
    pub attempts: u64,
    pub accepted: u64,
    pub palm_collision: u64,
    pub finger_penetration: u64,
    pub idle_finger_penetration: u64,
    pub self_collision: u64,
    pub too_few_contacts: u64,
    pub ik_calls: u64,
    pub ik_reached: u64,
    pub ik_iterations: u64,
}

impl Stats {
    pub fn add(&mut self, o: &Stats) {
        self.attempts += o.attempts;
        self.accepted += o.accepted;
        self.palm_collision += o.palm_collision;
        self.finger_penetration += o.finger_penetration;
        self.idle_finger_penetration += o.idle_finger_penetration;
        self.self_collision += o.self_collision;
        self.too_few_contacts += o.too_few_contacts;
        self.ik_calls += o.ik_calls;
        self.ik_reached += o.ik_reached;
        self.ik_iterations += o.ik_iterations;
    }

    pub fn rejections(&self) -> [(&'static str, u64); 5] {
        [
            ("palm_collision", self.palm_collision),
            ("finger_penetration", self.finger_penetration),
            ("idle_finger_penetration", self.idle_finger_penetration),
            ("self_collision", self.self_collision),
            ("too_few_contacts", self.too_few_contacts),
        ]
    }
}

/// The hand data label generation needs besides the model: reachable configurations and which
/// links each finger group moves.
pub struct HandContext<'a> {
    pub hand: &'a HandModel,
    pub workspace: Workspace,
    group_links: Vec<Vec<usize>>,
    palm_links: Vec<usize>,
}

impl<'a> HandContext<'a> {
    pub fn new(hand: &'a HandModel, params: &LabelParams, seed_value: u64) -> HandContext<'a> {
        let link_vars: Vec<Vec<usize>> = (0..hand.kin.links.len()).map(|l| hand.kin.variables_of(l)).collect();
        let group_links = hand.groups.iter().map(|g| (0..link_vars.len()).filter(|&l| link_vars[l].iter().any(|v| g.vars.contains(v))).collect()).collect();
        let palm_links = (0..link_vars.len()).filter(|&l| link_vars[l].is_empty()).collect();
        HandContext { hand, workspace: Workspace::new(hand, params.workspace_samples, seed_value), group_links, palm_links }
    }
}

struct Contact {
    tip: usize,
    point: usize,
}

/// Generate up to `params.examples` labels. Deterministic for a given `rng` state.
pub fn generate(scene: &Scene, ctx: &HandContext, params: &LabelParams, rng: &mut impl Rng) -> (Vec<Example>, Stats) {
    let mut stats = Stats::default();
    let mut out = Vec::new();
    let max_attempts = params.examples * params.attempts_per_example;
    while out.len() < params.examples && (stats.attempts as usize) < max_attempts {
        stats.attempts += 1;
        if let Some(example) = attempt(scene, ctx, params, rng, &mut stats) {
            stats.accepted += 1;
            out.push(example);
        }
    }
    (out, stats)
}

fn posed_points<'p>(hand: &'p HandModel, world: &'p [Isometry3<f64>], links: &'p [usize]) -> impl Iterator<Item = Point3<f64>> + 'p {
    links.iter().flat_map(move |&l| hand.link_points[l].iter().map(move |p| world[l] * p))
}

fn attempt(scene: &Scene, ctx: &HandContext, params: &LabelParams, rng: &mut impl Rng, stats: &mut Stats) -> Option<Example> {
    let hand = ctx.hand;
    let tol = params.penetration_tolerance;
    let margin = 0.0;

    // 1. Palm pose facing a random surface point.
    let s = rng.random_range(0..scene.points.len());
    let into = palm::jitter(&Unit::new_normalize(scene.normals[s]), params.approach_jitter_deg.to_radians(), rng);
    let back = rng.random_range(hand.backoff[0]..=hand.backoff[1]);
    let origin = scene.points[s] - scene.normals[s] * back;
    let palm_pose = palm::facing(&hand.approach, &into, rng.random_range(0.0..std::f64::consts::TAU), origin);
    let world_of = |q: &[f64]| -> Vec<Isometry3<f64>> { hand.poses(q).into_iter().map(|p| palm_pose * p).collect() };
    let mut q = hand.rest.clone();
    if scene.penetration(posed_points(hand, &world_of(&q), &ctx.palm_links), margin) > tol {
        stats.palm_collision += 1;
        return None;
    }

    // 2. Each finger group, in random order: reach for nearby surface points, else stay idle.
    let inverse = palm_pose.inverse();
    let mut contacts: Vec<Contact> = Vec::new();
    let mut order: Vec<usize> = (0..hand.groups.len()).collect();
    order.shuffle(rng);
    for &g in &order {
        let group = &hand.groups[g];
        let links = &ctx.group_links[g];
        // Candidate configurations: some tip within reach of touching a free surface point.
        let mut candidates: Vec<(usize, Vec<(usize, usize, Point3<f64>)>)> = Vec::new();
        for (k, sample) in ctx.workspace.groups[g].iter().enumerate() {
            let mut targets = Vec::new();
            for (slot, &tip) in group.tips.iter().enumerate() {
                let centre = palm_pose * sample.tips[slot];
                let Some((i, _)) = scene.nearest_point(&centre) else { continue };
                if contacts.iter().any(|c| c.point == i) {
                    continue;
                }
                let target = scene.points[i] - scene.normals[i] * hand.tips[tip].radius;
                if (target - centre).norm() <= params.reach {
                    targets.push((tip, i, target));
                }
            }
            if !targets.is_empty() {
                candidates.push((k, targets));
            }
        }
        candidates.shuffle(rng);
        let mut placed = false;
        for (k, targets) in candidates.iter().take(params.candidates_per_group) {
            let mut q0 = q.clone();
            for &v in &group.vars {
                q0[v] = ctx.workspace.groups[g][*k].q[v];
            }
            let local: Vec<(usize, Point3<f64>)> = targets.iter().map(|(tip, _, t)| (*tip, inverse * t)).collect();
            let sol = ik::solve(hand, &group.vars, &local, &q0, &params.ik, rng);
            stats.ik_calls += 1;
            stats.ik_iterations += sol.iterations as u64;
            if !sol.reached {
                continue;
            }
            stats.ik_reached += 1;
            if scene.penetration(posed_points(hand, &world_of(&sol.q), links), margin) > tol {
                stats.finger_penetration += 1;
                continue;
            }
            q = sol.q;
            contacts.extend(targets.iter().map(|&(tip, point, _)| Contact { tip, point }));
            placed = true;
            break;
        }
        if placed {
            continue;
        }
        // Idle: rest, else the first workspace configuration that keeps out of the object.
        let mut idle_ok = scene.penetration(posed_points(hand, &world_of(&q), links), margin) <= tol;
        if !idle_ok {
            let mut tries: Vec<usize> = (0..ctx.workspace.groups[g].len()).collect();
            tries.shuffle(rng);
            for &k in tries.iter().take(16) {
                let mut qi = q.clone();
                for &v in &group.vars {
                    qi[v] = ctx.workspace.groups[g][k].q[v];
                }
                if scene.penetration(posed_points(hand, &world_of(&qi), links), margin) <= tol {
                    q = qi;
                    idle_ok = true;
                    break;
                }
            }
        }
        if !idle_ok {
            stats.idle_finger_penetration += 1;
            return None;
        }
    }
    if contacts.len() < params.min_contacts.max(1) {
        stats.too_few_contacts += 1;
        return None;
    }
    let local_poses = hand.poses(&q);
    if hand.self_collides(&local_poses) {
        stats.self_collision += 1;
        return None;
    }
    let world = world_of(&q);
    let all_links: Vec<usize> = (0..hand.kin.links.len()).collect();
    let hand_points: Vec<Point3<f64>> = posed_points(hand, &world, &all_links).collect();
    let penetration = scene.penetration(hand_points.iter().copied(), margin);
    if penetration > tol {
        stats.finger_penetration += 1;
        return None;
    }
    contacts.sort_by_key(|c| c.tip);
    Some(label(scene, hand, params, palm_pose, q, &world, &contacts, hand_points, penetration, rng))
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
    hand_points: Vec<Point3<f64>>,
    penetration: f64,
    rng: &mut impl Rng,
) -> Example {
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
    let motion = motion_from_wrench(&wrench, scene.mass, &scene.inertia, params.dt);
    let ids: Vec<usize> = contacts.iter().map(|c| c.point).collect();
    let weights = heatmap::contact_weights(&scene.graph, &ids, scene.extent / 25.0);
    let n = scene.points.len();
    let all_regions = rng.random_bool(0.5);
    let held: Vec<u16> = ids.iter().map(|&i| scene.regions[i]).collect();
    let region_mask = scene.regions.iter().map(|r| u8::from(all_regions || held.contains(r))).collect();
    let norm = wrench.norm();
    let v3 = |v: &Vector3<f64>| [v.x, v.y, v.z];
    let p3 = |p: &Point3<f64>| [p.x, p.y, p.z];
    let t = palm_pose.translation.vector;
    let r = palm_pose.rotation.coords; // (i, j, k, w)
    Example {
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
        dt: params.dt,
        translation: v3(&motion.translation),
        rotation: v3(&motion.rotation),
        target_motion: scene.points.iter().map(|p| (motion.apply(p) - p).map(|c| c as f32).into()).collect(),
        heatmap: heatmap::heatmap(&weights, n),
        force_map: heatmap::force_map(&weights, &forces, n),
        region_mask,
        hand_points: hand_points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        penetration,
    }
}
