//! The MLS-MPM time step (Hu et al. 2018, "A moving least squares material point method"):
//! particle-to-grid with APIC affine momentum, grid update with gravity and boundaries,
//! grid-to-particle with the deformation gradient update and plasticity.

use super::grid::{stencil, Grid, Node};
use super::material::{Constitutive, Material};
use super::resistance::resist;
use super::svd::svd3_warm;
use super::MpmError;
use super::{Mat3, Real, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The simulator's settings.
pub struct Settings {
    /// Grid cells per axis over the unit-cube domain.
    pub grid: usize,
    /// Fraction of the CFL limit dx / wave speed used as the time step.
    pub cfl: f64,
    /// Upper bound on the step (s), so soft materials still resolve contact.
    pub max_dt: f64,
    /// Gravity (domain units/s^2).
    pub gravity: [f64; 3],
    /// Ground plane height (y) in the domain; `None` leaves only the domain walls.
    pub ground: Option<f64>,
    /// Coulomb friction coefficient of the ground.
    pub friction: f64,
    /// Velocity damping rate (1/s) applied on the grid.
    pub damping: f64,
    /// Rolling resistance coefficient of the ground, C_rr (resisting torque C_rr N r).
    pub rolling_resistance: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            grid: 64,
            cfl: 0.5,
            max_dt: 2e-4,
            gravity: [0.0, -9.8, 0.0],
            ground: Some(0.05),
            friction: 0.5,
            damping: 0.0,
            rolling_resistance: 0.0,
        }
    }
}

/// Cells next to each domain face where the walls act; particle stencils never leave the grid.
pub(crate) const WALL_CELLS: usize = 3;

#[derive(Clone, Copy, Debug)]
/// One material point.
pub struct Particle {
    /// Position.
    pub x: Vec3,
    /// Velocity.
    pub v: Vec3,
    /// APIC affine velocity field.
    pub c: Mat3,
    /// Elastic deformation gradient minus the identity. Stored this way because f32 cannot
    /// add a typical per-step strain increment (1e-6) to entries near 1 without losing most of
    /// it: small strains then drift, and stiff bodies come out visibly too soft.
    pub h: Mat3,
    /// Transfer matrix for the next scatter: stress term + m C.
    pub(crate) affine: Mat3,
    /// Right singular vectors of F from the last step, the warm start of the next SVD.
    svd_v: Mat3,
    /// Whether the current push acts on this particle.
    pub pushed: bool,
    /// Index in the positions the simulation was created from (the array gets reordered).
    pub id: u32,
}

impl Particle {
    /// A particle at `x`, at rest and undeformed; `id` is its index in the input positions.
    pub fn at_rest(x: Vec3, id: u32) -> Particle {
        Particle {
            id,
            x,
            v: Vec3::zeros(),
            c: Mat3::zeros(),
            h: Mat3::zeros(),
            affine: Mat3::zeros(),
            svd_v: Mat3::identity(),
            pushed: false,
        }
    }

    /// The elastic deformation gradient F.
    pub fn f(&self) -> Mat3 {
        Mat3::identity() + self.h
    }
}

/// A force spread evenly over the pushed particles between two times.
#[derive(Clone, Copy, Debug)]
pub struct Push {
    pub(crate) total_force: Vec3,
    /// When the push starts (s).
    pub start: f64,
    /// When it ends (s).
    pub until: f64,
    pub(crate) profile: PushProfile,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum PushProfile {
    /// Full force from start to end.
    Constant,
    /// F sin(pi t / T): rises and falls smoothly, so the push launches no shock wave.
    HalfSine,
}

impl Push {
    /// A constant `total_force` from `start` to `until`.
    pub fn constant(total_force: Vec3, start: f64, until: f64) -> Push {
        Push { total_force, start, until, profile: PushProfile::Constant }
    }

