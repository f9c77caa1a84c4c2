//! Contact labels for 3D deformables (DESIGN.md §4, the paper's SoftMAC-like setup): a body of
//! particles rests on the ground, one k-means cluster of its surface cloud is pushed by a force
//! for a while, and the cloud is tracked until the body is at rest again. The pushed cluster is
//! the contact heatmap, the force the force map, the displacement of the cloud the target.

// The simulator's scalar is f32, or f64 with the `mpm-f64` feature: casts to f32 that are no-ops
// in the default build are conversions in the other.
#![allow(clippy::unnecessary_cast)]

use super::{fill, Material, MpmError, Push, PushProfile, Real, Settings, Simulation, Unstable, Vec3 as SimVec};
use crate::deadline::{Deadline, TimedOut};
use crate::mass::mass_properties;
use crate::mesh::{TriMesh, Vec3};
use crate::params::{range, require, ParamError};
use crate::surface::{self, CloudParams};
use crate::{regions, seed};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The deformable labels' settings (`[mpm.params]` in a recipe).
pub struct MpmParams {
    /// Particles filling each body.
    pub particles: usize,
    /// Grid cells per axis over the unit-cube domain.
    pub grid: usize,
    /// Examples per body.
    pub examples: usize,
    /// Materials per body; each is settled on the ground once and shared by its examples.
    pub materials: usize,
    /// Young's modulus range, drawn log-uniformly (simulation units: density 1 per unit cube).
    pub youngs: [f64; 2],
    /// Poisson's ratio range, drawn uniformly.
    pub poisson: [f64; 2],
    /// Density (simulation units).
    pub density: f64,
    /// Share of materials that are plastic (plasticine-like, von Mises).
    pub plastic_fraction: f64,
    /// Yield stress as a strain: tau_y = 2 mu * this, drawn uniformly.
    pub yield_strain: [f64; 2],
    /// Ground friction coefficient range.
    pub friction: [f64; 2],
    /// Radius of the body's bounding sphere in the unit-cube domain (the body is normalized
    /// into the unit ball, then scaled by this).
    pub body_radius: f64,
    /// Surface points tracked (the label cloud).
    pub points: usize,
    /// k-means clusters of the cloud; one is pushed per example.
    pub clusters: usize,
    /// Peak push strength as the strain it would cause statically: |F| = s * E * cluster area.
    /// The push follows a half sine over its duration.
    pub push_strain: [f64; 2],
    /// Largest angle between the push and the cluster's inward normal.
    pub push_cone_deg: f64,
    /// Largest speed (m/s) the push's impulse may give the whole body. A hand pushes, it does
    /// not strike: `push_strain` sets a force proportional to Young's modulus, which would
    /// fling a stiff body across the table (E 5000 at 0.1 strain: about 15 m/s), so the force
    /// is scaled down where the impulse of its part the table does not hold (all but a downward
    /// component), divided by the body's mass, exceeds this.
    pub max_push_speed: f64,
    /// How long the push lasts (s).
    pub push_duration: [f64; 2],
    /// Longest settling under gravity before the pushes (s).
    pub settle_time: f64,
    /// Longest simulated time from the start of the push (s).
    pub horizon: f64,
    /// The body counts as at rest once no particle has been faster than this (m/s) for
    /// `rest_time`.
    pub rest_speed: f64,
    /// How long the body must stay below `rest_speed` to count as at rest (s): a body that
    /// bounces or rocks passes through zero speed at every turn.
    pub rest_time: f64,
    /// Grid velocity damping (1/s) while the body settles under gravity. Only the settled state
    /// matters, so the settle is damped hard to reach it quickly and truly at rest.
    pub settle_damping: f64,
    /// Grid velocity damping (1/s), standing in for the air and internal friction.
    pub damping: f64,
    /// Fraction of the CFL step used, and the longest step (s).
    pub cfl: f64,
    /// The longest time step (s).
    pub max_dt: f64,
    /// Grid velocity damping (1/s) once the push has ended. The label is where the push takes
    /// the body, not how far it coasts, bounces or rocks afterwards (that depends on a table
    /// the network never sees, and the rigid labels are quasi-static too): the relaxation is
    /// damped hard so the body comes to rest where the push left it.
    pub relax_damping: f64,
    /// Rolling resistance coefficient of the table, C_rr.
    pub rolling_resistance: f64,
}

