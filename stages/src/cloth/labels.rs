//! Contact labels for cloth (DESIGN.md §4, the paper's DiffCloth-like setup): a garment falls
//! flat onto the ground, then one or two of its points are grasped and moved — a random drag, or
//! a fold that carries keypoints of the outline (sleeves, hem corners) over a fold line — and
//! released; the cloth is tracked until it is at rest. The grasp points are the contact
//! heatmap, their motion the motion map, the displacement of the cloud the target.

use super::mesh::ClothMesh;
use super::sim::{ClothSim, Settings, Unstable};
use super::solver::Fabric;
use super::V3;
use crate::deadline::{Deadline, TimedOut};
use crate::params::{range, require, ParamError};
use crate::{seed, surface};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The cloth labels' settings (`[cloth.params]` in a recipe).
pub struct ClothParams {
    /// Examples per garment.
    pub examples: usize,
    /// Fabrics per garment; each falls flat once and is shared by its examples.
    pub materials: usize,
    /// DiffCloth's parameter ranges (DESIGN.md §4). Density and friction are drawn uniformly;
    /// stretch and bend log-uniformly when their lower bound is above 0 (uniformly otherwise).
    /// Bend is log-uniform because DiffCloth's own fabrics span 1e-5 to 1 and its stiff hat
    /// 120: drawn uniformly over [0, 120], nearly every garment would be cardboard that slides
    /// instead of folding.
    pub density: [f64; 2],
    /// Stretch stiffness range.
    pub stretch: [f64; 2],
    /// Bending stiffness range.
    pub bend: [f64; 2],
    /// Friction coefficient range (cloth against the ground).
    pub friction: [f64; 2],
    /// Share of examples that are folds (the rest are drags).
    pub fold_fraction: f64,
    /// Grasp points per example, drawn uniformly in this range.
    pub grasps: [usize; 2],
    /// Drag distance and lift as fractions of the garment size.
    pub drag_distance: [f64; 2],
    /// Lift of a fold's grasped points, a fraction of the garment size.
    pub lift: [f64; 2],
    /// Mean speed of the grasped points along their path (du/s); sets how long a motion takes.
    pub grasp_speed: [f64; 2],
    /// Height of the garment's lowest point above the ground when it is dropped (du).
    pub drop_height: f64,
    /// Longest fall before the examples (s): a fabric whose garment is still moving by then gets
    /// no examples (each is a failure saying so), since they would start from a moving garment.
    pub settle_time: f64,
    /// Longest time after the release (s). A 3D garment that a drag or fold left heaped or
    /// with a flap standing takes seconds to come down: on the shared garments (5 garments x 4
    /// examples, a fabric each) 13 of 20 were at rest within 3 s, 15 within 4.5 s at 20 % more
    /// CPU, 2 of 18 within the 1.5 s of before (with the rest then judged per step).
    pub release_time: f64,
    /// The cloth counts as at rest once its RMS speed is below this (du/s): the speed of the
    /// last step, or with `rest_window` > 0 the speed over that window (how far the vertices
    /// moved in it, mass-weighted RMS, divided by it).
    pub rest_speed: f64,
    /// The window of the rest test (s); 0 judges each step's speed. Over a window, vertices
    /// where layers touch and flicker by a fraction of the thickness from step to step (they
    /// do on layered garments) no longer count as motion; the garment's drift still does.
    pub rest_window: f64,
    /// Velocity damping after the release (1/s), replacing the simulator's own; 0 keeps it.
    /// It stands in for the air the simulation lacks: undamped, a heap or a standing flap keeps
    /// swinging on the elastic energy the motion stored in it (friction only acts where cloth
    /// touches the ground or itself). The grasp's own motion is not damped, so the motion
    /// labels are not; the target is where the garment then comes to rest. Much more damping
    /// slows the collapse itself: at 6/s 10 of the 20 examples above were at rest within 3 s,
    /// at 3/s 13.
    pub relax_damping: f64,
    /// Velocity damping while the garment falls flat before its examples (1/s), replacing the
    /// simulator's own; 0 keeps it. The fall only prepares the initial state, so damping it
    /// changes no label's motion. Undamped, a 3D garment collapsing onto the ground keeps
    /// bouncing and creeping for seconds (the real T-shirt: 3 of 6 fabrics still moving after
    /// 8 s); at 3/s all six lay still within 3.3 s. Much more damping slows the fall itself
    /// (at 10/s the fall's terminal speed is about 1 du/s and settles took twice as long).
    pub settle_damping: f64,
    /// Surface points tracked (the label cloud).
    pub points: usize,
    /// Width of the contact heatmap around a grasp point, as a fraction of the garment size.
    pub heat_radius: f64,
    /// The simulator's settings.
    pub settings: Settings,
}