    /// The force at time t (zero outside the push).
    pub fn at(&self, t: f64) -> Option<Vec3> {
        if t < self.start || t >= self.until {
            return None;
        }
        Some(match self.profile {
            PushProfile::Constant => self.total_force,
            PushProfile::HalfSine => self.total_force * (std::f64::consts::PI * (t - self.start) / (self.until - self.start)).sin() as Real,
        })
    }
}

/// An axis-aligned region whose grid nodes are held still (a clamp).
#[derive(Clone, Copy, Debug)]
pub struct Fixed {
    /// Lowest corner.
    pub lo: [f64; 3],
    /// Highest corner.
    pub hi: [f64; 3],
}

/// Why a simulation stopped early.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Unstable {
    #[error("non-finite particle state at step {step}")]
    NotFinite { step: u64 },
    #[error(
        "particle speed {speed:.3} exceeds one cell per step ({limit:.3}) at step {step}: the step is too large for this material or force"
    )]
    TooFast { step: u64, speed: f64, limit: f64 },
}

#[derive(Clone, Copy, Debug, Default)]
/// Figures of one step.
pub struct StepStats {
    /// Total kinetic energy of the particles.
    pub kinetic_energy: f64,
    /// Fastest particle speed.
    pub max_speed: f64,
}

#[derive(Clone)]
/// An MLS-MPM simulation: particles of one material on a block grid, with a ground, walls, an optional push and clamps.
pub struct Simulation {
    /// The simulator's settings.
    pub settings: Settings,
    /// The material of every particle.
    pub material: Material,
    constitutive: Constitutive,
    /// The background grid.
    pub grid: Grid,
    /// The particles (reordered by block for locality; `Particle::id` keeps their input index).
    pub particles: Vec<Particle>,
    /// Massless points carried by the grid velocity (the label's surface cloud).
    pub tracers: Vec<Vec3>,
    /// Volume of one particle.
    pub particle_volume: Real,
    pub(crate) particle_mass: Real,
    /// Time step (s).
    pub dt: Real,
    /// Simulated time (s).
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// The push acting, if any.
    pub push: Option<Push>,
    /// Regions held still.
    pub fixed: Vec<Fixed>,
    /// Wall seconds spent per phase: sort, activate, scatter, grid update, gather, tracers.
    pub phase_seconds: [f64; 6],
    sorted: Vec<Particle>,
    order: Vec<u32>,
    counts: Vec<u32>,
}

/// Steps between re-orthonormalizations of the SVD warm starts.
const RENORMALIZE_EVERY: u64 = 16;

/// Steps between physical reorderings of the particle array (see `sort_particles`).
const REORDER_EVERY: u64 = 32;

#[inline(always)]
fn add4(acc: &mut [Real; 4], x: &[Real; 4]) {
    for l in 0..4 {
        acc[l] += x[l];
    }
}

/// A point's quadratic B-spline stencil: fractional offsets (in cells) from the first node,
/// weights per axis, and the node index offsets per axis (see `Grid::stencil_offsets`).
#[inline(always)]
fn particle_stencil(g: &Grid, x: &Vec3) -> (Vec3, [[Real; 3]; 3], [[usize; 3]; 3]) {
    let (mut base, mut fx, mut w) = ([0usize; 3], Vec3::zeros(), [[0.0; 3]; 3]);
    for a in 0..3 {
        (base[a], fx[a], w[a]) = stencil(x[a] * g.inv_dx);
    }
    (fx, w, g.stencil_offsets(base))
}

/// Particles per parallel work item in particle loops; fixed so reductions add in one order.
const CHUNK: usize = 256;

struct SharedNodes(*mut Node);
unsafe impl Send for SharedNodes {}
unsafe impl Sync for SharedNodes {}