impl Default for MpmParams {
    fn default() -> Self {
        MpmParams {
            particles: 10_000,
            grid: 64,
            examples: 100,
            materials: 10,
            youngs: [50.0, 5e3],
            poisson: [0.2, 0.2],
            density: 1.0,
            plastic_fraction: 0.5,
            yield_strain: [0.01, 0.05],
            friction: [0.2, 0.8],
            body_radius: 0.15,
            points: 2048,
            clusters: 100,
            push_strain: [0.03, 0.15],
            push_cone_deg: 30.0,
            max_push_speed: 0.5,
            push_duration: [0.05, 0.15],
            settle_time: 0.3,
            horizon: 0.4,
            rest_speed: 0.01,
            rest_time: 0.02,
            settle_damping: 30.0,
            damping: 2.0,
            cfl: 0.9,
            max_dt: 5e-3,
            relax_damping: 80.0,
            rolling_resistance: 0.2,
        }
    }
}

impl MpmParams {
    /// The settings before the cost work of issue 19: every material stepped at most 2e-4 s, no
    /// internal friction, no rolling resistance (bodies roll until the horizon). Kept for the
    /// benchmarks, which print today's cost next to this one.
    pub fn legacy() -> MpmParams {
        MpmParams {
            cfl: 0.5,
            max_dt: 2e-4,
            relax_damping: 2.0,
            rolling_resistance: 0.0,
            rest_time: 0.0,
            settle_damping: 2.0,
            max_push_speed: MAX_PUSH_SPEED_LIMIT,
            ..MpmParams::default()
        }
    }

    /// Checks every range and count; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        range("youngs", self.youngs, f64::MIN_POSITIVE)?;
        range("poisson", self.poisson, 0.0)?;
        require(self.poisson[1] < 0.5, "poisson", || format!("must stay below 0.5, got {:?}", self.poisson))?;
        range("yield_strain", self.yield_strain, f64::MIN_POSITIVE)?;
        range("friction", self.friction, 0.0)?;
        range("push_strain", self.push_strain, 0.0)?;
        range("push_duration", self.push_duration, 0.0)?;
        require(self.grid.is_multiple_of(super::grid::BLOCK) && self.grid >= 16, "grid", || {
            format!("must be a multiple of {} and at least 16, got {}", super::grid::BLOCK, self.grid)
        })?;
        require(self.body_radius > 0.0 && self.body_radius < 0.4, "body_radius", || {
            format!("must lie in (0, 0.4) of the domain, got {}", self.body_radius)
        })?;
        let counts = self.particles > 0 && self.points > 0 && self.clusters > 0 && self.clusters <= self.points && self.materials > 0;
        require(counts, "", || "particles, points, materials and clusters must be positive, clusters <= points".into())?;
        require((0.0..=1.0).contains(&self.plastic_fraction), "plastic_fraction", || {
            format!("must lie in [0, 1], got {}", self.plastic_fraction)
        })?;
        require(self.grid <= 512 && self.particles <= 10_000_000 && self.examples <= 10_000, "", || {
            format!("need grid <= 512, particles <= 1e7, examples <= 10000 (got {}, {}, {})", self.grid, self.particles, self.examples)
        })?;
        // Times and rates: a zero would stall a loop or divide, a NaN or infinity would run forever.
        let positive = |key: &str, v: f64, hi: f64| require(v > 0.0 && v <= hi, key, || format!("must be in (0, {hi}], got {v}"));
        positive("density", self.density, 1e6)?;
        positive("settle_time", self.settle_time, 100.0)?;
        positive("horizon", self.horizon, 100.0)?;
        positive("rest_speed", self.rest_speed, 100.0)?;
        require((0.0..=100.0).contains(&self.rest_time), "rest_time", || format!("must be in [0, 100] s, got {}", self.rest_time))?;
        require((0.0..=1e3).contains(&self.settle_damping), "settle_damping", || {
            format!("must be in [0, 1000] 1/s, got {}", self.settle_damping)
        })?;
        positive("cfl", self.cfl, 1.0)?;
        positive("max_push_speed", self.max_push_speed, MAX_PUSH_SPEED_LIMIT)?;
        positive("max_dt", self.max_dt, 0.1)?;
        require((0.0..=1e3).contains(&self.damping), "damping", || format!("must be in [0, 1000] 1/s, got {}", self.damping))?;
        require((0.0..=1e3).contains(&self.relax_damping), "relax_damping", || {
            format!("must be in [0, 1000] 1/s, got {}", self.relax_damping)
        })?;
        require((0.0..=1.0).contains(&self.rolling_resistance), "rolling_resistance", || {
            format!("must be in [0, 1], got {}", self.rolling_resistance)
        })?;
        require((0.0..=90.0).contains(&self.push_cone_deg), "push_cone_deg", || format!("must be in [0, 90], got {}", self.push_cone_deg))
    }

    fn dx(&self) -> f64 {
        1.0 / self.grid as f64
    }

    /// The ground plane height: one cell above the walls.
    pub fn ground(&self) -> f64 {
        (super::sim::WALL_CELLS + 1) as f64 * self.dx()
    }
}