impl Default for ClothParams {
    fn default() -> Self {
        ClothParams {
            examples: 100,
            materials: 10,
            density: [0.05, 0.52],
            stretch: [50.0, 3000.0],
            bend: [0.001, 120.0],
            friction: [0.0, 0.9],
            fold_fraction: 0.5,
            grasps: [1, 2],
            drag_distance: [0.1, 0.4],
            lift: [0.05, 0.2],
            grasp_speed: [2.0, 4.0],
            drop_height: 0.5,
            settle_time: 6.0,
            release_time: 3.0,
            rest_speed: 0.05,
            rest_window: 0.1,
            relax_damping: 3.0,
            settle_damping: 3.0,
            points: 2048,
            heat_radius: 0.03,
            settings: Settings::default(),
        }
    }
}

impl ClothParams {
    /// The settings before the rest work of issue 19: 1.5 s after the release, rest judged on
    /// each step's speed, the release undamped, self-contact pushes that launch layers apart.
    /// Kept for the benchmarks, which print today's cost and at-rest share next to this one.
    pub fn legacy() -> ClothParams {
        let defaults = ClothParams::default();
        ClothParams {
            release_time: 1.5,
            rest_window: 0.0,
            relax_damping: 0.0,
            settings: Settings { inelastic_self_contact: false, ..defaults.settings.clone() },
            ..defaults
        }
    }

    /// Checks ranges and settings; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        range("density", self.density, 1e-6)?;
        range("stretch", self.stretch, 1e-6)?;
        range("bend", self.bend, 0.0)?;
        range("friction", self.friction, 0.0)?;
        range("drag_distance", self.drag_distance, 0.0)?;
        range("lift", self.lift, 0.0)?;
        range("grasp_speed", self.grasp_speed, 1e-6)?;
        require(self.grasps[0] > 0 && self.grasps[0] <= self.grasps[1], "grasps", || {
            format!("must be an increasing range starting at 1 or more, got {:?}", self.grasps)
        })?;
        require((0.0..=1.0).contains(&self.fold_fraction), "fold_fraction", || format!("must be in [0, 1], got {}", self.fold_fraction))?;
        require(self.points > 0 && self.materials > 0, "", || "points and materials must be at least 1".into())?;
        let s = &self.settings;
        require(s.dt > 0.0 && s.dt <= 0.1 && s.iterations > 0 && s.thickness > 0.0 && s.tolerance > 0.0, "settings", || {
            format!(
                "need 0 < dt <= 0.1, iterations >= 1, thickness > 0, tolerance > 0 (got dt {}, iterations {}, thickness {})",
                s.dt, s.iterations, s.thickness
            )
        })?;
        require(self.settle_time > 0.0 && self.release_time >= 0.0 && self.rest_speed > 0.0 && self.heat_radius > 0.0, "", || {
            "settle_time, rest_speed and heat_radius must be positive, release_time >= 0".into()
        })?;
        // Finite and bounded: an infinite time would simulate forever.
        let bounded = |key: &str, v: f64, hi: f64| require(v <= hi, key, || format!("must be at most {hi}, got {v}"));
        bounded("settle_time", self.settle_time, 1000.0)?;
        bounded("release_time", self.release_time, 1000.0)?;
        bounded("rest_speed", self.rest_speed, 1e3)?;
        require((0.0..=10.0).contains(&self.rest_window), "rest_window", || format!("must be in [0, 10] s, got {}", self.rest_window))?;
        require((0.0..=1e3).contains(&self.relax_damping), "relax_damping", || {
            format!("must be in [0, 1000] 1/s, got {}", self.relax_damping)
        })?;
        require((0.0..=1e3).contains(&self.settle_damping), "settle_damping", || {
            format!("must be in [0, 1000] 1/s, got {}", self.settle_damping)
        })?;

        bounded("heat_radius", self.heat_radius, 1.0)?;
        bounded("drop_height", self.drop_height.abs(), 100.0)?;
        require(self.points <= 1_000_000 && self.examples <= 10_000, "", || {
            format!("need points <= 1e6 and examples <= 10000 (got {}, {})", self.points, self.examples)
        })?;
        require(s.iterations <= 10_000 && s.thickness <= 1.0 && s.tolerance <= 1.0, "settings", || {
            format!("need iterations <= 10000, thickness <= 1 du, tolerance <= 1 (got {}, {}, {})", s.iterations, s.thickness, s.tolerance)
        })?;
        require(s.gravity.iter().all(|g| g.is_finite()) && (0.0..=1e3).contains(&s.damping) && s.max_speed > 0.0, "settings", || {
            format!("need finite gravity, damping in [0, 1000], max_speed > 0 (got {:?}, {}, {})", s.gravity, s.damping, s.max_speed)
        })?;
        require(s.max_speed.is_finite() && s.collision_passes <= 100, "settings", || {
            format!("need a finite max_speed and collision_passes <= 100 (got {}, {})", s.max_speed, s.collision_passes)
        })
    }

    /// Seed of example `index` of a garment whose labels use `garment_seed`.
    pub fn example_seed(garment_seed: u64, index: usize) -> u64 {
        seed::derive(garment_seed, &["example", &index.to_string()])
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// What an example does to the garment.
pub enum Motion {
    /// Grasped points pulled along the ground.
    Drag,
    /// Grasped points lifted and laid over the rest of the garment.
    Fold,
}

impl Motion {
    /// The motion's name in shard records.
    pub fn name(&self) -> &'static str {
        match self {
            Motion::Drag => "drag",
            Motion::Fold => "fold",
        }
    }
}