impl Simulation {
    /// `particle_volume` is each particle's share of the body's rest volume.
    pub fn new(positions: &[Vec3], particle_volume: f64, material: Material, settings: Settings) -> Result<Simulation, MpmError> {
        material.validate()?;
        let grid = Grid::new(settings.grid);
        let dt = settings.max_dt.min(material.max_dt(grid.dx as f64, settings.cfl));
        if !(dt > 0.0) {
            return Err(MpmError::Setup(format!("no stable time step for {material:?}")));
        }
        let lo = (WALL_CELLS as Real) * grid.dx;
        let hi = 1.0 - lo;
        if let Some(p) = positions.iter().find(|p| p.iter().any(|c| !(lo..=hi).contains(c))) {
            return Err(MpmError::Setup(format!("particle at {p:?} lies outside the simulated domain [{lo}, {hi}]^3")));
        }
        Ok(Simulation {
            constitutive: Constitutive::new(&material),
            settings,
            material,
            grid,
            particles: positions.iter().enumerate().map(|(i, &x)| Particle::at_rest(x, i as u32)).collect(),
            tracers: Vec::new(),
            particle_volume: particle_volume as Real,
            particle_mass: (particle_volume * material.density) as Real,
            dt: dt as Real,
            time: 0.0,
            steps: 0,
            push: None,
            fixed: Vec::new(),
            phase_seconds: [0.0; 6],
            sorted: Vec::new(),
            order: Vec::new(),
            counts: Vec::new(),
        })
    }

    /// Overrides the time step; refuses one beyond the CFL limit of the material.
    pub fn set_dt(&mut self, dt: f64) -> Result<(), MpmError> {
        let limit = self.material.max_dt(self.grid.dx as f64, 1.0);
        if !(dt > 0.0 && dt <= limit) {
            return Err(MpmError::Setup(format!(
                "time step {dt:e} s breaks the CFL limit {limit:e} s (dx {}, wave speed {:.3})",
                self.grid.dx,
                self.material.wave_speed()
            )));
        }
        self.dt = dt as Real;
        Ok(())
    }

    /// Total particle mass.
    pub fn total_mass(&self) -> f64 {
        self.particles.len() as f64 * self.particle_mass as f64
    }

    /// Advances one step; returns kinetic energy and the fastest particle, or why it blew up.
    pub fn step(&mut self) -> Result<StepStats, Unstable> {
        let mut clock = std::time::Instant::now();
        let mut lap = |phase: usize, seconds: &mut [f64; 6]| {
            let now = std::time::Instant::now();
            seconds[phase] += (now - clock).as_secs_f64();
            clock = now;
        };
        self.sort_particles();
        lap(0, &mut self.phase_seconds);
        self.activate_blocks();
        lap(1, &mut self.phase_seconds);
        self.scatter();
        lap(2, &mut self.phase_seconds);
        self.update_grid();
        lap(3, &mut self.phase_seconds);
        let stats = self.gather();
        self.resist();
        lap(4, &mut self.phase_seconds);
        self.advect_tracers();
        lap(5, &mut self.phase_seconds);
        self.time += self.dt as f64;
        self.steps += 1;
        if !(stats.kinetic_energy.is_finite() && stats.max_speed.is_finite()) {
            return Err(Unstable::NotFinite { step: self.steps });
        }
        let limit = (self.grid.dx / self.dt) as f64;
        if stats.max_speed > limit {
            return Err(Unstable::TooFast { step: self.steps, speed: stats.max_speed, limit });
        }
        Ok(stats)
    }

    #[inline(always)]
    fn base_block(&self, x: &Vec3) -> usize {
        let g = &self.grid;
        let base = [0, 1, 2].map(|a| stencil(x[a] * g.inv_dx).0);
        g.block_of(base)
    }

    /// Stable counting sort of particle indices by the block their stencil starts in, so each
    /// block's particles form one run of `order` (in a thread-independent order) for the
    /// scatter. Every REORDER_EVERY steps the particles themselves are moved into that order,
    /// which keeps the scatter's memory access local without copying them every step.
    fn sort_particles(&mut self) {
        let blocks = self.grid.nb.pow(3);
        self.counts.clear();
        self.counts.resize(blocks + 1, 0);
        let keys: Vec<u32> = self.particles.par_iter().with_min_len(CHUNK).map(|p| self.base_block(&p.x) as u32).collect();
        for &k in &keys {
            self.counts[k as usize + 1] += 1;
        }
        for b in 0..blocks {
            self.counts[b + 1] += self.counts[b];
        }
        let mut next = self.counts.clone();
        self.order.clear();
        self.order.resize(self.particles.len(), 0);
        for (i, &k) in keys.iter().enumerate() {
            let slot = &mut next[k as usize];
            self.order[*slot as usize] = i as u32;
            *slot += 1;
        }
        if self.steps.is_multiple_of(REORDER_EVERY) {
            self.sorted.clear();
            self.sorted.extend(self.order.iter().map(|&i| self.particles[i as usize]));
            std::mem::swap(&mut self.particles, &mut self.sorted);
            self.order.iter_mut().enumerate().for_each(|(i, o)| *o = i as u32);
        }
    }

