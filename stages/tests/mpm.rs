//! Physical checks of the MLS-MPM simulator: contact with the ground, beam theory, plastic versus
//! elastic recovery, momentum conservation and thread-count independence.

use contactforge_stages::mpm::fill::lattice_box;
use contactforge_stages::mpm::{Fixed, Material, Push, Real, Settings, Simulation, Vec3};

fn elastic(youngs: f64) -> Material {
    Material { youngs, poisson: 0.2, density: 1.0, yield_stress: None }
}

fn block(lo: [f64; 3], hi: [f64; 3], per_axis_and_cell: f64, material: Material, settings: Settings) -> Simulation {
    let spacing = 1.0 / settings.grid as f64 / per_axis_and_cell;
    let filled = lattice_box(lo, hi, spacing);
    Simulation::new(&filled.positions, filled.particle_volume, material, settings).unwrap()
}

fn run_for(sim: &mut Simulation, seconds: f64) -> f64 {
    let mut lowest = f64::MAX;
    let end = sim.time + seconds;
    while sim.time < end {
        sim.step().unwrap();
        lowest = lowest.min(sim.particles.iter().map(|p| p.x[1] as f64).fold(f64::MAX, f64::min));
    }
    lowest
}

#[test]
fn dropped_cube_comes_to_rest_on_the_ground_and_keeps_its_mass() {
    let ground = 0.05;
    let settings = Settings { ground: Some(ground), friction: 0.5, damping: 8.0, ..Settings::default() };
    let mut sim = block([0.42, 0.1, 0.42], [0.58, 0.26, 0.58], 2.0, elastic(1e3), settings);
    let mass = sim.total_mass();
    let count = sim.particles.len();
    let dx = sim.grid.dx as f64;
    let mut lowest = f64::MAX;
    let mut last_energy = 0.0;
    while sim.time < 0.8 {
        last_energy = sim.step().unwrap().kinetic_energy;
        lowest = lowest.min(sim.particles.iter().map(|p| p.x[1] as f64).fold(f64::MAX, f64::min));
        // The grid receives exactly the particles' mass every step (B-spline partition of unity).
        let grid_mass = sim.grid_mass();
        assert!((grid_mass - mass).abs() < 1e-4 * mass, "grid mass {grid_mass} vs particles {mass}");
    }
    assert_eq!(sim.particles.len(), count);
    // Falling 5 cm gives 0.05 g m of energy to dissipate; at rest almost none is left.
    let dropped = mass * 9.8 * 0.05;
    assert!(last_energy < 1e-4 * dropped, "still moving: kinetic energy {last_energy:e} vs {dropped:e} released");
    assert!(lowest > ground - 0.5 * dx, "a particle reached {lowest}, below the ground at {ground} by more than half a cell");
    let mean_j: f64 = sim.particles.iter().map(|p| p.f().determinant() as f64).sum::<f64>() / count as f64;
    assert!((mean_j - 1.0).abs() < 0.02, "mean volume ratio {mean_j}");
}

fn cantilever_error(grid: usize, h_cells: f64, length_cells: f64) -> f64 {
    let settings = Settings { grid, ground: None, gravity: [0.0; 3], damping: 0.0, max_dt: 1.0, ..Settings::default() };
    let dx = 1.0 / grid as f64;
    let (h, length) = (h_cells * dx, length_cells * dx);
    // The clamp holds grid nodes up to and including x = clamp, a node position.
    let clamp = 10.0 * dx;
    let (lo, hi) = ([clamp - 6.0 * dx, 0.5 - h / 2.0, 0.5 - h / 2.0], [clamp + length, 0.5 + h / 2.0, 0.5 + h / 2.0]);
    let youngs = 1e4;
    let material = elastic(youngs);
    let mut sim = block(lo, hi, 2.0, material, settings);
    sim.fixed.push(Fixed { lo: [0.0; 3], hi: [clamp, 1.0, 1.0] });
    let inertia = h.powi(4) / 12.0;
    let expected = 0.01 * length;
    let force = 3.0 * youngs * inertia * expected / length.powi(3);
    // Critical damping of the first bending mode: the bar settles in about a period.
    let area = h * h;
    let omega = 1.875f64.powi(2) * (youngs * inertia / (material.density * area * length.powi(4))).sqrt();
    sim.settings.damping = 2.0 * omega;
    let tip_x = sim.particles.iter().map(|p| p.x[0] as f64).fold(f64::MIN, f64::max);
    for p in sim.particles.iter_mut() {
        p.pushed = (p.x[0] as f64) > tip_x - dx;
    }
    let mean_tip_y = |s: &Simulation| {
        let y: Vec<f64> = s.particles.iter().filter(|p| p.pushed).map(|p| p.x[1] as f64).collect();
        y.iter().sum::<f64>() / y.len() as f64
    };
    let rest_y = mean_tip_y(&sim);
    sim.push = Some(Push::constant(Vec3::new(0.0, -force as Real, 0.0), 0.0, f64::INFINITY));
    run_for(&mut sim, 12.0 / omega);
    let deflection = rest_y - mean_tip_y(&sim);
    let error = (deflection - expected).abs() / expected;
    println!(
        "grid {grid} h {h_cells} L {length_cells}: tip deflection {deflection:.5} m, Euler-Bernoulli {expected:.5} m, error {:.1} %",
        100.0 * error
    );
    error
}