/// A point fixed in the cloth: a triangle and barycentric weights.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurfacePoint {
    /// The triangle holding the point.
    pub triangle: u32,
    /// Barycentric weights of the point in that triangle.
    pub weights: [f64; 3],
}

/// The garment as the labels see it: its mesh and the tracked surface points.
#[derive(Clone, Debug)]
pub struct Garment {
    /// The garment's id.
    pub name: String,
    /// Its simulation mesh (du).
    pub mesh: ClothMesh,
    /// The tracked surface points (the label cloud).
    pub cloud: Vec<SurfacePoint>,
    /// Boundary vertices extreme in one of 16 directions of the laid-flat outline.
    pub keypoints: Vec<u32>,
    /// Longest horizontal side (du).
    pub size: f64,
}

impl Garment {
    /// A garment of `mesh` with `points` tracked surface points drawn with `seed_value`.
    pub fn new(name: &str, mesh: ClothMesh, points: usize, seed_value: u64) -> Garment {
        let cloud = sample_surface(&mesh, points, seed_value);
        let keypoints = outline_keypoints(&mesh);
        let (lo, hi) = bounds(&mesh.rest);
        Garment { name: name.to_string(), size: (hi.x - lo.x).max(hi.z - lo.z), mesh, cloud, keypoints }
    }

    pub(crate) fn cloud_at(&self, x: &[V3]) -> Vec<V3> {
        self.cloud
            .iter()
            .map(|p| {
                let t = self.mesh.triangles[p.triangle as usize];
                (0..3).map(|k| x[t[k] as usize] * p.weights[k]).sum()
            })
            .collect()
    }
}

fn bounds(points: &[V3]) -> (V3, V3) {
    points.iter().fold((V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.inf(p), hi.sup(p)))
}

/// Area-uniform samples on the rest mesh, thinned by farthest point sampling.
fn sample_surface(mesh: &ClothMesh, points: usize, seed_value: u64) -> Vec<SurfacePoint> {
    let mut rng = seed::rng(seed_value);
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in 0..mesh.triangles.len() {
        total += mesh.rest_area(t);
        cumulative.push(total);
    }
    let dense: Vec<SurfacePoint> = (0..points * 6)
        .map(|_| {
            let r = rng.random::<f64>() * total;
            let t = cumulative.partition_point(|&c| c < r).min(mesh.triangles.len() - 1);
            let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            SurfacePoint { triangle: t as u32, weights: [1.0 - u - v, u, v] }
        })
        .collect();
    let positions: Vec<[f64; 3]> = dense
        .iter()
        .map(|p| {
            let t = mesh.triangles[p.triangle as usize];
            let x: V3 = (0..3).map(|k| mesh.rest[t[k] as usize] * p.weights[k]).sum();
            [x.x, x.y, x.z]
        })
        .collect();
    surface::farthest_points(&positions, points).into_iter().map(|i| dense[i]).collect()
}

fn outline_keypoints(mesh: &ClothMesh) -> Vec<u32> {
    let boundary = mesh.boundary_vertices();
    let candidates: Vec<usize> = (0..mesh.rest.len()).filter(|&v| boundary[v]).collect();
    let pool = if candidates.is_empty() { (0..mesh.rest.len()).collect() } else { candidates };
    let mut keys: Vec<u32> = (0..16)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 16.0;
            let d = V3::new(a.cos(), 0.0, a.sin());
            *pool.iter().max_by(|&&i, &&j| mesh.rest[i].dot(&d).total_cmp(&mesh.rest[j].dot(&d)).then(j.cmp(&i))).unwrap() as u32
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys
}