    fn activate_blocks(&mut self) {
        let blocks = self.grid.nb.pow(3);
        for b in 0..blocks {
            if self.counts[b + 1] > self.counts[b] {
                self.grid.mark_stencil(b);
            }
        }
        for t in 0..self.tracers.len() {
            let b = self.base_block(&self.tracers[t]);
            self.grid.mark_stencil(b);
        }
        self.grid.activate_marked();
    }

    fn scatter(&mut self) {
        let g = &self.grid;
        let (dx, dt) = (g.dx, self.dt);
        let mass = self.particle_mass;
        let push_force = self.push.and_then(|p| p.at(self.time)).map(|f| {
            let n = self.particles.iter().filter(|q| q.pushed).count().max(1);
            f / n as Real
        });
        let blocks = g.nb.pow(3);
        let mut by_colour: [Vec<(u32, u32)>; 8] = Default::default();
        for b in 0..blocks {
            let (s, e) = (self.counts[b], self.counts[b + 1]);
            if e > s {
                by_colour[g.colour(b)].push((s, e));
            }
        }
        let nodes = SharedNodes(self.grid.nodes.as_mut_ptr());
        let nodes = &nodes;
        let grid = &self.grid;
        let particles = &self.particles;
        let order = &self.order;
        for ranges in &by_colour {
            ranges.par_iter().for_each(|&(s, e)| {
                for &pi in &order[s as usize..e as usize] {
                    let p = &particles[pi as usize];
                    let (fx, w, off) = particle_stencil(grid, &p.x);
                    let mut momentum = p.v * mass;
                    if let (true, Some(f)) = (p.pushed, push_force) {
                        momentum += f * dt;
                    }
                    // Contribution at offset o: w * (m v + A (o - fx) dx) = w * (q + A' o). The
                    // fourth lane carries the mass, so each node update is one 4-wide multiply-add.
                    let a = p.affine * dx;
                    let q = momentum - a * fx;
                    let col = |c: usize| [a[(0, c)], a[(1, c)], a[(2, c)], 0.0];
                    let (a0, a1, a2) = (col(0), col(1), col(2));
                    let mut qi = [q[0], q[1], q[2], mass];
                    for i in 0..3 {
                        let mut qij = qi;
                        for j in 0..3 {
                            let wij = w[0][i] * w[1][j];
                            let row = off[0][i] + off[1][j];
                            let mut qk = qij;
                            for k in 0..3 {
                                let wt = wij * w[2][k];
                                // SAFETY: blocks of one colour touch disjoint nodes (see grid.rs),
                                // each block's particles are handled by one thread, and stencils
                                // stay inside the grid (positions are clamped in the gather).
                                let node = unsafe { &mut *nodes.0.add(row + off[2][k]) };
                                for l in 0..4 {
                                    node[l] += wt * qk[l];
                                }
                                add4(&mut qk, &a2);
                            }
                            add4(&mut qij, &a1);
                        }
                        add4(&mut qi, &a0);
                    }
                }
            });
        }
    }

