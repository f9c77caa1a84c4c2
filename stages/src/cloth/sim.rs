//! The cloth time step: projective dynamics with the ground and its friction inside the
//! iterations (vertices the first solve takes to the ground are held for the rest), then
//! self-collision with cloth-on-cloth friction, and the guards that end an example instead of
//! a run.

use super::collision::{apply_friction, clamp_to_plane, resolve_self_collisions, Plane};
use super::mesh::ClothMesh;
use super::solver::{Fabric, PdSystem};
use super::V3;
use serde::{Deserialize, Serialize};

/// Lengths are in DiffCloth's units (its T-shirt asset is about 10 across), where its parameter
/// ranges were tuned; gravity is 9.8 of those units per s².
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Time step (s). DiffCloth's scenes use 1/30 to 1/180.
    pub dt: f64,
    /// Most local-global iterations per step.
    pub iterations: usize,
    /// A step has converged once no vertex moves more than this in one iteration (du).
    pub tolerance: f64,
    /// Gravity (du/s^2).
    pub gravity: [f64; 3],
    /// The ground plane, if any.
    pub ground: Option<Plane>,
    /// Cloth thickness (du): the gap kept between layers, and twice the gap to the ground.
    pub thickness: f64,
    /// Whether the cloth collides with itself.
    pub self_collision: bool,
    /// Gauss-Seidel sweeps over the self-collision contacts per step (each followed by the ground).
    pub collision_passes: usize,
    /// Coulomb friction between layers of the cloth where they touch (cloth on cloth; woven
    /// fabrics measure about 0.3-0.6). 0 lets layers slide on each other freely.
    pub self_friction: f64,
    /// Velocity damping rate (1/s).
    pub damping: f64,
    /// Whether pushing layers apart stops their approach without launching them: the position
    /// correction of self-collision is kept in full, but along it a vertex keeps only the
    /// larger of its own separating speed and rest. Off, a pair overlapping at the start of a
    /// step flies apart at overlap / dt, and in a stack of layers a vertex pressed from both
    /// sides flickers at 1-3 du/s from step to step for as long as the stack lies there.
    pub inelastic_self_contact: bool,
    /// A vertex faster than this (du/s) means the step blew up.
    pub max_speed: f64,
    /// A step that still moves a vertex this far (du) in its last iteration has not converged.
    pub divergence: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            dt: 1.0 / 90.0,
            iterations: 12,
            tolerance: 1e-4,
            gravity: [0.0, -9.8, 0.0],
            ground: Some(Plane::horizontal(0.0)),
            thickness: 0.05,
            self_collision: true,
            collision_passes: 4,
            self_friction: 0.4,
            damping: 0.0,
            inelastic_self_contact: true,
            max_speed: 100.0,
            divergence: 0.5,
        }
    }
}

/// Why a simulation cannot go on.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error, Serialize, Deserialize)]
pub enum Unstable {
    #[error("non-finite vertex state at step {step}")]
    /// A position or velocity stopped being finite.
    NotFinite { step: usize },
    #[error("vertex speed {speed:.2} du/s exceeds {limit:.2} du/s at step {step}: the step blew up")]
    /// A vertex moved faster than the step allows.
    TooFast { step: usize, speed: f64, limit: f64 },
    #[error("projective dynamics did not converge at step {step}: a vertex still moved {moved:.4} du in the last iteration")]
    /// The solver's iterations did not converge.
    NotConverged { step: usize, moved: f64 },
    #[error("not lying at rest on the ground after {seconds:.1} s (RMS speed {speed:.3} du/s, at rest below {limit}): raise settle_time")]
    /// The cloth was to come to rest within a time (the labels' fall before the examples) and
    /// did not.
    StillMoving { seconds: f64, speed: f64, limit: f64 },
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
/// What one step did.
pub struct StepStats {
    /// Solver iterations used.
    pub iterations: usize,
    /// Whether the solver converged within its iterations.
    pub converged: bool,
    pub(crate) ground_contacts: usize,
    /// Vertex-triangle contacts resolved this step.
    pub self_contacts: usize,
}

/// A cloth simulation (projective dynamics, optional self-collision, a ground plane).
pub struct ClothSim {
    /// The mesh.
    pub mesh: ClothMesh,
    /// The fabric's material.
    pub fabric: Fabric,
    /// The simulator's settings.
    pub settings: Settings,
    /// Vertex positions.
    pub x: Vec<V3>,
    /// Vertex velocities.
    pub v: Vec<V3>,
    /// Steps taken so far.
    pub steps: usize,
    /// Seconds spent in the projective-dynamics solve and in self-collision (for benches).
    pub phase_seconds: [f64; 2],
    system: PdSystem,
    /// The same system with the vertices lying on the ground held too (built on first contact;
    /// refactored only when that set changes).
    grounded: Option<PdSystem>,
    mass: Vec<f64>,
    /// 1 / mass, 0 for attached vertices (they do not yield to contacts); set by `attach`.
    inv_mass: Vec<f64>,
    /// Broad-phase cell of the self-collision grid, from the rest edge lengths.
    collision_cell: f64,
    /// Target of each attached vertex for the next step.
    targets: Vec<Option<V3>>,
}

impl ClothSim {
    /// Starts at the rest shape (or `positions`), at rest.
    pub fn new(mesh: ClothMesh, fabric: Fabric, settings: Settings, positions: Option<Vec<V3>>) -> ClothSim {
        let x = positions.unwrap_or_else(|| mesh.rest.clone());
        assert_eq!(x.len(), mesh.vertex_count());
        let system = PdSystem::new(&mesh, &fabric, settings.dt);
        let mass: Vec<f64> = mesh.vertex_areas().iter().map(|a| a * fabric.density).collect();
        let inv_mass = mass.iter().map(|m| 1.0 / m.max(1e-12)).collect();
        let collision_cell = mesh.mean_edge_length().max(2.0 * settings.thickness);
        let n = x.len();
        ClothSim {
            mesh,
            fabric,
            settings,
            v: vec![V3::zeros(); n],
            x,
            steps: 0,
            phase_seconds: [0.0; 2],
            system,
            grounded: None,
            mass,
            inv_mass,
            collision_cell,
            targets: vec![None; n],
        }
    }