/// One labeled example.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClothExample {
    /// Example number within the garment.
    pub index: u32,
    /// Drag or fold.
    pub motion: Motion,
    /// The fabric it was simulated with.
    pub fabric: Fabric,
    /// Cloud on the settled garment and at the end (du), point for point.
    pub initial: Vec<[f32; 3]>,
    /// The same points at the end of the example.
    pub target: Vec<[f32; 3]>,
    /// Grasped vertices, the cloud points nearest to them, and each grasp's total motion.
    pub grasp_vertices: Vec<u32>,
    /// For each grasped vertex, the nearest cloud point.
    pub grasp_points: Vec<u32>,
    /// Each grasped vertex's total motion (du).
    pub grasp_motion: Vec<[f32; 3]>,
    /// Contact heatmap over the cloud (1 at a grasp point, Gaussian falloff).
    pub heatmap: Vec<f32>,
    /// Per point: the motion of its nearest grasp, scaled by the heatmap.
    pub motion_map: Vec<[f32; 3]>,
    /// Simulation steps the example took.
    pub steps: u32,
    /// Simulated time of the example (s).
    pub duration: f64,
    /// Whether the cloth came to rest before the release horizon.
    pub at_rest: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
/// Every example of one garment, with the garment's size and the cost figures.
pub struct ClothLabels {
    /// Vertices of the simulation mesh.
    pub vertices: u32,
    /// Triangles of the simulation mesh.
    pub triangles: u32,
    /// Longest horizontal side of the garment laid flat (du).
    pub size: f64,
    /// The examples that finished.
    pub examples: Vec<ClothExample>,
    /// Examples that ended early, with the reason.
    pub failures: Vec<(u32, String)>,
    /// Vertex-steps simulated (cost figures).
    pub settle_vertex_steps: u64,
    /// Vertex-steps of the examples.
    pub example_vertex_steps: u64,
}

fn draw_fabric(params: &ClothParams, rng: &mut impl Rng) -> Fabric {
    let uniform = |rng: &mut dyn rand::RngCore, r: [f64; 2]| r[0] + (r[1] - r[0]) * rng.random::<f64>();
    let log_uniform = |rng: &mut dyn rand::RngCore, r: [f64; 2]| {
        if r[0] > 0.0 {
            (r[0].ln() + (r[1].ln() - r[0].ln()) * rng.random::<f64>()).exp()
        } else {
            r[0] + (r[1] - r[0]) * rng.random::<f64>()
        }
    };
    Fabric {
        density: uniform(rng, params.density),
        stretch: log_uniform(rng, params.stretch),
        bend: log_uniform(rng, params.bend),
        friction: uniform(rng, params.friction),
    }
}

fn rms_speed(sim: &ClothSim) -> f64 {
    let mass: f64 = sim.mass().iter().sum();
    (2.0 * sim.kinetic_energy() / mass.max(1e-30)).sqrt()
}

/// The rest test: the mass-weighted RMS speed over the last `window` seconds (the RMS speed of
/// the last step when the window is shorter than a step).
struct RestTest {
    /// Positions of the last steps, oldest first, `window / dt` of them.
    history: std::collections::VecDeque<Vec<V3>>,
    steps: usize,
    threshold: f64,
}

impl RestTest {
    fn new(params: &ClothParams) -> RestTest {
        let steps = (params.rest_window / params.settings.dt).round() as usize;
        RestTest { history: Default::default(), steps, threshold: params.rest_speed }
    }

    /// Whether the cloth is at rest after the step just taken.
    fn at_rest(&mut self, sim: &ClothSim) -> bool {
        if self.steps == 0 {
            return rms_speed(sim) < self.threshold;
        }
        if self.history.len() < self.steps {
            self.history.push_back(sim.x.clone());
            return false;
        }
        // The oldest positions are compared, then their buffer holds the newest.
        let mut old = self.history.pop_front().expect("history holds the window");
        let mass = sim.mass();
        let moved: f64 = sim.x.iter().zip(&old).zip(mass).map(|((a, b), m)| m * (a - b).norm_squared()).sum();
        let speed = (moved / mass.iter().sum::<f64>().max(1e-30)).sqrt() / (self.steps as f64 * sim.settings.dt);
        old.copy_from_slice(&sim.x);
        self.history.push_back(old);
        speed < self.threshold
    }
}

/// Why a cloth example could not be made: the simulation stopped early, in this phase.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{phase}: {source}")]
pub(crate) struct ClothError {
    /// `settling`, `<motion> example <i>` or `<motion> example <i> after release`.
    pub phase: String,
    pub source: Unstable,
}

