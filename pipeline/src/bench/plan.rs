//! `contactforge plan <recipe>`: what a run will produce and roughly what it will cost, before
//! anything runs. Counts come from the recipe (sources expanded, or `--objects` assumed); costs
//! come from timing each stage once, with the recipe's own settings, on a built-in procedural
//! object on this machine (a proxy: real meshes vary, CoACD most of all).

use crate::input::hands::{self, LoadedHand};
use crate::input::python;
use crate::input::recipe::Recipe;
use crate::input::sources::{self, ObjectSpec, Origin};
use crate::kinds::coacd_worker as worker;
use crate::kinds::objects::prepare;
use crate::measure::cpu_seconds;
use contactforge_stages::grasp::{dense, generate, grid_cell, HandContext, LabelParams};
use contactforge_stages::mpm::{self, labels::MpmParams};
use contactforge_stages::object::{self, ObjectSeeds};
use contactforge_stages::{procedural, seed};

/// A one-thread pool, so CPU time measured around it is one core's work.
fn pool1() -> anyhow::Result<rayon::ThreadPool> {
    Ok(rayon::ThreadPoolBuilder::new().num_threads(1).build()?)
}
use std::path::Path;

/// Median CoACD CPU-seconds per object at its default settings on ../shared/assets/meshes
/// (`contactforge bench`, 1 thread, 2-core machine).
const COACD_DEFAULTS_MEDIAN_S: f64 = 18.3;