    /// Lumped vertex masses.
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Attaches vertices to targets (replacing any earlier attachments); an empty list releases
    /// the cloth. The factorization is redone only when the set of vertices changes.
    pub fn attach(&mut self, attachments: &[(usize, V3)]) {
        self.targets = vec![None; self.x.len()];
        for &(i, p) in attachments {
            self.targets[i] = Some(p);
        }
        let pinned: Vec<bool> = self.targets.iter().map(|t| t.is_some()).collect();
        for (i, w) in self.inv_mass.iter_mut().enumerate() {
            *w = if pinned[i] { 0.0 } else { 1.0 / self.mass[i].max(1e-12) };
        }
        self.system.set_pinned(&pinned);
    }

    /// Moves the targets of the attached vertices without changing which are attached.
    pub fn move_attachments(&mut self, targets: &[(usize, V3)]) {
        for &(i, p) in targets {
            assert!(self.targets[i].is_some(), "vertex {i} is not attached");
            self.targets[i] = Some(p);
        }
    }

    /// Total kinetic energy.
    pub fn kinetic_energy(&self) -> f64 {
        self.v.iter().zip(&self.mass).map(|(v, m)| 0.5 * m * v.norm_squared()).sum()
    }

    /// Elastic (stretch and bending) energy of the current positions.
    pub fn elastic_energy(&self) -> f64 {
        self.system.elastic_energy(&self.x)
    }

    /// Gravitational potential energy, measured from the origin along gravity.
    pub fn potential_energy(&self) -> f64 {
        let g = V3::from(self.settings.gravity);
        -self.x.iter().zip(&self.mass).map(|(p, m)| m * g.dot(p)).sum::<f64>()
    }

    /// Fastest vertex speed.
    pub fn max_speed(&self) -> f64 {
        self.v.iter().map(|v| v.norm()).fold(0.0, f64::max)
    }