/// The largest `max_push_speed` a recipe may set (m/s): in effect no cap.
pub const MAX_PUSH_SPEED_LIMIT: f64 = 1e6;

/// Gravity in the domain (y is up), m/s^2.
pub const GRAVITY: [f64; 3] = [0.0, -9.8, 0.0];

/// A body ready to simulate: particles, the tracked surface cloud and its clusters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Body {
    /// Particle positions (domain units).
    pub positions: Vec<[f32; 3]>,
    /// Volume of one particle.
    pub particle_volume: f64,
    /// Body frame -> domain: x_domain = scale * x_body + offset.
    pub scale: f64,
    /// The offset of the body frame in the domain.
    pub offset: [f64; 3],
    /// The tracked surface cloud (domain units).
    pub points: Vec<[f32; 3]>,
    /// Inward unit normals of the cloud at rest (before settling).
    pub normals: Vec<[f32; 3]>,
    /// Cluster of each cloud point (what a push acts on).
    pub clusters: Vec<u16>,
    /// Surface area each cluster stands for (domain units).
    pub(crate) cluster_area: Vec<f64>,
    /// For each particle, the nearest cloud point and the distance to it.
    pub(crate) nearest_point: Vec<u32>,
    pub(crate) nearest_distance: Vec<f32>,
    /// Mean particle spacing.
    pub spacing: f64,
}

/// Normalizes a closed, outward mesh (any frame) into the unit ball about its centroid of
/// volume, scales it to `body_radius`, stands it on the ground in the middle of the domain and
/// fills it with particles.
pub fn body(mesh: &TriMesh, params: &MpmParams, seed_value: u64) -> Result<Body, MpmError> {
    params.validate()?;
    let mass = mass_properties(mesh);
    if !(mass.volume > 0.0) {
        return Err(MpmError::Body(format!("the body mesh encloses no volume ({})", mass.volume)));
    }
    let c = mass.center_of_mass;
    let radius = mesh.vertices.iter().map(|v| crate::mesh::norm(crate::mesh::sub(*v, c))).fold(0.0, f64::max);
    let scale = params.body_radius / radius;
    let lowest = mesh.vertices.iter().map(|v| (v[1] - c[1]) * scale).fold(f64::MAX, f64::min);
    let offset = [0.5 - c[0] * scale, params.ground() - lowest - c[1] * scale, 0.5 - c[2] * scale];
    let placed = mesh.transformed(|v| std::array::from_fn(|a| v[a] * scale + offset[a]));
    let volume = mass.volume * scale.powi(3);
    let filled = fill::fill(&placed, volume, params.particles, seed::derive(seed_value, &["fill"]))?;
    let cloud_params = CloudParams { points: params.points, oversampling: 8, regions: 1, inward_step_m: 0.0 };
    let cloud = surface::sample(&placed, &cloud_params, seed::derive(seed_value, &["cloud"]));
    let clusters = regions::kmeans(&cloud.points, params.clusters, seed::derive(seed_value, &["clusters"]));
    let mut sizes = vec![0usize; params.clusters];
    for &k in &clusters {
        sizes[k as usize] += 1;
    }
    let area = placed.surface_area();
    let cluster_area = sizes.iter().map(|&n| area * n as f64 / cloud.points.len() as f64).collect();
    let points: Vec<[f32; 3]> = cloud.points.iter().map(|p| p.map(|c| c as f32)).collect();
    let (nearest_point, nearest_distance): (Vec<u32>, Vec<f32>) = filled
        .positions
        .par_iter()
        .map(|x| {
            let mut best = (0u32, f32::MAX);
            for (i, p) in points.iter().enumerate() {
                let d = (0..3).map(|a| (x[a] as f32 - p[a]).powi(2)).sum::<f32>();
                if d < best.1 {
                    best = (i as u32, d);
                }
            }
            (best.0, best.1.sqrt())
        })
        .unzip();
    Ok(Body {
        positions: filled.positions.iter().map(|x| [x[0] as f32, x[1] as f32, x[2] as f32]).collect(),
        particle_volume: filled.particle_volume,
        scale,
        offset,
        normals: cloud.normals.iter().map(|n| n.map(|c| c as f32)).collect(),
        points,
        clusters,
        cluster_area,
        nearest_point,
        nearest_distance,
        spacing: filled.particle_volume.cbrt(),
    })
}