    fn update_grid(&mut self) {
        let n = self.grid.n;
        let dx = self.grid.dx;
        let dt = self.dt;
        let gravity = Vec3::new(self.settings.gravity[0] as Real, self.settings.gravity[1] as Real, self.settings.gravity[2] as Real);
        let decay = (-(self.settings.damping * dt as f64)).exp() as Real;
        let ground = self.settings.ground.map(|h| h as Real);
        let mu = self.settings.friction as Real;
        let fixed: Vec<([Real; 3], [Real; 3])> = self.fixed.iter().map(|f| (f.lo.map(|c| c as Real), f.hi.map(|c| c as Real))).collect();
        let nodes = SharedNodes(self.grid.nodes.as_mut_ptr());
        let nodes = &nodes;
        let grid = &self.grid;
        let active = &grid.active;
        active.par_iter().for_each(|&b| {
            let b = b as usize;
            for l in 0..Grid::BLOCK_NODES {
                let idx = b * Grid::BLOCK_NODES + l;
                // SAFETY: every active block is visited by exactly one task.
                let node = unsafe { &mut *nodes.0.add(idx) };
                if node[3] <= 0.0 {
                    *node = [0.0; 4];
                    continue;
                }
                let ijk = grid.node_coords(b, l);
                let pos = ijk.map(|c| c as Real * dx);
                let mut v = Vec3::new(node[0], node[1], node[2]) / node[3];
                v = (v + gravity * dt) * decay;
                if let Some(h) = ground {
                    if pos[1] <= h && v[1] < 0.0 {
                        let normal_speed = -v[1];
                        v[1] = 0.0;
                        let tangential = v.norm();
                        if tangential > 0.0 {
                            v *= (tangential - mu * normal_speed).max(0.0) / tangential;
                        }
                    }
                }
                for a in 0..3 {
                    if (ijk[a] < WALL_CELLS && v[a] < 0.0) || (ijk[a] + WALL_CELLS >= n && v[a] > 0.0) {
                        v[a] = 0.0;
                    }
                }
                if fixed.iter().any(|(lo, hi)| (0..3).all(|a| pos[a] >= lo[a] && pos[a] <= hi[a])) {
                    v = Vec3::zeros();
                }
                *node = [v[0], v[1], v[2], node[3]];
            }
        });
    }

    fn gather(&mut self) -> StepStats {
        let g = &self.grid;
        let (dx, inv_dx, dt) = (g.dx, g.inv_dx, self.dt);
        let mass = self.particle_mass;
        let stress_scale = -dt * self.particle_volume * 4.0 * inv_dx * inv_dx;
        let model = self.constitutive;
        let (lo, hi) = (dx, (g.n as Real - 2.0) * dx);
        let renormalize = self.steps.is_multiple_of(RENORMALIZE_EVERY);
        let partial: Vec<StepStats> = self
            .particles
            .par_chunks_mut(CHUNK)
            .map(|chunk| {
                let mut stats = StepStats::default();
                for p in chunk {
                    let (fx, w, off) = particle_stencil(g, &p.x);
                    // B = sum w v (o - fx)^T. Summing w v per offset along each axis first
                    // gives v and sum w v o^T from 12 additions a node instead of 24 flops.
                    let mut per_axis = [[[0.0 as Real; 4]; 3]; 3];
                    for i in 0..3 {
                        for j in 0..3 {
                            let wij = w[0][i] * w[1][j];
                            let row = off[0][i] + off[1][j];
                            for k in 0..3 {
                                let node = &g.nodes[row + off[2][k]];
                                let wt = wij * w[2][k];
                                let wv: [Real; 4] = std::array::from_fn(|l| node[l] * wt);
                                add4(&mut per_axis[0][i], &wv);
                                add4(&mut per_axis[1][j], &wv);
                                add4(&mut per_axis[2][k], &wv);
                            }
                        }
                    }
                    let v3 = |a: [Real; 4]| Vec3::new(a[0], a[1], a[2]);
                    let per_axis = per_axis.map(|axis| axis.map(v3));
                    let v = per_axis[0][0] + per_axis[0][1] + per_axis[0][2];
                    let moment = |a: usize| per_axis[a][1] + per_axis[a][2] * 2.0;
                    let b = Mat3::from_columns(&[moment(0), moment(1), moment(2)]) - v * fx.transpose();
                    p.v = v;
                    p.c = b * (4.0 * inv_dx);
                    p.x += v * dt;
                    for a in 0..3 {
                        p.x[a] = p.x[a].clamp(lo, hi);
                    }
                    let grad_v = p.c * dt;
                    p.h += grad_v + grad_v * p.h;
                    let mut f = p.f();
                    let mut svd = svd3_warm(&f, &mut p.svd_v, renormalize);
                    if let Some((projected_f, projected)) = model.plastic_projection(&svd) {
                        p.h = projected_f - Mat3::identity();
                        (f, svd) = (projected_f, projected);
                    }
                    p.affine = model.kirchhoff(&f, &svd) * stress_scale + p.c * mass;
                    let speed = v.norm() as f64;
                    stats.kinetic_energy += 0.5 * mass as f64 * speed * speed;
                    stats.max_speed = if speed.is_nan() { f64::NAN } else { stats.max_speed.max(speed) };
                }
                stats
            })
            .collect();
        partial.iter().fold(StepStats::default(), |acc, s| StepStats {
            kinetic_energy: acc.kinetic_energy + s.kinetic_energy,
            max_speed: if s.max_speed.is_nan() || acc.max_speed.is_nan() { f64::NAN } else { acc.max_speed.max(s.max_speed) },
        })
    }

