//! The MLS-MPM kind of a run: which bodies get deformable labels, computing them (cached per
//! body), and turning them into shard records.

use crate::input::recipe::{Mpm, Recipe};
use crate::input::sources::{ObjectSpec, Origin};
use crate::kinds::objects::prepared_cached;
use crate::kinds::{written, Assumed, JobDone, Simulated};
use crate::measure::{cpu_seconds, one_thread_pool, split_by_work};
use crate::rundir::cache::{key, Cache};
use anyhow::Context;
use contactforge_shards::{MpmExampleRecord, Record};
use contactforge_stages::mesh::TriMesh;
use contactforge_stages::mpm::labels::{self, body, rope_mesh, MpmLabels, MpmParams};
use contactforge_stages::object::Prepared;
use contactforge_stages::{seed, Deadline};
use rand::Rng;

/// The deformable bodies of a run (`[mpm]`).
pub struct Bodies<'r> {
    recipe: &'r Recipe,
    section: &'r Mpm,
    bodies: Vec<BodySpec>,
}

impl<'r> Bodies<'r> {
    pub fn new(recipe: &'r Recipe, section: &'r Mpm, objects: &[ObjectSpec]) -> Bodies<'r> {
        Bodies { recipe, section, bodies: bodies(recipe, section, objects) }
    }
}

impl Simulated for Bodies<'_> {
    fn part(&self) -> &'static str {
        // The shard metadata's `part` value, part of the v1 format (the recipe section was
        // first named `[deformables]`).
        "deformables"
    }
    fn noun(&self) -> &'static str {
        "deformable bodies"
    }
    fn records_per_item(&self) -> usize {
        self.section.params.examples
    }
    fn count(&self) -> usize {
        self.bodies.len()
    }
    fn planned_len(&self, assumed: &Assumed) -> usize {
        self.section.objects.min(assumed.objects) + self.section.ropes
    }
    fn item(&self, j: usize) -> (&str, &str) {
        (&self.bodies[j].id, &self.bodies[j].source)
    }
    fn run(&self, j: usize, cache: &Cache) -> anyhow::Result<JobDone> {
        label_body(&self.bodies[j], self.recipe, self.section, cache)
    }
    fn records(&self, j: usize, done: &JobDone, cache: &Cache) -> anyhow::Result<Vec<Record>> {
        let body = &self.bodies[j];
        let labels = load(cache, &done.key).with_context(|| format!("body {}", body.id))?;
        let kept = labels.examples.iter().filter(|x| written(x.at_rest, self.section.drop_moving));
        Ok(records(body, &self.section.params, &labels.body, kept).iter().map(|r| r.to_record()).collect())
    }
    fn plan_examples(&self, items: usize, assumed: &Assumed) -> (usize, String) {
        let d = self.section;
        let examples = items * d.params.examples;
        let line = format!(
            "deformable examples: at most {examples} ({items} bodies: {} objects and {} ropes, {} pushes each, {} particles, {}^3 grid)",
            d.objects.min(assumed.objects),
            d.ropes,
            d.params.examples,
            d.params.particles,
            d.params.grid
        );
        (examples, line)
    }
    fn plan_cost(&self, proxy: &Prepared) -> anyhow::Result<(f64, String)> {
        // A push's cost grows with the square root of Young's modulus (the CFL step), so a few
        // random draws could be off by 2x either way: the proxy is settled and pushed once at
        // the middle of each of PLAN_STRATA equal slices of the modulus range (log-uniform,
        // as the run draws it), and the mean of those stands for the run's.
        let d = &self.section.params;
        let body = body(&proxy.mesh, d, 5).map_err(|e| anyhow::anyhow!("deformable proxy: {e}"))?;
        let (lo, hi) = (d.youngs[0].ln(), d.youngs[1].ln());
        let (mut per_body, mut at_rest) = (0.0, 0);
        for stratum in 0..PLAN_STRATA {
            let youngs = (lo + (hi - lo) * (stratum as f64 + 0.5) / PLAN_STRATA as f64).exp();
            let probe = MpmParams { examples: 1, materials: 1, youngs: [youngs, youngs], ..d.clone() };
            let t = cpu_seconds(libc::RUSAGE_SELF);
            let out = one_thread_pool()?.install(|| labels::generate(&body, &probe, 6 + stratum as u64));
            let (settle_s, push_s) = split_by_work(cpu_seconds(libc::RUSAGE_SELF) - t, out.settle_particle_steps, out.push_particle_steps);
            per_body += (settle_s * d.materials as f64 + push_s * d.examples as f64) / PLAN_STRATA as f64;
            at_rest += out.examples.iter().filter(|x| x.at_rest).count();
        }
        let line = format!(
            "deformables (MLS-MPM):        {:.1} CPU-s per push example, {per_body:.0} CPU-s per body ({} materials settled, {} pushes; timed at {PLAN_STRATA} moduli across the range, {at_rest} of them at rest before the horizon)",
            per_body / d.examples.max(1) as f64,
            d.materials,
            d.examples
        );
        Ok((per_body, line))
    }
}

/// Slices of the modulus range that `plan` times on its proxy, one settle and one push each.
const PLAN_STRATA: usize = 4;

/// One deformable body of a run.
struct BodySpec {
    id: String,
    source: String,
    kind: BodyKind,
}

