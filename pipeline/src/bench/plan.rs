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
use crate::kinds::Assumed;
use crate::measure::cpu_seconds;
use contactforge_stages::object::{self, Cloud, ObjectSeeds, Prepared};
use contactforge_stages::rigid::{dense, generate, grid_cell, HandContext, LabelParams};
use contactforge_stages::{procedural, seed};
use std::path::Path;

/// Median CoACD CPU-seconds per object at its default settings on ../shared/assets/meshes
/// (`contactforge bench`, 1 thread, 2-core machine).
const COACD_DEFAULTS_MEDIAN_S: f64 = 18.3;

pub fn plan(recipe_path: &Path, assume_objects: Option<usize>, assume_garments: Option<usize>) -> anyhow::Result<()> {
    let recipe = Recipe::load(recipe_path)?;
    let specs = sources::expand(&recipe)?;
    let objects = assume_objects.unwrap_or(specs.len());
    println!("recipe {} ({})", recipe.name, recipe_path.display());
    match assume_objects {
        Some(n) => println!("  objects: {n} assumed (the sources match {} now)", specs.len()),
        None => println!("  objects: {} from the sources", specs.len()),
    }
    if objects == 0 {
        println!("  the sources match no files yet; pass --objects N to plan for N objects");
    }
    let hands: Vec<LoadedHand> = match &recipe.rigid {
        Some(l) => l.hands.iter().map(|h| hands::load(&recipe.base_dir.join(h))).collect::<anyhow::Result<_>>()?,
        None => Vec::new(),
    };
    let simulated = crate::kinds::simulated(&recipe, &specs)?;
    let assumed = Assumed { objects, garment_files: assume_garments };
    let planned: Vec<(&'static str, usize, usize)> =
        simulated.iter().map(|k| (k.part(), k.planned_len(&assumed), k.records_per_item())).collect();
    let mut records = rigid_counts(&recipe, &hands, objects);
    for (kind, &(_, items, _)) in simulated.iter().zip(&planned) {
        let (examples, line) = kind.plan_examples(items, &assumed);
        println!("  {line}");
        records += examples;
    }
    println!("  records: at most {records}");
    let layout = crate::rundir::layout::Layout::new(&recipe, objects, &planned);
    println!(
        "  shards: {} (up to {} records each; `run --shard i/n` gives worker i the shards k with k % n == i)",
        layout.len(),
        recipe.shard_size
    );

    // Time every stage once on a procedural proxy object with the recipe's settings.
    println!("\ntiming each stage once on a procedural proxy (a mug: concave, with a handle), this machine, one thread:");
    let (object_cost, prepared) = time_object_stages(&recipe, &hands)?;
    let n = objects as f64;
    let mut parts: Vec<(&str, f64)> =
        vec![("objects", object_cost.objects * n), ("CoACD", object_cost.coacd * n), ("rigid labels", object_cost.rigid * n)];
    for (kind, &(_, items, _)) in simulated.iter().zip(&planned) {
        let (per_item, line) = kind.plan_cost(&prepared)?;
        println!("  {line}");
        parts.push((kind.part(), per_item * items as f64));
    }
    let total: f64 = parts.iter().map(|p| p.1).sum();
    let per_object = object_cost.objects + object_cost.coacd + object_cost.rigid;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let human = |s: f64| if s < 3600.0 { format!("{:.1} min", s / 60.0) } else { format!("{:.1} h", s / 3600.0) };
    let by_part: Vec<String> = parts.iter().map(|(name, s)| format!("{name} {:.1}", s / 3600.0)).collect();
    println!("\nCPU-hours by part: {}", by_part.join(", "));
    println!(
        "estimate: {per_object:.1} CPU-s per rigid object, {} of CPU in all ({total:.0} CPU-s in all); about {} wall on this machine's {cores} cores",
        human(total),
        human(total / cores as f64)
    );
    Ok(())
}

fn scale_count(recipe: &Recipe) -> usize {
    recipe.scales.values.as_ref().map_or(recipe.scales.count, Vec::len)
}

/// Prints the object and rigid example counts; returns how many records they make at most.
fn rigid_counts(recipe: &Recipe, hands: &[LoadedHand], objects: usize) -> usize {
    let scales = scale_count(recipe);
    let per_object_examples = recipe.rigid.as_ref().map_or(0, |l| l.params.examples) * scales * hands.len();
    println!("  object records: {} ({objects} objects x {scales} scales)", objects * scales);
    if let Some(l) = &recipe.rigid {
        println!(
            "  rigid examples: at most {} ({} per object, scale and hand; hands: {})",
            objects * per_object_examples,
            l.params.examples,
            hands.iter().map(|h| h.model.name.as_str()).collect::<Vec<_>>().join(", ")
        );
    }
    objects * scales + objects * per_object_examples
}

/// CPU-seconds per rigid object, by part.
struct ObjectCost {
    /// Load, remesh, mass properties, cloud and regions.
    objects: f64,
    coacd: f64,
    /// Every hand's labels at every size.
    rigid: f64,
}

/// Times prepare, CoACD, the cloud and the rigid labels once on the proxy object; returns the
/// CPU-seconds per rigid object and the proxy's prepared mesh (the simulated kinds time on it).
fn time_object_stages(recipe: &Recipe, hands: &[LoadedHand]) -> anyhow::Result<(ObjectCost, Prepared)> {
    let mut rng = seed::rng(3);
    let (name, shape) = procedural::family_member(7, &mut rng);
    let spec = ObjectSpec { id: name.clone(), source: format!("procedural:{name}"), origin: Origin::Procedural(shape) };
    let t = cpu_seconds(libc::RUSAGE_THREAD);
    let prepared = prepare(&spec, recipe)?;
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
    let decompose_est = coacd_estimate(recipe, decompose_s)?;
    println!("  cloud and regions:            {cloud_s:.2} CPU-s per object");
    let label_s = time_labels(recipe, hands, &prepared, &cloud)?;
    Ok((ObjectCost { objects: prepare_s + cloud_s, coacd: decompose_est, rigid: label_s }, prepared))
}

/// CoACD's cost depends on the shape far more than the other stages' does; with its default
/// settings, the estimate is at least the median measured on the shared real meshes.
fn coacd_estimate(recipe: &Recipe, decompose_s: f64) -> anyhow::Result<f64> {
    let defaults =
        serde_json::to_string(&recipe.decompose.coacd)? == serde_json::to_string(&contactforge_stages::decompose::CoacdParams::default())?;
    let estimate = if recipe.decompose.enabled && defaults { decompose_s.max(COACD_DEFAULTS_MEDIAN_S) } else { decompose_s };
    if !recipe.decompose.enabled {
        println!("  decompose (CoACD):            disabled");
    } else if defaults {
        println!("  decompose (CoACD):            {decompose_s:.2} CPU-s on the proxy; estimating {estimate:.1} (at least the {COACD_DEFAULTS_MEDIAN_S} CPU-s median on real meshes at CoACD defaults; range 11-61)");
    } else {
        println!(
            "  decompose (CoACD):            {decompose_s:.2} CPU-s per object on the proxy (CoACD's cost varies a lot with the shape)"
        );
    }
    Ok(estimate)
}

/// Rigid labels of every hand on the proxy at the middle size; CPU-seconds per object (all sizes).
fn time_labels(recipe: &Recipe, hands: &[LoadedHand], prepared: &Prepared, cloud: &Cloud) -> anyhow::Result<f64> {
    let Some(l) = &recipe.rigid else { return Ok(0.0) };
    let mut label_s = 0.0;
    let params = LabelParams { examples: l.params.examples.clamp(1, 8), ..l.params.clone() };
    for hand in hands {
        let ctx = HandContext::new(&hand.model, &params);
        let s = 0.5 * (recipe.scales.min + recipe.scales.max);
        let t = cpu_seconds(libc::RUSAGE_THREAD);
        let scene = object::label_scene(prepared, cloud, recipe.objects.density, s, grid_cell(&hand.model, &params))?;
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
        label_s += per_scale * scale_count(recipe) as f64;
    }
    Ok(label_s)
}
