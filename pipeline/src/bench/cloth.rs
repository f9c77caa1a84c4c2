//! `contactforge bench-cloth`: cloth simulation speed on the garments — a T-shirt of
//! about 1.5k vertices and a 3.5k-vertex garment, both with self-collision — in milliseconds per
//! step and vertex-iterations per CPU-second on one thread, and CPU-seconds per labelled example.
//! DiffCloth reports 164 ms per step on a 1.4k-vertex shirt with self-collision (DESIGN.md §5).

use crate::measure::cpu_seconds;
use contactforge_stages::cloth::garment::{outline_mesh, prepare, GarmentParams, Outline};
use contactforge_stages::cloth::{ClothMesh, ClothSim, Fabric, Settings, V3};
use std::path::{Path, PathBuf};

pub struct BenchCloth {
    pub garments: Option<PathBuf>,
    pub steps: usize,
    /// Garment files labelled (decimated to 1.5k vertices).
    pub label_garments: Vec<String>,
    /// Labelled examples per garment.
    pub examples: usize,
    /// Whether to compare the defaults with the dt/4, 3x-iterations reference.
    pub convergence: bool,
}

const DIFFCLOTH_MS_PER_STEP: f64 = 164.0;
const TARGET_MS_PER_STEP: f64 = 16.0;

/// A garment file decimated to `vertices`, or (without the file) a procedural outline with a
/// lattice fine enough to reach about that many vertices.
fn garment(dir: Option<&Path>, file: &str, fallback: Outline, vertices: usize) -> anyhow::Result<(String, ClothMesh)> {
    let params = GarmentParams { max_vertices: vertices, ..GarmentParams::default() };
    if let Some(path) = dir.map(|d| d.join(file)).filter(|p| p.exists()) {
        let mesh = crate::input::python::load_mesh_welded(&path)?;
        let v: Vec<V3> = mesh.vertices.iter().map(|p| V3::new(p[0], p[1], p[2])).collect();
        let prepared = prepare(&v, &mesh.faces, &params).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        return Ok((format!("{} ({})", file, path.display()), prepared));
    }
    // Vertex density of the triangle lattice is 2 / (sqrt(3) s^2) per unit area.
    let (v, f) = outline_mesh(fallback, 10.0, 0.3);
    let coarse = prepare(&v, &f, &GarmentParams { max_vertices: usize::MAX, ..params.clone() }).map_err(|e| anyhow::anyhow!("{e}"))?;
    let spacing = 0.3 * (coarse.vertex_count() as f64 / vertices as f64).sqrt() * 0.98;
    let (v, f) = outline_mesh(fallback, 10.0, spacing);
    let mesh = prepare(&v, &f, &params).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((format!("procedural {} (spacing {spacing:.3} du)", fallback.name()), mesh))
}

/// Drops the garment (as laid front up, still 3D) onto the ground from 0.5 du with
/// self-collision, on one thread: its layers fall onto each other, so contacts are many.
fn time_drop(mesh: &ClothMesh, steps: usize) -> anyhow::Result<()> {
    let settings = Settings::default();
    let lift = V3::new(0.0, 0.5 - mesh.rest.iter().map(|p| p.y).fold(f64::INFINITY, f64::min), 0.0);
    let start: Vec<V3> = mesh.rest.iter().map(|p| p + lift).collect();
    let fabric = Fabric { density: 0.2, stretch: 1000.0, bend: 0.05, friction: 0.5 };
    let mut sim = ClothSim::new(mesh.clone(), fabric, settings.clone(), Some(start));
    let (mut iterations, mut contacts) = (0usize, 0usize);
    let cpu0 = cpu_seconds(libc::RUSAGE_THREAD);
    let wall = std::time::Instant::now();
    for _ in 0..steps {
        let s = sim.step()?;
        iterations += s.iterations;
        contacts += s.self_contacts;
    }
    let cpu = cpu_seconds(libc::RUSAGE_THREAD) - cpu0;
    let ms = wall.elapsed().as_secs_f64() * 1e3 / steps as f64;
    let n = mesh.vertex_count();
    println!(
        "  {ms:.2} ms per step ({:.1} PD iterations, {:.0} self-contacts per step; {:.0} % solve, {:.0} % self-collision), dt {:.4} s",
        iterations as f64 / steps as f64,
        contacts as f64 / steps as f64,
        100.0 * sim.phase_seconds[0] / (sim.phase_seconds[0] + sim.phase_seconds[1]),
        100.0 * sim.phase_seconds[1] / (sim.phase_seconds[0] + sim.phase_seconds[1]),
        settings.dt
    );
    println!(
        "  {:.2} M vertex-iterations per CPU-second, {:.2} M vertex-steps per CPU-second (XPBD on CPU: 0.09 M vertex-substeps)",
        (n * iterations) as f64 / cpu / 1e6,
        (n * steps) as f64 / cpu / 1e6
    );
    println!(
        "  vs DiffCloth's {DIFFCLOTH_MS_PER_STEP} ms per step on a 1.4k-vertex shirt: {:.1}x faster per step, {:.1}x per vertex (target <= {TARGET_MS_PER_STEP} ms per step at 1.5k)",
        DIFFCLOTH_MS_PER_STEP / ms,
        DIFFCLOTH_MS_PER_STEP / 1400.0 / (ms / n as f64)
    );
    Ok(())
}

pub fn bench_cloth(b: &BenchCloth) -> anyhow::Result<()> {
    let default_dir = PathBuf::from("../shared/assets/garments");
    let dir = b.garments.clone().or_else(|| default_dir.exists().then_some(default_dir));
    let shirt = garment(dir.as_deref(), "tshirt.obj", Outline::Tshirt, 1500)?;
    let big = garment(dir.as_deref(), "dress.obj", Outline::Rectangle, 3500)?;
    for (name, mesh) in [&shirt, &big] {
        println!(
            "cloth: {name}, {} vertices, {} triangles, self-collision on, {} steps, one thread",
            mesh.vertex_count(),
            mesh.triangles.len(),
            b.steps
        );
        time_drop(mesh, b.steps)?;
    }
    // Labelled examples at the defaults and at the rest and self-contact options, with the
    // defaults' convergence.
    let mut labelled = Vec::new();
    for file in &b.label_garments {
        labelled.push(if file == "tshirt.obj" { shirt.clone() } else { garment(dir.as_deref(), file, Outline::Tshirt, 1500)? });
    }
    super::cloth_labels::label_cost(&labelled, b.examples, b.convergence)
}