/// A rope: a thin capsule lying on the ground, as in the paper's 1D deformables.
pub fn rope_mesh(length: f64, radius: f64) -> TriMesh {
    crate::hand::shapes::capsule(radius, length)
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
/// One labelled push of a deformable body.
pub struct MpmExample {
    /// Example number within the body.
    pub example_index: u32,
    /// The example's seed.
    pub seed: u64,
    /// The material it was simulated with.
    pub material: Material,
    /// Ground friction coefficient.
    pub friction: f64,
    /// Time step (s).
    pub dt: f64,
    /// Steps spent settling under gravity, then pushing and relaxing.
    pub settle_steps: u64,
    /// Steps spent pushing and relaxing.
    pub steps: u64,
    /// Simulated time from the start of the push to the target (s).
    pub duration: f64,
    /// Whether the body came to rest before the horizon.
    pub at_rest: bool,
    /// The pushed cluster.
    pub cluster: u16,
    /// Peak total force on the pushed particles (domain units; half-sine profile) and how long
    /// it acted.
    pub force: [f64; 3],
    /// How long the push acted (s).
    pub push_duration: f64,
    /// Particles of the pushed cluster.
    pub pushed_particles: u32,
    /// The tracked cloud after settling (the input) and at the end (the target).
    pub initial: Vec<[f32; 3]>,
    /// The tracked cloud at the end (the target).
    pub target: Vec<[f32; 3]>,
    /// 1 on the pushed cluster's points, 0 elsewhere.
    pub heatmap: Vec<f32>,
    /// The force spread over the pushed cluster's points.
    pub force_map: Vec<[f32; 3]>,
}

/// What records need to know about the body the examples came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BodySummary {
    /// Particles of the body.
    pub particles: u32,
    /// Volume of one particle.
    pub particle_volume: f64,
    /// Body frame to domain scale.
    pub scale: f64,
    /// Body frame to domain offset.
    pub offset: [f64; 3],
    /// Inward unit normals of the cloud at rest.
    pub normals: Vec<[f32; 3]>,
    /// Cluster of each cloud point.
    pub clusters: Vec<u16>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
/// Every example of one body, with the body and the cost figures.
pub struct MpmLabels {
    /// The body the examples came from.
    pub body: BodySummary,
    /// The examples that finished.
    pub examples: Vec<MpmExample>,
    /// Examples that ended early, with the reason (blow-up, non-finite state).
    pub failures: Vec<(u32, String)>,
    /// Work done: particle-steps spent settling the materials, and pushing.
    pub settle_particle_steps: u64,
    /// Particle-steps spent pushing.
    pub push_particle_steps: u64,
}

struct Settled {
    sim: Simulation,
    material: Material,
    friction: f64,
}

fn draw_material(params: &MpmParams, rng: &mut impl Rng) -> (Material, f64) {
    let (lo, hi) = (params.youngs[0].ln(), params.youngs[1].ln());
    let youngs = if hi > lo { rng.random_range(lo..hi).exp() } else { params.youngs[0] };
    let poisson =
        if params.poisson[1] > params.poisson[0] { rng.random_range(params.poisson[0]..params.poisson[1]) } else { params.poisson[0] };
    let plastic = rng.random::<f64>() < params.plastic_fraction;
    let mu = youngs / (2.0 * (1.0 + poisson));
    let yield_stress = plastic.then(|| 2.0 * mu * draw(params.yield_strain, rng));
    let friction = draw(params.friction, rng);
    (Material { youngs, poisson, density: params.density, yield_stress }, friction)
}

fn draw(r: [f64; 2], rng: &mut impl Rng) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// Since when the body has been slower than the rest speed.
#[derive(Default)]
struct RestClock {
    since: Option<f64>,
}

impl RestClock {
    /// Whether the body has now stayed slower than `rest_speed` for `rest_time`.
    fn still(&mut self, sim: &Simulation, stats: &super::StepStats, params: &MpmParams) -> bool {
        if stats.max_speed >= params.rest_speed {
            self.since = None;
            return false;
        }
        let since = *self.since.get_or_insert(sim.time - sim.dt as f64);
        sim.time - since >= params.rest_time - 1e-12
    }
}

fn settle(body: &Body, params: &MpmParams, material: Material, friction: f64) -> Result<Settled, MpmError> {
    let settings = Settings {
        grid: params.grid,
        cfl: params.cfl,
        max_dt: params.max_dt,
        gravity: GRAVITY,
        ground: Some(params.ground()),
        friction,
        damping: params.settle_damping,
        rolling_resistance: params.rolling_resistance,
    };
    let positions: Vec<SimVec> = body.positions.iter().map(|p| SimVec::new(p[0] as Real, p[1] as Real, p[2] as Real)).collect();
    let mut sim = Simulation::new(&positions, body.particle_volume, material, settings)?;
    sim.tracers = body.points.iter().map(|p| SimVec::new(p[0] as Real, p[1] as Real, p[2] as Real)).collect();
    // Let gravity load the body for at least a few wave crossings before testing for rest.
    let min_time = (0.02f64).min(params.settle_time);
    let mut rest = RestClock::default();
    while sim.time < params.settle_time {
        let stats = sim.step().map_err(|source| MpmError::Unstable { phase: "settling", source })?;
        if rest.still(&sim, &stats, params) && sim.time >= min_time {
            break;
        }
    }
    // The pushes run with the recipe's damping, not the settle's.
    sim.settings.damping = params.damping;
    Ok(Settled { sim, material, friction })
}

/// Halvings of the time step tried when a push outruns the grid (a particle faster than a
/// cell per step) before the example is given up.
const RETRIES: u32 = 2;

/// One push; when it outruns the grid, the same push again with half the step (the draws come
/// from the same seed, so only the integration changes), up to RETRIES times.
fn push_with_retries(body: &Body, params: &MpmParams, settled: &Settled, index: u32, seed_value: u64) -> Result<MpmExample, MpmError> {
    let mut reasons = Vec::new();
    for attempt in 0..=RETRIES {
        match push_example(body, params, settled, index, seed_value, 0.5f64.powi(attempt as i32)) {
            Ok(x) => return Ok(x),
            Err(PushError::Unstable(why)) => reasons.push(why),
            Err(PushError::Other(why)) => return Err(why),
        }
    }
    Err(MpmError::Push(format!("{} (also at 1/2 and 1/4 of the step)", reasons[0])))
}

enum PushError {
    /// Outran the grid: worth retrying with a smaller step.
    Unstable(String),
    Other(MpmError),
}

fn push_example(
    body: &Body,
    params: &MpmParams,
    settled: &Settled,
    index: u32,
    seed_value: u64,
    dt_factor: f64,
) -> Result<MpmExample, PushError> {
    let mut rng = seed::rng(seed_value);
    let mut sim = settled.sim.clone();
    if dt_factor != 1.0 {
        let dt = sim.dt as f64 * dt_factor;
        sim.set_dt(dt).map_err(PushError::Other)?;
    }
    let settle_steps = sim.steps;
    let initial: Vec<[f32; 3]> = sim.tracers.iter().map(|t| [t[0] as f32, t[1] as f32, t[2] as f32]).collect();
    // Clusters lying on the ground cannot be pushed by a hand; choose among the others.
    let k = params.clusters;
    let mut centroid = vec![[0.0f64; 3]; k];
    let mut normal = vec![[0.0f64; 3]; k];
    let mut count = vec![0usize; k];
    for (i, &c) in body.clusters.iter().enumerate() {
        for a in 0..3 {
            centroid[c as usize][a] += initial[i][a] as f64;
            normal[c as usize][a] += body.normals[i][a] as f64;
        }
        count[c as usize] += 1;
    }
    let floor = params.ground() + 2.0 * params.dx();
    let candidates: Vec<usize> = (0..k).filter(|&c| count[c] > 0 && centroid[c][1] / count[c] as f64 > floor).collect();
    if candidates.is_empty() {
        return Err(PushError::Other(MpmError::Push("no surface cluster clear of the ground".into())));
    }
    let cluster = candidates[rng.random_range(0..candidates.len())];
    let inward = crate::mesh::normalized(normal[cluster]);
    let direction = tilt(inward, params.push_cone_deg.to_radians(), &mut rng);
    let strain_force = draw(params.push_strain, &mut rng) * settled.material.youngs * body.cluster_area[cluster];
    let push_duration = draw(params.push_duration, &mut rng);
    // A half sine of peak F over T carries the impulse 2 F T / pi. Only the part the table
    // does not hold (horizontal and upward) can set the body moving; pressing down only dents it.
    let speed_force = params.max_push_speed * sim.total_mass() * std::f64::consts::PI / (2.0 * push_duration);
    let magnitude = strain_force.min(speed_force / movable_fraction(direction).max(1e-12));
    let force: [f64; 3] = direction.map(|d| d * magnitude);

    // Pushed particles: those within 2.5 particle spacings of the cluster's points (a thin layer
    // would take the whole force on a few particles and tear off).
    let reach = 2.5 * body.spacing as f32;
    let mut pushed = 0u32;
    for particle in sim.particles.iter_mut() {
        let id = particle.id as usize;
        particle.pushed = body.clusters[body.nearest_point[id] as usize] as usize == cluster && body.nearest_distance[id] <= reach;
        pushed += u32::from(particle.pushed);
    }
    if pushed == 0 {
        return Err(PushError::Other(MpmError::Push(format!("cluster {cluster} has no particle within {reach} of its points"))));
    }
    let start = sim.time;
    sim.push = Some(Push {
        total_force: SimVec::new(force[0] as Real, force[1] as Real, force[2] as Real),
        start,
        until: start + push_duration,
        profile: PushProfile::HalfSine,
    });
    let mut at_rest = false;
    let mut rest = RestClock::default();
    while sim.time - start < params.horizon {
        let stats = sim.step().map_err(|e: Unstable| PushError::Unstable(format!("pushing: {e}")))?;
        if sim.time - start >= push_duration {
            sim.settings.damping = params.relax_damping;
        }
        if rest.still(&sim, &stats, params) && sim.time - start > push_duration {
            at_rest = true;
            break;
        }
    }
    let n = initial.len();
    let members = count[cluster] as f32;
    let heatmap: Vec<f32> = body.clusters.iter().map(|&c| f32::from(c as usize == cluster)).collect();
    let per_point = force.map(|f| f as f32 / members);
    let force_map = heatmap.iter().map(|&h| per_point.map(|f| f * h)).collect();
    Ok(MpmExample {
        example_index: index,
        seed: seed_value,
        material: settled.material,
        friction: settled.friction,
        dt: sim.dt as f64,
        settle_steps,
        steps: sim.steps - settle_steps,
        duration: sim.time - start,
        at_rest,
        cluster: cluster as u16,
        force,
        push_duration,
        pushed_particles: pushed,
        target: sim.tracers.iter().take(n).map(|t| [t[0] as f32, t[1] as f32, t[2] as f32]).collect(),
        initial,
        heatmap,
        force_map,
    })
}

/// The length of the part of unit `direction` that the ground does not hold: all but a downward
/// (-y) component. A push's impulse along it is what `max_push_speed` bounds.
fn movable_fraction(direction: Vec3) -> f64 {
    (direction[0] * direction[0] + direction[1].max(0.0).powi(2) + direction[2] * direction[2]).sqrt()
}

/// A direction within `cone` of `axis`, uniform over the spherical cap.
fn tilt(axis: Vec3, cone: f64, rng: &mut impl Rng) -> Vec3 {
    let cos_max = cone.cos();
    let z = rng.random_range(cos_max..=1.0);
    let phi = rng.random_range(0.0..std::f64::consts::TAU);
    let r = (1.0 - z * z).max(0.0).sqrt();
    let helper = if axis[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let u = crate::mesh::normalized(crate::mesh::cross(axis, helper));
    let v = crate::mesh::cross(axis, u);
    std::array::from_fn(|a| axis[a] * z + (u[a] * phi.cos() + v[a] * phi.sin()) * r)
}

/// One example's index, the example or why it failed, and the particle steps it took.
type Outcome = (u32, Result<MpmExample, MpmError>, u64);

/// All examples of one body. Materials settle in parallel, then their examples run in
/// parallel; each example depends only on its own seed, so thread count changes nothing.
pub fn generate(body: &Body, params: &MpmParams, seed_value: u64) -> MpmLabels {
    generate_within(body, params, seed_value, Deadline::none()).expect("no time limit")
}

/// [`generate`], giving up once `deadline` has passed: a settle or an example not yet begun by
/// then is skipped and the body's labels are dropped (a partial set would depend on the machine).
pub fn generate_within(body: &Body, params: &MpmParams, seed_value: u64, deadline: Deadline) -> Result<MpmLabels, TimedOut> {
    let settled: Vec<Option<Result<Settled, MpmError>>> = (0..params.materials)
        .into_par_iter()
        .map(|m| {
            let mut rng = seed::rng(seed::derive(seed_value, &["material", &m.to_string()]));
            let (material, friction) = draw_material(params, &mut rng);
            (!deadline.passed()).then(|| settle(body, params, material, friction))
        })
        .collect();
    let settled: Vec<Result<Settled, MpmError>> = settled.into_iter().collect::<Option<_>>().ok_or_else(|| deadline.timed_out())?;
    let outcomes: Vec<Option<Outcome>> = (0..params.examples)
        .into_par_iter()
        .map(|e| {
            let m = e * params.materials / params.examples.max(1);
            let index = e as u32;
            if deadline.passed() {
                return None;
            }
            Some(match &settled[m] {
                Ok(s) => {
                    let example_seed = seed::derive(seed_value, &["example", &e.to_string()]);
                    let result = push_with_retries(body, params, s, index, example_seed);
                    let steps = result.as_ref().map(|x| x.steps).unwrap_or(0);
                    (index, result, steps * s.sim.particles.len() as u64)
                }
                Err(reason) => (index, Err(reason.clone()), 0),
            })
        })
        .collect();
    let outcomes: Vec<_> = outcomes.into_iter().collect::<Option<_>>().ok_or_else(|| deadline.timed_out())?;
    let mut labels = MpmLabels {
        body: BodySummary {
            particles: body.positions.len() as u32,
            particle_volume: body.particle_volume,
            scale: body.scale,
            offset: body.offset,
            normals: body.normals.clone(),
            clusters: body.clusters.clone(),
        },
        ..MpmLabels::default()
    };
    labels.settle_particle_steps = settled.iter().flatten().map(|s| s.sim.steps * s.sim.particles.len() as u64).sum();
    for (index, result, steps) in outcomes {
        labels.push_particle_steps += steps;
        match result {
            Ok(x) => labels.examples.push(x),
            Err(reason) => labels.failures.push((index, reason.to_string())),
        }
    }
    Ok(labels)
}