    /// Rolling resistance (counted in the gather's time).
    fn resist(&mut self) {
        resist(&mut self.particles, &self.settings, 2.0 * self.grid.dx as f64, self.dt as f64, self.particle_mass);
    }

    fn advect_tracers(&mut self) {
        let g = &self.grid;
        let (dx, dt) = (g.dx, self.dt);
        let (lo, hi) = (dx, (g.n as Real - 2.0) * dx);
        self.tracers.par_chunks_mut(CHUNK).for_each(|chunk| {
            for x in chunk {
                let (_, w, off) = particle_stencil(g, x);
                let mut v = [0.0 as Real; 4];
                for i in 0..3 {
                    for j in 0..3 {
                        let wij = w[0][i] * w[1][j];
                        let row = off[0][i] + off[1][j];
                        for k in 0..3 {
                            let node = &g.nodes[row + off[2][k]];
                            let wt = wij * w[2][k];
                            add4(&mut v, &std::array::from_fn(|l| node[l] * wt));
                        }
                    }
                }
                let v = Vec3::new(v[0], v[1], v[2]);
                *x += v * dt;
                for a in 0..3 {
                    x[a] = x[a].clamp(lo, hi);
                }
            }
        });
    }

    /// Mass on the grid's active nodes after the last scatter.
    pub fn grid_mass(&self) -> f64 {
        self.grid
            .active
            .iter()
            .flat_map(|&b| self.grid.nodes[b as usize * Grid::BLOCK_NODES..][..Grid::BLOCK_NODES].iter())
            .map(|n| n[3] as f64)
            .sum()
    }

    /// Total linear momentum of the particles.
    pub fn momentum(&self) -> [f64; 3] {
        let mut m = [0.0; 3];
        for p in &self.particles {
            for a in 0..3 {
                m[a] += (p.v[a] * self.particle_mass) as f64;
            }
        }
        m
    }

    /// Total angular momentum about the origin, including APIC's affine part (m D C^T terms
    /// vanish for quadratic B-splines' D = dx^2/4 I, leaving m (x cross v) + m dx^2/4 eps:C).
    pub fn angular_momentum(&self) -> [f64; 3] {
        let d = (self.grid.dx * self.grid.dx / 4.0) as f64;
        let m = self.particle_mass as f64;
        let mut l = [0.0f64; 3];
        for p in &self.particles {
            let x = p.x.cast::<f64>();
            let v = p.v.cast::<f64>();
            let c = p.c.cast::<f64>();
            let xv = x.cross(&v);
            // Affine part: m D eps_{abc} C_{cb}.
            let spin = [c[(2, 1)] - c[(1, 2)], c[(0, 2)] - c[(2, 0)], c[(1, 0)] - c[(0, 1)]];
            for a in 0..3 {
                l[a] += m * (xv[a] + d * spin[a]);
            }
        }
        l
    }
}