/// Drops the garment flat: lifted `drop_height` above the ground, falling until at rest. A
/// garment still moving after `settle_time` is an error: its examples would start from a
/// snapshot of a moving garment (their initial cloud not where the cloth lies).
fn settle(garment: &Garment, params: &ClothParams, fabric: Fabric) -> Result<(Vec<V3>, u64), ClothError> {
    let (lo, _) = bounds(&garment.mesh.rest);
    let ground = params.settings.ground.map(|g| g.offset).unwrap_or(0.0);
    let lift = V3::new(0.0, ground + params.drop_height - lo.y, 0.0);
    let start = garment.mesh.rest.iter().map(|p| p + lift).collect();
    let mut sim = ClothSim::new(garment.mesh.clone(), fabric, params.settings.clone(), Some(start));
    if params.settle_damping > 0.0 {
        sim.settings.damping = params.settle_damping;
    }
    let max_steps = (params.settle_time / params.settings.dt).ceil() as usize;
    let min_steps = (0.3 / params.settings.dt).ceil() as usize;
    let mut rest = RestTest::new(params);
    let mut at_rest = false;
    // Still in the air counts as not yet settled, however slow the fall (a damped fall, or a
    // rest speed above any fall's speed).
    let mut landed = params.settings.ground.is_none();
    for step in 0..max_steps {
        let stats = sim.step().map_err(|source| ClothError { phase: "settling".into(), source })?;
        landed |= stats.ground_contacts > 0;
        if rest.at_rest(&sim) && landed && step >= min_steps {
            at_rest = true;
            break;
        }
    }
    if !at_rest {
        let source = Unstable::StillMoving { seconds: params.settle_time, speed: rms_speed(&sim), limit: params.rest_speed };
        return Err(ClothError { phase: "settling".into(), source });
    }
    let steps = sim.steps as u64 * sim.x.len() as u64;
    Ok((sim.x, steps))
}

/// Where each grasp goes over the motion: a function of the progress s in [0, 1].
enum Plan {
    /// Lift and translate: p(s) = p0 + d·e(s) + up·lift·sin(π e(s)).
    Drag { offsets: Vec<V3>, lift: f64 },
    /// Swing about the fold line (through `origin` along `axis`, on the ground) by π, pulled in by
    /// a quarter at the top so the swinging part keeps slack, and raised by `rise[k]` at the end
    /// so grasp k lands on top of the cloth already lying there rather than inside it.
    Fold { origin: V3, axis: V3, rise: Vec<f64> },
}

fn ease(s: f64) -> f64 {
    0.5 - 0.5 * (std::f64::consts::PI * s.clamp(0.0, 1.0)).cos()
}

impl Plan {
    fn at(&self, k: usize, p0: V3, s: f64) -> V3 {
        let e = ease(s);
        match self {
            Plan::Drag { offsets, lift } => p0 + offsets[k] * e + V3::y() * (lift * (std::f64::consts::PI * e).sin()),
            Plan::Fold { origin, axis, rise } => {
                let rel = p0 - origin;
                let along = axis * axis.dot(&rel);
                let radial = (rel - along) * (1.0 - 0.25 * (std::f64::consts::PI * e).sin());
                let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(*axis), std::f64::consts::PI * e);
                origin + along + rot * radial + V3::y() * (rise.get(k).copied().unwrap_or(0.0) * e)
            }
        }
    }
}