pub fn plan(recipe_path: &Path, assume_objects: Option<usize>) -> anyhow::Result<()> {
    let recipe = Recipe::load(recipe_path)?;
    let specs = sources::expand(&recipe)?;
    let objects = assume_objects.unwrap_or(specs.len());
    let scales = recipe.scales.values.as_ref().map_or(recipe.scales.count, Vec::len);
    println!("recipe {} ({})", recipe.name, recipe_path.display());
    match assume_objects {
        Some(n) => println!("  objects: {n} assumed (the sources match {} now)", specs.len()),
        None => println!("  objects: {} from the sources", specs.len()),
    }
    if objects == 0 {
        println!("  the sources match no files yet; pass --objects N to plan for N objects");
    }
    let hands: Vec<LoadedHand> = match &recipe.labels {
        Some(l) => l.hands.iter().map(|h| hands::load(&recipe.base_dir.join(h))).collect::<anyhow::Result<_>>()?,
        None => Vec::new(),
    };
    let per_object_examples = recipe.labels.as_ref().map_or(0, |l| l.params.examples) * scales * hands.len();
    let records = objects * scales + objects * per_object_examples;
    println!("  object records: {} ({objects} objects x {scales} scales)", objects * scales);
    if let Some(l) = &recipe.labels {
        println!(
            "  rigid examples: at most {} ({} per object, scale and hand; hands: {})",
            objects * per_object_examples,
            l.params.examples,
            hands.iter().map(|h| h.model.name.as_str()).collect::<Vec<_>>().join(", ")
        );
    }
    let simulated = crate::kinds::simulated(&recipe, &specs)?;
    let planned: Vec<(&'static str, usize, usize)> =
        simulated.iter().map(|k| (k.part(), k.planned_len(objects), k.records_per_item())).collect();
    let items_of = |part: &str| planned.iter().find(|p| p.0 == part).map_or(0, |p| p.1);
    let bodies = items_of("deformables");
    let mpm_examples = recipe.deformables.as_ref().map_or(0, |d| bodies * d.params.examples);
    if let Some(d) = &recipe.deformables {
        println!(
            "  deformable examples: at most {mpm_examples} ({} bodies: {} objects and {} ropes, {} pushes each, {} particles, {}^3 grid)",
            bodies,
            d.objects.min(objects),
            d.ropes,
            d.params.examples,
            d.params.particles,
            d.params.grid
        );
    }
    let garments = items_of("cloth");
    let cloth_examples = recipe.cloth.as_ref().map_or(0, |c| garments * c.params.examples);
    if let Some(c) = &recipe.cloth {
        println!(
            "  cloth examples: at most {cloth_examples} ({garments} garments found now: files and {} procedural, {} drags and folds each, {} fabrics)",
            c.outlines.len() * c.per_outline, c.params.examples, c.params.materials
        );
    }
    let records = records + mpm_examples + cloth_examples;
    println!("  records: at most {records}");
    let layout = crate::rundir::layout::Layout::new(&recipe, objects, &planned);
    println!(
        "  shards: {} (up to {} records each; `run --shard i/n` gives worker i the shards k with k % n == i)",
        layout.len(),
        recipe.shard_size
    );

    // Time every stage once on a procedural proxy object with the recipe's settings.
    println!("\ntiming each stage once on a procedural proxy (a mug: concave, with a handle), this machine, one thread:");
    let mut rng = seed::rng(3);
    let (name, shape) = procedural::family_member(7, &mut rng);
    let spec = ObjectSpec { id: name.clone(), source: format!("procedural:{name}"), origin: Origin::Procedural(shape) };
    let t = cpu_seconds(libc::RUSAGE_THREAD);
    let prepared = prepare(&spec, &recipe)?;
    let prepare_s = cpu_seconds(libc::RUSAGE_THREAD) - t;
    let decompose_s = if recipe.decompose.enabled {
        let lib = python::coacd_library()?;
        let t = cpu_seconds(libc::RUSAGE_CHILDREN);
        worker::decompose_with_timeout(&prepared.mesh, &recipe.decompose.coacd, &lib, recipe.objects.timeout_s)?;
        cpu_seconds(libc::RUSAGE_CHILDREN) - t
    } else {
        0.0
    };
    let t = cpu_seconds(libc::RUSAGE_THREAD);
    // The cloud a run would make of this object (its seeds, its sizes' inward-step filter).
    let seeds = ObjectSeeds::new(recipe.seed, &spec.id);
    let cloud = object::cloud(&prepared, &recipe.cloud, &seeds, &seeds.sizes(&recipe.scales));
    let cloud_s = cpu_seconds(libc::RUSAGE_THREAD) - t;
    println!("  prepare (load, remesh, mass): {prepare_s:.2} CPU-s per object");
    // CoACD's cost depends on the shape far more than the other stages; with its default
    // settings, use the median measured on the shared real meshes instead of the proxy.
    let defaults =
        serde_json::to_string(&recipe.decompose.coacd)? == serde_json::to_string(&contactforge_stages::decompose::CoacdParams::default())?;
    let decompose_est = if recipe.decompose.enabled && defaults { decompose_s.max(COACD_DEFAULTS_MEDIAN_S) } else { decompose_s };
    if !recipe.decompose.enabled {
        println!("  decompose (CoACD):            disabled");
    } else if defaults {
        println!("  decompose (CoACD):            {decompose_s:.2} CPU-s on the proxy; estimating {decompose_est:.1} (at least the {COACD_DEFAULTS_MEDIAN_S} CPU-s median on real meshes at CoACD defaults; range 11-61)");
    } else {
        println!(
            "  decompose (CoACD):            {decompose_s:.2} CPU-s per object on the proxy (CoACD's cost varies a lot with the shape)"
        );
    }
    println!("  cloud and regions:            {cloud_s:.2} CPU-s per object");
    let mut label_s = 0.0;
    if let Some(l) = &recipe.labels {
        let params = LabelParams { examples: l.params.examples.clamp(1, 8), ..l.params.clone() };
        for hand in &hands {
            let ctx = HandContext::new(&hand.model, &params);
            let s = 0.5 * (recipe.scales.min + recipe.scales.max);
            let t = cpu_seconds(libc::RUSAGE_THREAD);
            let scene = object::label_scene(&prepared, &cloud, recipe.objects.density, s, grid_cell(&hand.model, &params))?;
            let (grasps, _) = generate(&scene, &ctx, &params, &mut seed::rng(4));
            let view = scene.view();
            for g in &grasps {
                std::hint::black_box(dense(g, &view, &hand.model));
            }
            let dt = cpu_seconds(libc::RUSAGE_THREAD) - t;
            // Per (object, scale): a hand that finds few grasps spends its whole attempt budget.
            let per_scale = dt * l.params.examples as f64 / params.examples as f64;
            println!(
                "  labels {:<14}          {:.3} CPU-s per object and scale ({} of {} wanted found on the proxy at {:.2} m)",
                hand.model.name,
                per_scale,
                grasps.len(),
                params.examples,
                s
            );
            label_s += per_scale * scales as f64;
        }
    }
    let per_object = prepare_s + decompose_est + cloud_s + label_s;
    let mut total = per_object * objects as f64;
    if let Some(d) = &recipe.deformables {
        // One material settled and one push on the proxy, scaled to the recipe's counts.
        let probe = MpmParams { examples: 1, materials: 1, ..d.params.clone() };
        let t = cpu_seconds(libc::RUSAGE_SELF);
        let body = mpm::labels::body(&prepared.mesh, &probe, 5).map_err(|e| anyhow::anyhow!("deformable proxy: {e}"))?;
        let out = pool1()?.install(|| mpm::labels::generate(&body, &probe, 6));
        let dt = cpu_seconds(libc::RUSAGE_SELF) - t;
        let work = (out.settle_particle_steps + out.push_particle_steps).max(1) as f64;
        let per_body = dt
            * (out.settle_particle_steps as f64 * d.params.materials as f64 + out.push_particle_steps as f64 * d.params.examples as f64)
            / work;
        println!(
            "  deformables (MLS-MPM):        {:.1} CPU-s per push example, {:.0} CPU-s per body ({} materials settled, {} pushes)",
            per_body / d.params.examples.max(1) as f64,
            per_body,
            d.params.materials,
            d.params.examples
        );
        total += per_body * bodies as f64;
    }
    if let Some(c) = &recipe.cloth {
        // One fabric settled and two examples on a procedural T-shirt at the recipe's spacing.
        let probe = contactforge_stages::cloth::labels::ClothParams { examples: 2, materials: 1, ..c.params.clone() };
        let (v, f) = contactforge_stages::cloth::garment::outline_mesh(
            contactforge_stages::cloth::garment::Outline::Tshirt,
            c.garment.size,
            c.spacing,
        );
        let mesh = contactforge_stages::cloth::garment::prepare(&v, &f, &c.garment).map_err(|e| anyhow::anyhow!("cloth proxy: {e}"))?;
        let vertices = mesh.vertex_count();
        let t = cpu_seconds(libc::RUSAGE_SELF);
        let garment = contactforge_stages::cloth::labels::Garment::new("proxy", mesh, probe.points, 7);
        let out = pool1()?.install(|| contactforge_stages::cloth::labels::generate(&garment, &probe, 8));
        let dt = cpu_seconds(libc::RUSAGE_SELF) - t;
        let work = (out.settle_vertex_steps + out.example_vertex_steps).max(1) as f64;
        let per_garment = dt
            * (out.settle_vertex_steps as f64 * c.params.materials as f64
                + out.example_vertex_steps as f64 * c.params.examples as f64 / probe.examples as f64)
            / work;
        println!(
            "  cloth:                        {:.1} CPU-s per example, {:.0} CPU-s per garment (a flat procedural T-shirt of {vertices} vertices; layered 3D garments cost several times more, see bench-cloth)",
            per_garment / c.params.examples.max(1) as f64, per_garment
        );
        total += per_garment * garments as f64;
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let human = |s: f64| if s < 3600.0 { format!("{:.1} min", s / 60.0) } else { format!("{:.1} h", s / 3600.0) };
    println!(
        "\nestimate: {per_object:.1} CPU-s per rigid object, {} of CPU in all; about {} wall on this machine's {cores} cores",
        human(total),
        human(total / cores as f64)
    );
    Ok(())
}
