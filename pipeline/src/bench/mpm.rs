//! `contactforge bench-mpm`: MLS-MPM throughput in particle-steps per CPU-second on the issue's
//! scene (about 10k particles, 64^3 grid, fixed-corotated with plasticity, f32), and the same
//! scene in Taichi's CPU backend in the same run (scripts/bench_taichi_mpm.py).

use crate::measure::cpu_seconds;
use contactforge_stages::mpm::fill::lattice_box;
use contactforge_stages::mpm::{Material, Settings, Simulation};
use std::time::Instant;

pub struct BenchMpm {
    pub steps: usize,
    pub threads: usize,
}

const WARMUP: usize = 50;

fn scene() -> (Simulation, Material, Settings) {
    let material = Material { youngs: 5e3, poisson: 0.2, density: 1.0, yield_stress: Some(100.0) };
    let settings = Settings::default();
    // A 0.17 m cube, 2 particles per cell and axis (8 per cell): 22^3 = 10,648 particles,
    // dropped from 3 cm above the ground so it lands, flattens and yields during the run.
    let filled = lattice_box([0.415, 0.08, 0.415], [0.585, 0.25, 0.585], 1.0 / 128.0);
    let mut sim = Simulation::new(&filled.positions, filled.particle_volume, material, settings.clone()).expect("benchmark scene is valid");
    sim.set_dt(1e-4).expect("1e-4 s is within the CFL limit");
    (sim, material, settings)
}

/// Runs `steps` steps on `threads` threads; returns (CPU seconds, wall seconds, mean height).
fn run_ours(steps: usize, threads: usize) -> anyhow::Result<(f64, f64, f64, usize)> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let (mut sim, _, _) = scene();
        for _ in 0..WARMUP {
            sim.step()?;
        }
        let (c0, w0) = (cpu_seconds(libc::RUSAGE_SELF), Instant::now());
        for _ in 0..steps {
            sim.step()?;
        }
        let cpu = cpu_seconds(libc::RUSAGE_SELF) - c0;
        if threads == 1 {
            let names = ["sort", "activate", "scatter", "grid", "gather", "tracers"];
            let total: f64 = sim.phase_seconds.iter().sum();
            let parts: Vec<String> = names.iter().zip(sim.phase_seconds).map(|(n, s)| format!("{n} {:.0} %", 100.0 * s / total)).collect();
            println!("  (time per phase: {})", parts.join(", "));
        }
        let height = sim.particles.iter().map(|p| p.x[1] as f64).sum::<f64>() / sim.particles.len() as f64;
        Ok((cpu, w0.elapsed().as_secs_f64(), height, sim.particles.len()))
    })
}

pub fn bench_mpm(b: &BenchMpm) -> anyhow::Result<()> {
    if b.steps == 0 {
        return super::mpm_labels::label_cost();
    }
    let (sim, material, settings) = scene();
    let count = sim.particles.len();
    println!("MLS-MPM: {count} particles, {}^3 grid, fixed-corotated + von Mises plasticity (E {}, nu {}, yield {}), f32, dt {:e} s, {} steps after {WARMUP} warm-up",
        settings.grid, material.youngs, material.poisson, material.yield_stress.unwrap_or(0.0), sim.dt, b.steps);
    let (cpu1, wall1, h1, _) = run_ours(b.steps, 1)?;
    let ours = (count * b.steps) as f64 / cpu1;
    println!(
        "  contactforge, 1 thread: {:.2} M particle-steps per CPU-second ({:.2} ms per step, target >= 2.5 M)",
        ours / 1e6,
        wall1 * 1e3 / b.steps as f64
    );
    if b.threads > 1 {
        let (cpu, wall, _, _) = run_ours(b.steps, b.threads)?;
        println!(
            "  contactforge, {} threads: {:.2} M particle-steps per CPU-second, {:.2} ms per step ({:.2}x the 1-thread wall time)",
            b.threads,
            (count * b.steps) as f64 / cpu / 1e6,
            wall * 1e3 / b.steps as f64,
            wall1 / wall
        );
    }

    let job = serde_json::json!({
        "grid": settings.grid, "dt": sim.dt, "steps": b.steps, "warmup": WARMUP, "threads": 1,
        "positions": sim.particles.iter().map(|p| [p.x[0], p.x[1], p.x[2]]).collect::<Vec<_>>(),
        "particle_volume": sim.particle_volume, "density": material.density, "youngs": material.youngs,
        "poisson": material.poisson, "yield_stress": material.yield_stress.unwrap_or(f64::INFINITY),
        "ground": settings.ground.unwrap_or(-1.0), "friction": settings.friction, "gravity": settings.gravity,
    });
    let r = match crate::bench::reference_script("bench_taichi_mpm.py", &job)? {
        Ok(r) => r,
        Err(why) => {
            println!("  Taichi: not measured ({why}); scripts/bench.sh mpm installs it");
            return super::mpm_labels::label_cost();
        }
    };
    let theirs = r["particle_steps_per_cpu_s"].as_f64().unwrap_or(f64::NAN);
    println!(
        "  Taichi {} CPU backend, 1 thread: {:.2} M particle-steps per CPU-second ({:.2} ms per step)",
        r["taichi"].as_str().unwrap_or("?"),
        theirs / 1e6,
        r["wall_s"].as_f64().unwrap_or(f64::NAN) * 1e3 / b.steps as f64
    );
    println!("  ratio ours / Taichi: {:.2}x (target >= 5x)", ours / theirs);
    println!(
        "  same physics check: mean particle height at the end {h1:.5} m (ours) vs {:.5} m (Taichi)",
        r["com_height"].as_f64().unwrap_or(f64::NAN)
    );
    super::mpm_labels::label_cost()
}