fn plan_example(garment: &Garment, params: &ClothParams, x: &[V3], motion: Motion, rng: &mut impl Rng) -> (Vec<usize>, Plan) {
    let size = garment.size;
    let count = rng.random_range(params.grasps[0]..=params.grasps[1].max(params.grasps[0])).max(1);
    let uniform = |rng: &mut dyn rand::RngCore, r: [f64; 2]| r[0] + (r[1] - r[0]) * rng.random::<f64>();
    let centre = x.iter().sum::<V3>() / x.len() as f64;
    match motion {
        Motion::Drag => {
            // The first grasp anywhere on the upper layer; a second one at least a fifth of the
            // size away. Both move by the same translation, turned a little about the vertical.
            let upper: Vec<usize> = upper_layer(garment, x, 2.0 * params.settings.thickness);
            let first = upper[rng.random_range(0..upper.len())];
            let mut grasps = vec![first];
            if count > 1 {
                let far: Vec<usize> = upper.iter().copied().filter(|&v| (x[v] - x[first]).norm() > 0.2 * size).collect();
                if !far.is_empty() {
                    grasps.push(far[rng.random_range(0..far.len())]);
                }
            }
            let angle = rng.random::<f64>() * std::f64::consts::TAU;
            let distance = uniform(rng, params.drag_distance) * size;
            let d = V3::new(angle.cos(), 0.0, angle.sin()) * distance;
            let turn = nalgebra::Rotation3::from_axis_angle(&V3::y_axis(), (rng.random::<f64>() - 0.5) * 0.6);
            let pivot = grasps.iter().map(|&v| x[v]).sum::<V3>() / grasps.len() as f64;
            let offsets = grasps.iter().map(|&v| d + (turn * (x[v] - pivot) - (x[v] - pivot))).collect();
            (grasps, Plan::Drag { offsets, lift: uniform(rng, params.lift) * size })
        }
        Motion::Fold => {
            // A fold line across the garment; grasp the outline keypoints farthest on its far side.
            let angle = rng.random::<f64>() * std::f64::consts::TAU;
            let n = V3::new(angle.cos(), 0.0, angle.sin());
            let reach = garment.keypoints.iter().map(|&k| (x[k as usize] - centre).dot(&n)).fold(0.0, f64::max);
            let offset = uniform(rng, [-0.1, 0.4]) * reach;
            let mut side: Vec<(f64, usize)> = garment
                .keypoints
                .iter()
                .map(|&k| ((x[k as usize] - centre).dot(&n) - offset, k as usize))
                .filter(|(d, _)| *d > 0.1 * size)
                .collect();
            side.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            let mut grasps: Vec<usize> = side
                .first()
                .map(|s| vec![s.1])
                .unwrap_or_else(|| vec![(0..x.len()).max_by(|&i, &j| x[i].dot(&n).total_cmp(&x[j].dot(&n))).unwrap()]);
            if count > 1 {
                if let Some(&(_, second)) = side.iter().find(|(_, k)| (x[*k] - x[grasps[0]]).norm() > 0.2 * size) {
                    grasps.push(second);
                }
            }
            let ground = params.settings.ground.map(|g| g.offset).unwrap_or(0.0);
            let origin = V3::new(centre.x, ground, centre.z) + n * offset + V3::y() * params.settings.thickness;
            let axis = n.cross(&V3::y()).normalize();
            // The swing mirrors a grasp's height about the fold line's, which would put it
            // inside the layers lying where it lands (with the layers pressing on a pinned
            // vertex until the step blows up), or into the ground: it lands one thickness above
            // the highest of them, or half of one above the ground.
            let flat = Plan::Fold { origin, axis, rise: Vec::new() };
            let reach = 1.5 * garment.mesh.mean_edge_length();
            let rise = (0..grasps.len())
                .map(|k| {
                    let end = flat.at(k, x[grasps[k]], 1.0);
                    let top = x
                        .iter()
                        .filter(|p| (p.x - end.x).hypot(p.z - end.z) < reach)
                        .map(|p| p.y)
                        // Off the garment, the grasp lands on the ground (it is pinned, so the
                        // ground would not push it out).
                        .fold(ground - 0.5 * params.settings.thickness, f64::max);
                    // Rounding leaves ~1e-16 where nothing lies below; that is no rise (and keeps
                    // single-layer folds bit for bit what they were).
                    let rise = top + params.settings.thickness - end.y;
                    if rise > 1e-9 {
                        rise
                    } else {
                        0.0
                    }
                })
                .collect();
            (grasps, Plan::Fold { origin, axis, rise })
        }
    }
}

/// Vertices not covered by another layer from above (the ones a gripper could reach).
fn upper_layer(garment: &Garment, x: &[V3], tolerance: f64) -> Vec<usize> {
    let cell = 2.0 * garment.mesh.mean_edge_length();
    let key = |p: &V3| ((p.x / cell).floor() as i64, (p.z / cell).floor() as i64);
    let mut top: std::collections::BTreeMap<(i64, i64), f64> = Default::default();
    for p in x {
        let e = top.entry(key(p)).or_insert(f64::NEG_INFINITY);
        *e = e.max(p.y);
    }
    let up: Vec<usize> = (0..x.len()).filter(|&i| x[i].y >= top[&key(&x[i])] - tolerance).collect();
    if up.is_empty() {
        (0..x.len()).collect()
    } else {
        up
    }
}

