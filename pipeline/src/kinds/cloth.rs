//! The cloth kind of a run: which garments the recipe names, preparing and labelling each
//! (cached per garment), and turning the labels into shard records.

use crate::input::recipe::{Cloth, Recipe};
use crate::kinds::{written, Assumed, JobDone, Simulated};
use crate::measure::{cpu_seconds, one_thread_pool, split_by_work};
use crate::rundir::cache::{key, Cache};
use anyhow::Context;
use contactforge_shards::{ClothExampleRecord, Record};
use contactforge_stages::cloth::garment::{layered_mesh, outline_mesh, prepare, Outline};
use contactforge_stages::cloth::labels::{generate, generate_within, ClothLabels, ClothParams, Garment};
use contactforge_stages::cloth::V3;
use contactforge_stages::object::Prepared;
use contactforge_stages::{seed, Deadline};
use rand::Rng;
use sha2::{Digest, Sha256};
use std::path::PathBuf;

/// The garments of a run (`[cloth]`).
pub struct Garments<'r> {
    recipe: &'r Recipe,
    section: &'r Cloth,
    garments: Vec<GarmentSpec>,
}

impl<'r> Garments<'r> {
    pub fn new(recipe: &'r Recipe, section: &'r Cloth) -> anyhow::Result<Garments<'r>> {
        Ok(Garments { recipe, section, garments: garments(recipe, section)? })
    }
}

impl Simulated for Garments<'_> {
    fn part(&self) -> &'static str {
        "cloth"
    }
    fn noun(&self) -> &'static str {
        "garments"
    }
    fn records_per_item(&self) -> usize {
        self.section.params.examples
    }
    fn count(&self) -> usize {
        self.garments.len()
    }
    fn item(&self, j: usize) -> (&str, &str) {
        (&self.garments[j].id, &self.garments[j].source)
    }
    fn run(&self, j: usize, cache: &Cache) -> anyhow::Result<JobDone> {
        label_garment(&self.garments[j], self.recipe, self.section, cache)
    }
    fn records(&self, j: usize, done: &JobDone, cache: &Cache) -> anyhow::Result<Vec<Record>> {
        let garment = &self.garments[j];
        let labels = load(cache, &done.key).with_context(|| format!("garment {}", garment.id))?;
        Ok(records(garment, self.recipe, self.section, &labels).iter().map(|r| r.to_record()).collect())
    }
    fn planned_len(&self, assumed: &Assumed) -> usize {
        match assumed.garment_files {
            Some(files) => files + self.procedural(),
            None => self.count(),
        }
    }
    fn plan_examples(&self, items: usize, assumed: &Assumed) -> (usize, String) {
        let c = self.section;
        let examples = items * c.params.examples;
        let files = match assumed.garment_files {
            Some(n) => format!("{n} garment files assumed (the glob matches {} now)", self.count() - self.procedural()),
            None => format!("{} garment files", self.count() - self.procedural()),
        };
        let line = format!(
            "cloth examples: at most {examples} ({items} garments: {files} and {} procedural, {} drags and folds each, {} fabrics)",
            self.procedural(),
            c.params.examples,
            c.params.materials
        );
        (examples, line)
    }
    fn plan_cost(&self, _proxy: &Prepared) -> anyhow::Result<(f64, String)> {
        // One fabric settled and two examples on the first garment file the recipe names, else
        // on a layered procedural T-shirt: files are layered, and their layers pressing on each
        // other are what a step costs (a flat outline costs several times less).
        let c = self.section;
        let probe = ClothParams { examples: 2, materials: 1, ..c.params.clone() };
        let (mesh, what) = match self.garments.iter().find(|g| matches!(g.kind, GarmentKind::File(_))) {
            Some(file) => (prepared_garment(file, c)?, format!("{}, the first garment file", file.source)),
            None => {
                let (v, f) = layered_mesh(Outline::Tshirt, c.garment.size, c.spacing, LAYERED_GAP)
                    .map_err(|e| anyhow::anyhow!("cloth proxy: {e}"))?;
                let mesh = prepare(&v, &f, &c.garment).map_err(|e| anyhow::anyhow!("cloth proxy: {e}"))?;
                (mesh, "a layered procedural T-shirt (front sewn to back); no garment file found".to_string())
            }
        };
        let vertices = mesh.vertex_count();
        let t = cpu_seconds(libc::RUSAGE_SELF);
        let garment = Garment::new("proxy", mesh, probe.points, 7);
        let out = one_thread_pool()?.install(|| generate(&garment, &probe, 8));
        let (settle_s, examples_s) = split_by_work(cpu_seconds(libc::RUSAGE_SELF) - t, out.settle_vertex_steps, out.example_vertex_steps);
        let per_garment = settle_s * c.params.materials as f64 + examples_s * c.params.examples as f64 / probe.examples as f64;
        let mut line = format!(
            "cloth:                        {:.1} CPU-s per example, {per_garment:.0} CPU-s per garment ({what}; {vertices} vertices)",
            per_garment / c.params.examples.max(1) as f64
        );
        // A probe that failed cost less than a labelled example: say so, with the reason.
        if let Some((_, reason)) = out.failures.first() {
            line += &format!("\n  (an underestimate: {} of {} probe examples failed: {reason})", out.failures.len(), probe.examples);
        }
        Ok((per_garment, line))
    }
}