#[test]
fn cantilever_tip_deflection_matches_beam_theory() {
    // A bar 3 cells thick and 24 long (L/h = 8, so shear adds only about 1 %).
    let error = cantilever_error(64, 3.0, 24.0);
    assert!(error < 0.10, "tip deflection off beam theory by {:.1} %", 100.0 * error);
}

/// Pushes the middle of a resting cube's top face down for a while, lets go, and returns
/// (deepest dent, dent after relaxing) in metres. The dent is measured against points near the
/// top face's edges, so a rebound of the whole body does not count.
fn dent(material: Material) -> (f64, f64) {
    let settings = Settings { ground: Some(0.05), friction: 0.5, damping: 10.0, ..Settings::default() };
    let top = 0.21;
    let mut sim = block([0.42, 0.05, 0.42], [0.58, top, 0.58], 2.0, material, settings);
    let dx = sim.grid.dx as f64;
    sim.tracers.push(Vec3::new(0.5, top as Real, 0.5));
    for (ox, oz) in [(-0.07, 0.0), (0.07, 0.0), (0.0, -0.07), (0.0, 0.07)] {
        sim.tracers.push(Vec3::new((0.5 + ox) as Real, top as Real, (0.5 + oz) as Real));
    }
    let depth = |s: &Simulation| s.tracers[1..].iter().map(|t| t[1] as f64).sum::<f64>() / 4.0 - s.tracers[0][1] as f64;
    run_for(&mut sim, 0.15);
    let rest = depth(&sim);
    for p in sim.particles.iter_mut() {
        let (rx, rz) = (p.x[0] as f64 - 0.5, p.x[2] as f64 - 0.5);
        p.pushed = rx * rx + rz * rz < 0.03 * 0.03 && p.x[1] as f64 > top - 1.5 * dx;
    }
    sim.push = Some(Push::constant(Vec3::new(0.0, -0.8, 0.0), sim.time, sim.time + 0.1));
    let mut deepest: f64 = 0.0;
    while sim.time < 0.25 {
        sim.step().unwrap();
        deepest = deepest.max(depth(&sim) - rest);
    }
    run_for(&mut sim, 0.3);
    (deepest, depth(&sim) - rest)
}

#[test]
fn plastic_cube_keeps_a_dent_and_elastic_cube_recovers() {
    let (elastic_max, elastic_left) = dent(elastic(1e3));
    let (plastic_max, plastic_left) = dent(Material { yield_stress: Some(60.0), ..elastic(1e3) });
    println!("elastic: dent {elastic_max:.4} m, left {elastic_left:.4} m; plastic: dent {plastic_max:.4} m, left {plastic_left:.4} m");
    let half_cell = 0.5 / 64.0;
    assert!(elastic_max > half_cell && plastic_max > half_cell, "the push should dent both by more than half a cell");
    assert!(elastic_left.abs() < 0.15 * elastic_max, "elastic cube kept {elastic_left} of a {elastic_max} dent");
    assert!(plastic_left > 0.5 * plastic_max, "plastic cube recovered: {plastic_left} left of {plastic_max}");
}