enum BodyKind {
    /// A recipe object: its prepared (watertight, unit-box) mesh, from the cache or computed.
    Object(Box<ObjectSpec>),
    Rope {
        radius: f64,
    },
}

/// The bodies a recipe asks for: the first `objects` mesh objects of the run (in id order,
/// whether or not their rigid stages succeed), then the ropes. The list depends on the recipe
/// alone, so the layout of shards is known before any work runs.
fn bodies(recipe: &Recipe, d: &Mpm, objects: &[ObjectSpec]) -> Vec<BodySpec> {
    let mut out: Vec<BodySpec> = objects
        .iter()
        // Articulated objects are two rigid parts and a joint, not one deformable body.
        .filter(|spec| matches!(spec.origin, Origin::File(_) | Origin::Procedural(_)))
        .take(d.objects)
        .map(|spec| BodySpec {
            id: format!("mpm-{}", spec.id),
            source: spec.source.clone(),
            kind: BodyKind::Object(Box::new(spec.clone())),
        })
        .collect();
    for i in 0..d.ropes {
        let id = format!("rope-{i:03}");
        let mut rng = seed::rng(seed::derive(recipe.seed, &[&id, "shape"]));
        let [lo, hi] = d.rope_radius;
        let radius = if hi > lo { rng.random_range(lo..hi) } else { lo };
        out.push(BodySpec {
            source: format!("procedural:rope(length {:.3}, radius {radius:.4})", d.rope_length),
            id,
            kind: BodyKind::Rope { radius },
        });
    }
    out
}

/// Mesh and parameters for one body: ropes get a bounding radius of half their length.
fn body_input(spec: &BodySpec, recipe: &Recipe, d: &Mpm, cache: &Cache) -> anyhow::Result<(TriMesh, MpmParams, String)> {
    match &spec.kind {
        BodyKind::Object(object) => {
            let p = prepared_cached(object, recipe, cache)?;
            Ok((p.mesh, d.params.clone(), p.mesh_hash))
        }
        BodyKind::Rope { radius } => {
            let half = d.rope_length / 2.0;
            let mesh = rope_mesh(2.0 * (half - radius), *radius);
            let params = MpmParams { body_radius: half, ..d.params.clone() };
            Ok((mesh, params, format!("rope {} {radius}", d.rope_length)))
        }
    }
}

/// Computes (or finds in the cache) one body's labels.
fn label_body(spec: &BodySpec, recipe: &Recipe, d: &Mpm, cache: &Cache) -> anyhow::Result<JobDone> {
    let (mesh, params, content) = body_input(spec, recipe, d, cache)?;
    let body_seed = seed::derive(recipe.seed, &[&spec.id]);
    let k = key("mpm", &[&content, &serde_json::to_string(&params)?, &body_seed.to_string()]);
    let (labels, cached) = cache.get_or("mpm", &k, || -> anyhow::Result<MpmLabels> {
        let b = body(&mesh, &params, seed::derive(body_seed, &["body"])).map_err(|e| anyhow::anyhow!("body: {e}"))?;
        labels::generate_within(&b, &params, body_seed, Deadline::after_seconds(d.timeout_s))
            .map_err(|e| anyhow::Error::new(e).context("mpm.timeout_s"))
    })?;
    Ok(JobDone::new(k, labels.examples.iter().map(|x| x.at_rest), labels.failures, d.drop_moving, cached))
}

fn load(cache: &Cache, key: &str) -> anyhow::Result<MpmLabels> {
    cache
        .get("mpm", key)
        .ok_or_else(|| anyhow::anyhow!("the cached mpm output {key} is missing or unreadable; delete it under <run>/cache/mpm/ and rerun"))
}

/// Shard records of one body's examples.
fn records<'a>(
    spec: &BodySpec,
    params: &MpmParams,
    b: &labels::BodySummary,
    examples: impl Iterator<Item = &'a labels::MpmExample>,
) -> Vec<MpmExampleRecord> {
    examples
        .map(|x| MpmExampleRecord {
            body_id: spec.id.clone(),
            source: spec.source.clone(),
            example_index: x.example_index,
            seed: x.seed,
            points: x.initial.clone(),
            normals: b.normals.clone(),
            cluster_ids: b.clusters.clone(),
            target_points: x.target.clone(),
            heatmap: x.heatmap.clone(),
            force_map: x.force_map.clone(),
            pushed_cluster: x.cluster as u32,
            force: x.force,
            push_duration: x.push_duration,
            pushed_particles: x.pushed_particles,
            youngs: x.material.youngs,
            poisson: x.material.poisson,
            density: x.material.density,
            yield_stress: x.material.yield_stress.unwrap_or(0.0),
            friction: x.friction,
            dt: x.dt,
            settle_steps: x.settle_steps,
            steps: x.steps,
            duration: x.duration,
            at_rest: x.at_rest,
            particles: b.particles,
            particle_volume: b.particle_volume,
            grid: params.grid as u32,
            ground: params.ground(),
            damping: params.damping,
            relax_damping: params.relax_damping,
            rolling_resistance: params.rolling_resistance,
            gravity: labels::GRAVITY,
            body_scale: b.scale,
            body_offset: b.offset,
        })
        .collect()
}