fn run_example(
    garment: &Garment,
    params: &ClothParams,
    fabric: Fabric,
    settled: &[V3],
    index: u32,
    seed_value: u64,
) -> Result<(ClothExample, u64), ClothError> {
    let mut rng = seed::rng(seed_value);
    let motion = if rng.random::<f64>() < params.fold_fraction { Motion::Fold } else { Motion::Drag };
    let (grasps, plan) = plan_example(garment, params, settled, motion, &mut rng);
    let speed = params.grasp_speed[0] + (params.grasp_speed[1] - params.grasp_speed[0]) * rng.random::<f64>();
    let path: f64 = (0..grasps.len())
        .map(|k| {
            (1..=64)
                .map(|i| (plan.at(k, settled[grasps[k]], i as f64 / 64.0) - plan.at(k, settled[grasps[k]], (i - 1) as f64 / 64.0)).norm())
                .sum::<f64>()
        })
        .fold(0.0, f64::max);
    let move_time = (path / speed.max(1e-6)).max(0.3);
    let dt = params.settings.dt;
    let mut sim = ClothSim::new(garment.mesh.clone(), fabric, params.settings.clone(), Some(settled.to_vec()));
    let starts: Vec<V3> = grasps.iter().map(|&v| settled[v]).collect();
    sim.attach(&grasps.iter().zip(&starts).map(|(&v, &p)| (v, p)).collect::<Vec<_>>());
    let move_steps = (move_time / dt).ceil().max(1.0) as usize;
    for step in 1..=move_steps {
        let s = step as f64 / move_steps as f64;
        let targets: Vec<(usize, V3)> = grasps.iter().enumerate().map(|(k, &v)| (v, plan.at(k, starts[k], s))).collect();
        sim.move_attachments(&targets);
        sim.step().map_err(|source| ClothError { phase: format!("{} example {index}", motion.name()), source })?;
    }
    let released: Vec<V3> = grasps.iter().map(|&v| sim.x[v]).collect();
    sim.attach(&[]);
    if params.relax_damping > 0.0 {
        sim.settings.damping = params.relax_damping;
    }
    let release_steps = (params.release_time / dt).ceil() as usize;
    let mut at_rest = false;
    let mut rest = RestTest::new(params);
    for _ in 0..release_steps {
        sim.step().map_err(|source| ClothError { phase: format!("{} example {index} after release", motion.name()), source })?;
        if rest.at_rest(&sim) {
            at_rest = true;
            break;
        }
    }
    let initial = garment.cloud_at(settled);
    let target = garment.cloud_at(&sim.x);
    let grasp_points: Vec<u32> = grasps
        .iter()
        .map(|&v| {
            (0..initial.len()).min_by(|&i, &j| (initial[i] - settled[v]).norm().total_cmp(&(initial[j] - settled[v]).norm())).unwrap()
                as u32
        })
        .collect();
    let grasp_motion: Vec<V3> = grasps.iter().enumerate().map(|(k, _)| released[k] - starts[k]).collect();
    let sigma = params.heat_radius * garment.size;
    let mut heatmap = vec![0f32; initial.len()];
    let mut motion_map = vec![[0f32; 3]; initial.len()];
    for (i, p) in initial.iter().enumerate() {
        let (k, d) = grasp_points
            .iter()
            .enumerate()
            .map(|(k, &g)| (k, (p - initial[g as usize]).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let heat = (-(d * d) / (2.0 * sigma * sigma)).exp();
        if heat > 1e-3 {
            heatmap[i] = heat as f32;
            let m = grasp_motion[k] * heat;
            motion_map[i] = [m.x as f32, m.y as f32, m.z as f32];
        }
    }
    let f32s = |v: &[V3]| v.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect::<Vec<_>>();
    let example = ClothExample {
        index,
        motion,
        fabric,
        initial: f32s(&initial),
        target: f32s(&target),
        grasp_vertices: grasps.iter().map(|&v| v as u32).collect(),
        grasp_points,
        grasp_motion: f32s(&grasp_motion),
        heatmap,
        motion_map,
        steps: sim.steps as u32,
        duration: sim.steps as f64 * dt,
        at_rest,
    };
    Ok((example, sim.steps as u64 * sim.x.len() as u64))
}

/// A settled garment (vertex positions, steps taken) or why settling failed.
type Settled = Result<(Vec<V3>, u64), ClothError>;
/// One example (and the steps it took) or why it failed.
type Outcome = Result<(ClothExample, u64), ClothError>;

/// Labels for one garment: `materials` fabrics settled in parallel, then `examples` examples in
/// parallel, each with its own seed, so the result is the same on any number of threads.
pub fn generate(garment: &Garment, params: &ClothParams, seed_value: u64) -> ClothLabels {
    generate_within(garment, params, seed_value, Deadline::none()).expect("no time limit")
}

/// [`generate`], giving up once `deadline` has passed: a settle or an example not yet begun by
/// then is skipped and the garment's labels are dropped (a partial set would depend on the
/// machine).
pub fn generate_within(garment: &Garment, params: &ClothParams, seed_value: u64, deadline: Deadline) -> Result<ClothLabels, TimedOut> {
    let settled: Vec<Option<(Fabric, Settled)>> = (0..params.materials.max(1))
        .into_par_iter()
        .map(|m| {
            let mut rng = seed::rng(seed::derive(seed_value, &["fabric", &m.to_string()]));
            let fabric = draw_fabric(params, &mut rng);
            (!deadline.passed()).then(|| (fabric, settle(garment, params, fabric)))
        })
        .collect();
    let settled: Vec<(Fabric, Settled)> = settled.into_iter().collect::<Option<_>>().ok_or_else(|| deadline.timed_out())?;
    let outcomes: Vec<Option<(u32, Outcome)>> = (0..params.examples)
        .into_par_iter()
        .map(|e| {
            let m = e * settled.len() / params.examples.max(1);
            let index = e as u32;
            let (fabric, state) = &settled[m];
            if deadline.passed() {
                return None;
            }
            let result = match state {
                Ok((x, _)) => run_example(garment, params, *fabric, x, index, ClothParams::example_seed(seed_value, e)),
                Err(reason) => Err(reason.clone()),
            };
            Some((index, result))
        })
        .collect();
    let outcomes: Vec<(u32, Outcome)> = outcomes.into_iter().collect::<Option<_>>().ok_or_else(|| deadline.timed_out())?;
    let mut labels = ClothLabels {
        vertices: garment.mesh.vertex_count() as u32,
        triangles: garment.mesh.triangles.len() as u32,
        size: garment.size,
        settle_vertex_steps: settled.iter().filter_map(|(_, s)| s.as_ref().ok().map(|s| s.1)).sum(),
        ..ClothLabels::default()
    };
    for (index, result) in outcomes {
        match result {
            Ok((example, cost)) => {
                labels.example_vertex_steps += cost;
                labels.examples.push(example);
            }
            Err(reason) => labels.failures.push((index, reason.to_string())),
        }
    }
    Ok(labels)
}

/// One example run at two settings from the same settled garment (for convergence checks).
pub struct ExamplePair {
    /// The example at the labels' own settings.
    pub example: ClothExample,
    /// The same example (same fabric, grasps and path) at the reference settings, or why it
    /// ended early.
    pub reference: Result<ClothExample, String>,
}

/// The first `params.examples` examples of a garment at `params` and again at the simulator
/// settings `reference`, both from the garment settled once at `params` with its first fabric:
/// the grasps are chosen on the settled shape, so settling each way would compare different
/// grasps, not the same motion simulated more finely. Examples that end early at `params` are
/// left out.
pub fn convergence_pairs(garment: &Garment, params: &ClothParams, reference: &Settings, seed_value: u64) -> Vec<ExamplePair> {
    let mut rng = seed::rng(seed::derive(seed_value, &["fabric", "0"]));
    let fabric = draw_fabric(params, &mut rng);
    let Ok((settled, _)) = settle(garment, params, fabric) else { return Vec::new() };
    let fine = ClothParams { settings: reference.clone(), ..params.clone() };
    (0..params.examples)
        .into_par_iter()
        .filter_map(|e| {
            let seed_e = ClothParams::example_seed(seed_value, e);
            let (example, _) = run_example(garment, params, fabric, &settled, e as u32, seed_e).ok()?;
            let reference = run_example(garment, &fine, fabric, &settled, e as u32, seed_e).map(|r| r.0).map_err(|err| err.to_string());
            Some(ExamplePair { example, reference })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloth::garment::grid_sheet;

    /// A fold lifts its grasps over the fold line: along the whole swing they stay above the
    /// ground, rise well above where they started half-way, and land on the other side. (The
    /// swing once turned the wrong way about the fold line: the grasps went through the ground,
    /// dragging the cloth under it, and only the end points were right.)
    #[test]
    fn folds_swing_their_grasps_over_the_top_never_through_the_ground() {
        let (v, f) = grid_sheet(10.0, 6.0, 20, 12);
        let params = ClothParams::default();
        let lying = V3::new(0.0, 0.5 * params.settings.thickness, 0.0);
        let mesh = ClothMesh::new(v.iter().map(|p| p + lying).collect(), f).unwrap();
        let garment = Garment::new("sheet", mesh, 64, 1);
        let x = garment.mesh.rest.clone();
        let ground = params.settings.ground.unwrap().offset;
        for seed_value in 0..24 {
            let mut rng = seed::rng(seed_value);
            let (grasps, plan) = plan_example(&garment, &params, &x, Motion::Fold, &mut rng);
            let Plan::Fold { origin, axis, .. } = &plan else { panic!("a fold plans a fold") };
            for (k, &g) in grasps.iter().enumerate() {
                let p0 = x[g];
                let lowest = (0..=64).map(|i| plan.at(k, p0, i as f64 / 64.0).y).fold(f64::INFINITY, f64::min);
                assert!(lowest >= ground, "seed {seed_value} grasp {k}: the swing goes down to {lowest}, below the ground");
                // Distance of the grasp from the fold line, in the ground plane.
                let off_line = (p0 - origin) - axis * axis.dot(&(p0 - origin));
                let middle = plan.at(k, p0, 0.5);
                assert!(
                    middle.y > p0.y + 0.5 * off_line.norm(),
                    "seed {seed_value} grasp {k}: half-way at {:.2}, not over the top",
                    middle.y
                );
                let end = plan.at(k, p0, 1.0);
                let across = |p: V3| (p - origin).dot(&V3::y().cross(axis));
                assert!(across(p0) * across(end) < 0.0, "seed {seed_value} grasp {k}: does not land across the fold line");
            }
        }
    }
}