    /// Advances one time step.
    pub fn step(&mut self) -> Result<StepStats, Unstable> {
        let dt = self.settings.dt;
        let n = self.x.len();
        let solve_clock = std::time::Instant::now();
        let gravity = V3::from(self.settings.gravity);
        let start = self.x.clone();
        let pinned = self.system.pinned().to_vec();
        let predicted: Vec<V3> = (0..n).map(|i| start[i] + self.v[i] * dt + gravity * (dt * dt)).collect();
        let mut x: Vec<V3> = (0..n).map(|i| self.targets[i].unwrap_or(predicted[i])).collect();
        let margin = 0.5 * self.settings.thickness;
        let mut pushed = vec![0.0; n];
        if let Some(plane) = &self.settings.ground {
            clamp_to_plane(plane, margin, &mut x, &pinned, &mut pushed);
        }
        let constant = self.system.constant_rhs(&predicted, &x);
        let mut stats = StepStats::default();
        let mut previous = x.clone();
        // The first solve is free (only the attachments held). Where it ends below the ground,
        // the ground holds the vertex: on the plane, its slide along it cut by friction. The
        // rest of the iterations solve with those vertices held there, so the cloth around them
        // relaxes against where they really are. (Clamping them after every solve instead left
        // the solve's fixed point off the constrained one, and that slip added energy: a
        // released fold on the ground gained up to 40 % and sprang back open; in the air, with
        // no ground, the same fold's energy never grew.)
        self.system.iterate(&constant, &mut x);
        stats.iterations = 1;
        let on_ground = match &self.settings.ground {
            Some(plane) => {
                clamp_to_plane(plane, margin, &mut x, &pinned, &mut pushed);
                apply_friction(plane, self.fabric.friction, &start, &mut x, &pushed);
                pushed.iter().any(|&p| p > 0.0)
            }
            None => false,
        };
        let mut moved = x.iter().zip(&previous).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
        previous.copy_from_slice(&x);
        let system = if on_ground {
            let grounded = self.grounded.get_or_insert_with(|| PdSystem::new(&self.mesh, &self.fabric, dt));
            let holds: Vec<bool> = (0..n).map(|i| pinned[i] || pushed[i] > 0.0).collect();
            grounded.set_pinned(&holds);
            grounded
        } else {
            &mut self.system
        };
        let constant = if on_ground { system.constant_rhs(&predicted, &x) } else { constant };
        let mut late = vec![0.0; n];
        for _ in 1..self.settings.iterations {
            if moved < self.settings.tolerance {
                stats.converged = true;
                break;
            }
            system.iterate(&constant, &mut x);
            if let Some(plane) = &self.settings.ground {
                // Vertices the later iterations bring to the ground are clamped (few: the
                // first solve makes most of the step's motion).
                clamp_to_plane(plane, margin, &mut x, system.pinned(), &mut late);
                apply_friction(plane, self.fabric.friction, &start, &mut x, &late);
                for (p, l) in pushed.iter_mut().zip(&late) {
                    *p = p.max(*l);
                }
            }
            // Converged once the iterate (after contact) stops moving.
            moved = x.iter().zip(&previous).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
            previous.copy_from_slice(&x);
            stats.iterations += 1;
        }
        stats.converged |= moved < self.settings.tolerance;
        if !moved.is_finite() || x.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Unstable::NotFinite { step: self.steps });
        }
        if moved > self.settings.divergence {
            return Err(Unstable::NotConverged { step: self.steps, moved });
        }
        stats.ground_contacts = pushed.iter().filter(|&&p| p > 0.0).count();
        self.phase_seconds[0] += solve_clock.elapsed().as_secs_f64();
        let clock = std::time::Instant::now();
        let before_contact = (self.settings.self_collision && self.settings.inelastic_self_contact).then(|| x.clone());
        if self.settings.self_collision {
            stats.self_contacts = resolve_self_collisions(
                &self.mesh,
                &start,
                &mut x,
                &self.inv_mass,
                &pinned,
                self.collision_cell,
                self.settings.thickness,
                self.settings.collision_passes,
                self.settings.self_friction,
                self.settings.ground.as_ref().map(|p| (p, margin)),
            );
        }
        self.phase_seconds[1] += clock.elapsed().as_secs_f64();
        // As in position-based dynamics, velocity is the step's displacement, contact pushes
        // included: a pair pushed apart moves apart instead of being pressed together again.
        let keep = (1.0 - self.settings.damping * dt).max(0.0);
        for i in 0..n {
            self.v[i] = (x[i] - start[i]) * (keep / dt);
        }
        if let Some(before) = &before_contact {
            for i in 0..n {
                self.v[i] = inelastic(self.v[i], (before[i] - start[i]) * (keep / dt), x[i] - before[i]);
            }
        }
        let fastest = self.max_speed();
        self.x = x;
        self.steps += 1;
        if !fastest.is_finite() {
            return Err(Unstable::NotFinite { step: self.steps - 1 });
        }
        if fastest > self.settings.max_speed {
            return Err(Unstable::TooFast { step: self.steps - 1, speed: fastest, limit: self.settings.max_speed });
        }
        Ok(stats)
    }

    /// Largest relative edge stretch `|l − L| / L` over all edges.
    pub fn max_edge_strain(&self) -> f64 {
        self.mesh
            .edges
            .iter()
            .map(|e| {
                let rest = (self.mesh.rest[e.v[1] as usize] - self.mesh.rest[e.v[0] as usize]).norm();
                let now = (self.x[e.v[1] as usize] - self.x[e.v[0] as usize]).norm();
                (now - rest).abs() / rest
            })
            .fold(0.0, f64::max)
    }
}

/// The velocity `v` of a vertex whose contact correction was `correction`, `before` its velocity
/// without it: along the correction, the larger of its own separating speed and rest, never
/// more than the full correction gives.
fn inelastic(v: V3, before: V3, correction: V3) -> V3 {
    let len = correction.norm();
    if len <= 1e-15 {
        return v;
    }
    let n = correction / len;
    let (full, own) = (v.dot(&n), before.dot(&n));
    v + n * (full.min(own.max(0.0)) - full)
}
