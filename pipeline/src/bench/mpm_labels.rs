//! The cost and accuracy of labelled deformable examples (part of `bench-mpm`): CPU-s per
//! labelled push at the recipe's defaults next to the earlier defaults (`MpmParams::legacy`),
//! the share of examples that end at rest, and a convergence check of the defaults against a
//! reference with a quarter of the time step and twice the particles, on the same examples.

use crate::measure::{distance, mean_and_p95, one_thread_pool, percent, split_by_work, thread_cpu_seconds};
use contactforge_stages::hand::shapes::{cylinder, sphere};
use contactforge_stages::mpm::labels::{self, rope_mesh, MpmLabels, MpmParams};
use contactforge_stages::procedural::box_mesh;
use contactforge_stages::TriMesh;

/// A measured body: its name, its mesh, and its body radius in the domain (0: the default).
type Body = (&'static str, TriMesh, f64);

/// The bodies measured: a ball (rolls), a box (slides, tips), a can and a rope.
fn bodies() -> Vec<Body> {
    // The recipe's default rope: 0.5 m long, 24 mm thick, filling a ball of half its length.
    vec![
        ("sphere", sphere(0.5), 0.0),
        ("box", box_mesh([0.6, 0.4, 0.5]), 0.0),
        ("cylinder", cylinder(0.3, 0.8), 0.0),
        ("rope", rope_mesh(0.452, 0.024), 0.25),
    ]
}

/// One body's labels at `params`, on one thread, with the CPU seconds they took.
fn label(mesh: &TriMesh, params: &MpmParams, body_radius: f64, seed: u64) -> anyhow::Result<(MpmLabels, f64)> {
    let params = if body_radius > 0.0 { MpmParams { body_radius, ..params.clone() } } else { params.clone() };
    one_thread_pool()?.install(|| {
        let t = thread_cpu_seconds();
        let body = labels::body(mesh, &params, seed).map_err(|e| anyhow::anyhow!("{e}"))?;
        let out = labels::generate(&body, &params, seed + 1);
        Ok((out, thread_cpu_seconds() - t))
    })
}

/// Examples per body and materials (one material per example, so the draws cover the range).
const EXAMPLES: usize = 6;

struct Cost {
    per_example: f64,
    at_rest: usize,
    examples: usize,
}

/// CPU-s per labelled push at `params` over `bodies`, the settles counted at the recipe's one
/// per `examples / materials` pushes; with every body's labels.
fn cost(bodies: &[Body], params: &MpmParams, recipe: &MpmParams) -> anyhow::Result<(Cost, Vec<MpmLabels>)> {
    let probe = MpmParams { examples: EXAMPLES, materials: EXAMPLES, ..params.clone() };
    let (mut cpu, mut examples, mut at_rest, mut all) = (0.0, 0, 0, Vec::new());
    for (i, (_, mesh, radius)) in bodies.iter().enumerate() {
        let (out, seconds) = label(mesh, &probe, *radius, 10 + i as u64)?;
        let (settle_s, push_s) = split_by_work(seconds, out.settle_particle_steps, out.push_particle_steps);
        // Each material here has one push; the recipe settles one per examples / materials.
        cpu += settle_s * recipe.materials as f64 / recipe.examples as f64 + push_s;
        examples += out.examples.len();
        at_rest += out.examples.iter().filter(|x| x.at_rest).count();
        all.push(out);
    }
    Ok((Cost { per_example: cpu / examples.max(1) as f64, at_rest, examples }, all))
}

pub fn label_cost() -> anyhow::Result<()> {
    let defaults = MpmParams::default();
    let legacy = MpmParams::legacy();
    let bodies = bodies();
    println!(
        "\nlabels: {} bodies (sphere, box, cylinder, rope) x {EXAMPLES} pushes, {} particles, {}^3 grid, one thread; settles counted at the recipe's one per {} pushes",
        bodies.len(),
        defaults.particles,
        defaults.grid,
        defaults.examples / defaults.materials
    );
    let (new, labelled) = cost(&bodies, &defaults, &defaults)?;
    // The pushes the defaults leave moving, by name (the legacy settings leave most).
    for ((name, _, _), out) in bodies.iter().zip(&labelled) {
        for x in out.examples.iter().filter(|x| !x.at_rest) {
            let force = x.force.iter().map(|f| f * f).sum::<f64>().sqrt();
            println!(
                "    defaults: still moving at the {:.2} s horizon: {name} push {} (E {:.0}, {}, force {force:.3})",
                defaults.horizon,
                x.example_index,
                x.material.youngs,
                if x.material.yield_stress.is_some() { "plastic" } else { "elastic" }
            );
        }
    }
    let (old, _) = cost(&bodies, &legacy, &defaults)?;
    let share = |c: &Cost| percent(c.at_rest, c.examples);
    println!(
        "  defaults:            {:.2} CPU-s per labelled example, {} of {} at rest ({:.0} %; target <= 1.5 CPU-s, >= 95 % at rest)",
        new.per_example,
        new.at_rest,
        new.examples,
        share(&new)
    );
    println!(
        "  legacy (max_dt 2e-4, no rolling resistance, light relaxation): {:.2} CPU-s per labelled example, {} of {} at rest ({:.0} %)",
        old.per_example,
        old.at_rest,
        old.examples,
        share(&old)
    );
    println!("  ratio legacy / defaults: {:.1}x", old.per_example / new.per_example);
    convergence(&bodies, &defaults, &labelled)
}

/// The defaults against a reference with dt / 4 and 2x particles, example by example: the
/// target clouds' point-by-point distance. The cloud, its clusters, the materials and the pushes
/// come from seeds that do not depend on the particle count, so the examples are the same. The
/// same against dt / 4 alone separates the time step (what the defaults changed) from the
/// particle count (10k, as before).
fn convergence(bodies: &[Body], defaults: &MpmParams, labelled: &[MpmLabels]) -> anyhow::Result<()> {
    let fine_dt =
        MpmParams { examples: EXAMPLES, materials: EXAMPLES, cfl: defaults.cfl / 4.0, max_dt: defaults.max_dt / 4.0, ..defaults.clone() };
    let reference = MpmParams { particles: defaults.particles * 2, ..fine_dt.clone() };
    println!("\nconvergence: the defaults' target clouds, point by point, against the same pushes with dt / 4 and 2x particles (and with dt / 4 alone)");
    let (mut all, mut all_dt, mut moved) = (Vec::new(), Vec::new(), Vec::new());
    for ((i, (name, mesh, radius)), ours) in bodies.iter().enumerate().zip(labelled) {
        let size = 2.0 * if *radius > 0.0 { *radius } else { defaults.body_radius };
        let against = |params: &MpmParams, moved: Option<&mut Vec<f64>>| -> anyhow::Result<Vec<f64>> {
            let (theirs, _) = label(mesh, params, *radius, 10 + i as u64)?;
            let mut distances = Vec::new();
            let mut travelled = Vec::new();
            for x in &ours.examples {
                let Some(r) = theirs.examples.iter().find(|r| r.example_index == x.example_index) else { continue };
                distances.extend(x.target.iter().zip(&r.target).map(|(a, b)| distance(a, b) / size));
                travelled.extend(r.initial.iter().zip(&r.target).map(|(a, b)| distance(a, b) / size));
            }
            if let Some(m) = moved {
                m.extend(travelled);
            }
            Ok(distances)
        };
        let mut d = against(&reference, Some(&mut moved))?;
        let mut d_dt = against(&fine_dt, None)?;
        let ((mean, p95), (mean_dt, p95_dt)) = (mean_and_p95(&mut d), mean_and_p95(&mut d_dt));
        println!(
            "  {name:<9} mean {:.3} %, 95th percentile {:.3} % of its size ({:.4} / {:.4} m); dt / 4 alone: {:.3} % / {:.3} %",
            100.0 * mean,
            100.0 * p95,
            mean * size,
            p95 * size,
            100.0 * mean_dt,
            100.0 * p95_dt
        );
        all.extend(d);
        all_dt.extend(d_dt);
    }
    let ((mean, p95), (mean_dt, p95_dt), (moved_mean, _)) = (mean_and_p95(&mut all), mean_and_p95(&mut all_dt), mean_and_p95(&mut moved));
    println!(
        "  all: mean {:.3} %, 95th percentile {:.3} % of the object's size (target: mean < 1 %); dt / 4 alone {:.3} % / {:.3} %; the clouds moved {:.1} % on average",
        100.0 * mean,
        100.0 * p95,
        100.0 * mean_dt,
        100.0 * p95_dt,
        100.0 * moved_mean
    );
    Ok(())
}