#[test]
fn isolated_spinning_body_conserves_momentum() {
    let settings = Settings { ground: None, gravity: [0.0; 3], ..Settings::default() };
    let mut sim = block([0.42, 0.45, 0.44], [0.58, 0.55, 0.56], 2.0, elastic(3e3), settings);
    let (v0, omega) = (Vec3::new(0.3, 0.1, -0.2), Vec3::new(0.5, 0.0, 3.0));
    let centre = Vec3::new(0.5, 0.5, 0.5);
    for p in sim.particles.iter_mut() {
        p.v = v0 + omega.cross(&(p.x - centre));
    }
    let (p0, l0) = (sim.momentum(), sim.angular_momentum());
    for _ in 0..400 {
        sim.step().unwrap();
    }
    let (p1, l1) = (sim.momentum(), sim.angular_momentum());
    let mass = sim.total_mass();
    for a in 0..3 {
        assert!((p1[a] - p0[a]).abs() < 1e-5 * mass, "linear momentum {p0:?} -> {p1:?}");
        assert!((l1[a] - l0[a]).abs() < 1e-4 * (l0[0].abs() + l0[1].abs() + l0[2].abs()), "angular momentum {l0:?} -> {l1:?}");
    }
}

#[test]
fn one_and_two_threads_give_identical_bytes() {
    let simulate = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let material = Material { yield_stress: Some(30.0), ..elastic(2e3) };
            let mut sim = block([0.4, 0.08, 0.42], [0.6, 0.2, 0.58], 2.0, material, Settings::default());
            sim.tracers = sim.particles.iter().step_by(7).map(|p| p.x).collect();
            for p in sim.particles.iter_mut() {
                p.pushed = p.x[0] > 0.57;
            }
            sim.push = Some(Push::constant(Vec3::new(-0.3, 0.1, 0.05), 0.0, 0.02));
            for _ in 0..300 {
                sim.step().unwrap();
            }
            let mut bytes = Vec::new();
            for p in &sim.particles {
                for c in p.x.iter().chain(p.v.iter()).chain(p.h.iter()) {
                    bytes.extend_from_slice(&c.to_le_bytes());
                }
            }
            for t in &sim.tracers {
                for c in t.iter() {
                    bytes.extend_from_slice(&c.to_le_bytes());
                }
            }
            bytes
        })
    };
    assert!(simulate(1) == simulate(2), "thread count changed the simulation");
}

/// A stiff ball rolling without slipping on the ground slows at 5/7 C_rr g (the rolling
/// resistance torque C_rr M g r about the contact point over the inertia 7/5 M r^2 about it),
/// on top of what the grid's ground contact takes anyway (friction acts on every ground node
/// under the ball's stencils, some of which move forward: about 0.16 m/s in the 0.1 s here).
#[test]
fn rolling_resistance_slows_a_rolling_ball_at_five_sevenths_c_rr_g() {
    let ground = 0.05;
    let radius = 0.08;
    let speed_after = |c_rr: f64| {
        let settings = Settings { ground: Some(ground), friction: 0.8, damping: 0.0, rolling_resistance: c_rr, ..Settings::default() };
        let centre = [0.4, ground + radius + 0.25 / 64.0, 0.5];
        let filled = lattice_box(
            [centre[0] - radius, centre[1] - radius, 0.5 - radius],
            [centre[0] + radius, centre[1] + radius, 0.5 + radius],
            0.5 / 64.0,
        );
        let inside: Vec<Vec3> = filled
            .positions
            .iter()
            .copied()
            .filter(|p| {
                ((p[0] as f64 - centre[0]).powi(2) + (p[1] as f64 - centre[1]).powi(2) + (p[2] as f64 - centre[2]).powi(2)).sqrt() <= radius
            })
            .collect();
        let mut sim = Simulation::new(&inside, filled.particle_volume, elastic(2e4), settings).unwrap();
        // Rolling along +x without slipping: v = omega x (x - contact), omega along -z.
        let (v0, omega) = (0.5, 0.5 / radius);
        let spin = nalgebra::Matrix3::new(0.0, omega, 0.0, -omega, 0.0, 0.0, 0.0, 0.0, 0.0).cast::<Real>();
        for p in sim.particles.iter_mut() {
            let r = [p.x[0] as f64 - centre[0], p.x[1] as f64 - centre[1]];
            p.v = Vec3::new((v0 + omega * r[1]) as Real, (-omega * r[0]) as Real, 0.0);
            p.c = spin;
        }
        run_for(&mut sim, 0.1);
        sim.particles.iter().map(|p| p.v[0] as f64).sum::<f64>() / sim.particles.len() as f64
    };
    let (free, resisted) = (speed_after(0.0), speed_after(0.2));
    let expected = 5.0 / 7.0 * 0.2 * 9.8 * 0.1;
    assert!(free > 0.25, "without rolling resistance the ball slowed from 0.5 to {free} m/s");
    let slowed = free - resisted;
    assert!((slowed - expected).abs() < 0.25 * expected, "rolling resistance took {slowed:.4} m/s off, theory {expected:.4}");
}