/// Thickness of the layered proxy garment (du): a T-shirt's two layers lie this far apart before
/// it is dropped.
const LAYERED_GAP: f64 = 1.0;

impl Garments<'_> {
    /// How many of the garments are procedural outlines.
    fn procedural(&self) -> usize {
        self.garments.iter().filter(|g| matches!(g.kind, GarmentKind::Outline { .. })).count()
    }
}

struct GarmentSpec {
    id: String,
    source: String,
    kind: GarmentKind,
}

enum GarmentKind {
    File(PathBuf),
    /// An outline with its width stretched by `aspect`.
    Outline {
        outline: Outline,
        aspect: f64,
    },
}

/// The garments of a recipe's `[cloth]` section: files (sorted, ids from their stems), then
/// `per_outline` garments of each outline.
fn garments(recipe: &Recipe, c: &Cloth) -> anyhow::Result<Vec<GarmentSpec>> {
    let mut files: Vec<PathBuf> = c.files.iter().map(|f| recipe.base_dir.join(f)).collect();
    if let Some(pattern) = &c.glob {
        let full = recipe.base_dir.join(pattern);
        let mut found: Vec<PathBuf> = glob::glob(&full.to_string_lossy())
            .map_err(|e| anyhow::anyhow!("at `cloth.glob`: bad pattern {pattern:?}: {e}"))?
            .filter_map(Result::ok)
            .filter(|p| p.is_file())
            .collect();
        found.sort();
        files.extend(found);
    }
    files.dedup();
    let mut out: Vec<GarmentSpec> = Vec::new();
    for f in files {
        let stem = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "garment".into());
        let mut id = format!("cloth-{stem}");
        let mut k = 1;
        while out.iter().any(|g| g.id == id) {
            k += 1;
            id = format!("cloth-{stem}-{k}");
        }
        out.push(GarmentSpec { id, source: crate::input::sources::recipe_relative(recipe, &f), kind: GarmentKind::File(f) });
    }
    for outline in &c.outlines {
        for i in 0..c.per_outline {
            let id = format!("cloth-{}-{i:03}", outline.name());
            let mut rng = seed::rng(seed::derive(recipe.seed, &[&id, "shape"]));
            let aspect = if i == 0 { 1.0 } else { rng.random_range(0.85..1.15) };
            out.push(GarmentSpec {
                source: format!("procedural:{}(aspect {aspect:.3}, spacing {})", outline.name(), c.spacing),
                id,
                kind: GarmentKind::Outline { outline: *outline, aspect },
            });
        }
    }
    Ok(out)
}

/// A string naming the garment's content (file hash or outline), for the cache key; cheap, so
/// a cached garment is never loaded or prepared again.
fn garment_content(spec: &GarmentSpec, c: &Cloth) -> anyhow::Result<String> {
    Ok(match &spec.kind {
        GarmentKind::File(path) => {
            let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
            hex::encode(Sha256::digest(&bytes))
        }
        GarmentKind::Outline { outline, aspect } => format!("outline {} {aspect} {}", outline.name(), c.spacing),
    })
}

/// The garment made simulation-ready (loaded through trimesh for files).
fn prepared_garment(spec: &GarmentSpec, c: &Cloth) -> anyhow::Result<contactforge_stages::cloth::ClothMesh> {
    let (vertices, triangles) = match &spec.kind {
        GarmentKind::File(path) => {
            let mesh = crate::input::python::load_mesh_welded(path).with_context(|| format!("{}", path.display()))?;
            (mesh.vertices.iter().map(|p| V3::new(p[0], p[1], p[2])).collect::<Vec<_>>(), mesh.faces)
        }
        GarmentKind::Outline { outline, aspect } => {
            let (v, f) = outline_mesh(*outline, c.garment.size, c.spacing);
            (v.into_iter().map(|p| V3::new(p.x * aspect, p.y, p.z)).collect(), f)
        }
    };
    prepare(&vertices, &triangles, &c.garment).map_err(|e| anyhow::anyhow!("{}: {e}", spec.source))
}

fn garment_seed(recipe: &Recipe, spec: &GarmentSpec) -> u64 {
    seed::derive(recipe.seed, &[&spec.id])
}

/// Computes (or finds in the cache) one garment's labels.
fn label_garment(spec: &GarmentSpec, recipe: &Recipe, c: &Cloth, cache: &Cache) -> anyhow::Result<JobDone> {
    let content = garment_content(spec, c)?;
    let garment_seed = garment_seed(recipe, spec);
    let params = &c.params;
    let k = key("cloth", &[&content, &serde_json::to_string(&c.garment)?, &serde_json::to_string(params)?, &garment_seed.to_string()]);
    let (labels, cached) = cache.get_or("cloth", &k, || -> anyhow::Result<ClothLabels> {
        let garment = Garment::new(&spec.id, prepared_garment(spec, c)?, params.points, seed::derive(garment_seed, &["cloud"]));
        generate_within(&garment, params, garment_seed, Deadline::after_seconds(c.timeout_s))
            .map_err(|e| anyhow::Error::new(e).context("cloth.timeout_s"))
    })?;
    Ok(JobDone::new(k, labels.examples.iter().map(|x| x.at_rest), labels.failures, c.drop_moving, cached))
}

fn load(cache: &Cache, key: &str) -> anyhow::Result<ClothLabels> {
    cache.get("cloth", key).ok_or_else(|| {
        anyhow::anyhow!("the cached cloth output {key} is missing or unreadable; delete it under <run>/cache/cloth/ and rerun")
    })
}

/// Shard records of one garment's examples.
fn records(spec: &GarmentSpec, recipe: &Recipe, c: &Cloth, labels: &ClothLabels) -> Vec<ClothExampleRecord> {
    let garment_seed = garment_seed(recipe, spec);
    let settings = &c.params.settings;
    labels
        .examples
        .iter()
        .filter(|x| written(x.at_rest, c.drop_moving))
        .map(|x| ClothExampleRecord {
            garment_id: spec.id.clone(),
            source: spec.source.clone(),
            example_index: x.index,
            seed: ClothParams::example_seed(garment_seed, x.index as usize),
            motion: x.motion.name().into(),
            points: x.initial.clone(),
            target_points: x.target.clone(),
            heatmap: x.heatmap.clone(),
            motion_map: x.motion_map.clone(),
            grasp_points: x.grasp_points.clone(),
            grasp_vertices: x.grasp_vertices.clone(),
            grasp_motion: x.grasp_motion.clone(),
            density: x.fabric.density,
            stretch: x.fabric.stretch,
            bend: x.fabric.bend,
            friction: x.fabric.friction,
            dt: settings.dt,
            thickness: settings.thickness,
            steps: x.steps as u64,
            duration: x.duration,
            at_rest: x.at_rest,
            vertices: labels.vertices,
            triangles: labels.triangles,
            garment_size: labels.size,
            gravity: settings.gravity,
        })
        .collect()
}
