//! The object stage graph for one object: load -> prepare (validate, normalize, remesh, volume
//! check, recentre, mass) -> decompose (CoACD, in a worker process with a timeout) -> cloud
//! (points, normals, regions). Each stage's output is cached under a key of its inputs.

use crate::cache::{key, Cache};
use crate::labels::{label_object, HandLabelKey, Labeler};
use crate::recipe::Recipe;
use crate::sources::{ObjectSpec, Origin};
use crate::{python, worker};
use contactforge_stages::articulated::{self, Articulation, Joint, JointKind};
use contactforge_stages::mass::{mass_properties, MassProperties};
use contactforge_stages::normalize::{unit_box, Similarity};
use contactforge_stages::remesh::{remesh, Route};
use contactforge_stages::surface::PointCloud;
use contactforge_stages::{procedural, regions, seed, surface, validate, TriMesh};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::time::Instant;

/// The remeshed object in its unit frame: bounding box normalized, then centre of mass at 0.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Prepared {
    pub mesh: TriMesh,
    pub mesh_hash: String,
    pub similarity: Similarity,
    pub com_unit: [f64; 3],
    pub mass_unit: MassProperties,
    pub route: Route,
    pub input_faces: usize,
    pub notes: Vec<String>,
    /// For articulated objects: the joint and the moving part's mass properties, this frame.
    #[serde(default)]
    pub articulation: Option<Articulation>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cloud {
    pub cloud: PointCloud,
    pub regions: Vec<u16>,
    /// For articulated objects: 1 where a point lies on the moving part, else 0.
    #[serde(default)]
    pub part_ids: Vec<u8>,
}

/// A deterministic stage failure, cached like a result so reruns skip it quickly.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Outcome<T> {
    Ok(T),
    Failed(String),
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Done,
    Cached,
    Failed,
    Skipped,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Done => "done",
            Status::Cached => "cached",
            Status::Failed => "failed",
            Status::Skipped => "skipped",
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StageReport {
    pub status: Status,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub seconds: f64,
}

/// Everything needed to write the object's records.
pub struct Finished {
    pub source_hash: String,
    pub prepared: Prepared,
    pub pieces: Vec<TriMesh>,
    pub cloud: Cloud,
}

/// Where a finished object's stage outputs sit in the cache. Runs keep only these small keys in
/// memory and read the outputs back when they write shards, one object at a time.
#[derive(Clone, Debug)]
pub struct StageKeys {
    pub source_hash: String,
    pub prepare: String,
    pub decompose: Option<String>,
    pub cloud: String,
    /// Per hand, when the recipe asks for labels.
    pub labels: Vec<HandLabelKey>,
}

pub struct ObjectRun {
    pub stages: Vec<(&'static str, StageReport)>,
    /// The cache keys and the prepare notes, or the failure reason.
    pub result: Result<(StageKeys, Vec<String>), String>,
}

/// Read a finished object's outputs back from the cache.
pub fn load_finished(cache: &Cache, keys: &StageKeys) -> anyhow::Result<Finished> {
    let missing = |stage: &str| {
        anyhow::anyhow!("the cached {stage} output of this object is missing or unreadable; delete it under <run>/cache/{stage}/ and rerun")
    };
    let prepared = match cache.get::<Outcome<Prepared>>("prepare", &keys.prepare) {
        Some(Outcome::Ok(p)) => p,
        _ => return Err(missing("prepare")),
    };
    let pieces = match &keys.decompose {
        Some(k) => cache.get("decompose", k).ok_or_else(|| missing("decompose"))?,
        None => Vec::new(),
    };
    let cloud = cache.get("cloud", &keys.cloud).ok_or_else(|| missing("cloud"))?;
    Ok(Finished { source_hash: keys.source_hash.clone(), prepared, pieces, cloud })
}

/// Collects the per-stage reports of one object, in stage order.
struct Recorder {
    stages: Vec<(&'static str, StageReport)>,
}

const STAGE_ORDER: [&str; 5] = ["load", "prepare", "decompose", "cloud", "labels"];

impl Recorder {
    /// Record a stage's outcome (`bool`: it came from the cache). On failure the stages after
    /// it are recorded as skipped and the reason is returned.
    fn step<T>(&mut self, name: &'static str, started: Instant, outcome: anyhow::Result<(T, bool)>) -> Result<T, String> {
        let seconds = started.elapsed().as_secs_f64();
        match outcome {
            Ok((value, cached)) => {
                let status = if cached { Status::Cached } else { Status::Done };
                self.stages.push((name, StageReport { status, reason: None, seconds }));
                Ok(value)
            }
            Err(e) => {
                let reason = format!("{e:#}");
                self.stages.push((name, StageReport { status: Status::Failed, reason: Some(reason.clone()), seconds }));
                let after = STAGE_ORDER.iter().position(|s| *s == name).map_or(STAGE_ORDER.len(), |i| i + 1);
                for later in &STAGE_ORDER[after..] {
                    self.stages.push((later, StageReport { status: Status::Skipped, reason: None, seconds: 0.0 }));
                }
                Err(reason)
            }
        }
    }

    fn skip(&mut self, name: &'static str, why: &str) {
        self.stages.push((name, StageReport { status: Status::Skipped, reason: Some(why.into()), seconds: 0.0 }));
    }
}

pub fn source_hash(spec: &ObjectSpec) -> anyhow::Result<String> {
    Ok(match &spec.origin {
        Origin::File(path) => {
            let bytes = std::fs::read(path).map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => anyhow::anyhow!("file not found"),
                _ => anyhow::anyhow!("cannot read file: {e}"),
            })?;
            hex::encode(Sha256::digest(&bytes))
        }
        Origin::Procedural(shape) => hex::encode(Sha256::digest(serde_json::to_vec(shape)?)),
        Origin::Articulated(shape) => hex::encode(Sha256::digest(serde_json::to_vec(shape)?)),
        Origin::ArticulatedUrdf(path) => crate::urdf_objects::content_hash(path)?,
    })
}

/// Like [`Cache::get_or`], but a failure of `compute` is cached too: it is deterministic (bad
/// input), so a rerun reports it again without redoing the work.
fn get_or_remember_failure<T: Serialize + serde::de::DeserializeOwned>(
    cache: &Cache,
    stage: &str,
    key: &str,
    compute: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<(T, bool)> {
    let (outcome, cached) = cache.get_or(stage, key, || {
        Ok(match compute() {
            Ok(v) => Outcome::Ok(v),
            Err(e) => Outcome::Failed(format!("{e:#}")),
        })
    })?;
    match outcome {
        Outcome::Ok(v) => Ok((v, cached)),
        Outcome::Failed(reason) => Err(anyhow::anyhow!(reason)),
    }
}

pub fn run_object(spec: &ObjectSpec, recipe: &Recipe, cache: &Cache, labeler: Option<&Labeler>) -> ObjectRun {
    let mut rec = Recorder { stages: Vec::new() };
    let result = (|| -> Result<(StageKeys, Vec<String>), String> {
        // load: read and hash the bytes; the mesh itself is parsed inside prepare, on a miss.
        let t = Instant::now();
        let source_hash = rec.step("load", t, source_hash(spec).map(|h| (h, false)))?;

        let t = Instant::now();
        let prep_key = prepare_key(&source_hash, recipe);
        let prepared = rec.step("prepare", t, get_or_remember_failure(cache, "prepare", &prep_key, || prepare(spec, recipe)))?;

        let t = Instant::now();
        let decompose = if recipe.decompose.enabled {
            let dkey = key("decompose", &[&prepared.mesh_hash, &json(&recipe.decompose.coacd)]);
            // A cached entry is not even parsed: only its presence matters here.
            let computed = if cache.contains("decompose", &dkey) {
                Ok(((), true))
            } else {
                python::coacd_library()
                    .and_then(|lib| worker::decompose_with_timeout(&prepared.mesh, &recipe.decompose.coacd, &lib, recipe.objects.timeout_s))
                    .and_then(|pieces| cache.put("decompose", &dkey, &pieces))
                    .map(|()| ((), false))
            };
            rec.step("decompose", t, computed.map_err(|e| e.context("convex decomposition")))?;
            Some(dkey)
        } else {
            rec.skip("decompose", "disabled in recipe");
            None
        };

        let t = Instant::now();
        let object_seed = object_seed(recipe, &spec.id);
        let ckey = key(
            "cloud",
            &[&prepared.mesh_hash, &json(&recipe.cloud), &object_seed.to_string(), &format!("{:?}", inward_steps(recipe, &spec.id))],
        );
        let computed = if cache.contains("cloud", &ckey) {
            Ok(((), true))
        } else {
            cache.put("cloud", &ckey, &object_cloud(&prepared, recipe, &spec.id)).map(|()| ((), false))
        };
        rec.step("cloud", t, computed)?;

        let t = Instant::now();
        let labels = match labeler {
            Some(l) => {
                let scales = crate::run::scales_for(recipe, &spec.id);
                let load_cloud = || cache.get::<Cloud>("cloud", &ckey).ok_or_else(|| anyhow::anyhow!("cached cloud missing"));
                rec.step(
                    "labels",
                    t,
                    label_object(l, recipe, &scales, object_seed, &prepared, &ckey, load_cloud, cache).map_err(|e| e.context("labels")),
                )?
            }
            None => {
                rec.skip("labels", "no [labels] section in the recipe");
                Vec::new()
            }
        };
        let keys = StageKeys { source_hash, prepare: prep_key, decompose, cloud: ckey, labels };
        Ok((keys, prepared.notes))
    })();
    ObjectRun { stages: rec.stages, result }
}

/// The object's seed: from the recipe seed and the object id only, so nothing depends on thread
/// count or order. Its cloud and regions draw from named children of it.
pub fn object_seed(recipe: &Recipe, id: &str) -> u64 {
    seed::derive(recipe.seed, &[id])
}

/// The inward step in mesh (unit-box) units, one per size of the object: it must hold at every
/// size.
fn inward_steps(recipe: &Recipe, id: &str) -> Vec<f64> {
    crate::run::scales_for(recipe, id).into_iter().filter(|s| *s > 0.0).map(|s| recipe.cloud.inward_step_m / s).collect()
}

/// The cloud stage: surface samples with inward normals, k-means regions and (articulated
/// objects) part ids. Runs and benchmarks both call this, so they see the same clouds.
pub fn object_cloud(prepared: &Prepared, recipe: &Recipe, id: &str) -> Cloud {
    let object_seed = object_seed(recipe, id);
    let (cloud, faces) =
        surface::sample_with_faces(&prepared.mesh, &recipe.cloud, seed::derive(object_seed, &["cloud"]), &inward_steps(recipe, id));
    let regions = regions::regions(&cloud.points, &cloud.normals, recipe.cloud.regions, seed::derive(object_seed, &["regions"]));
    let part_ids = match &prepared.articulation {
        Some(a) => faces.iter().map(|&f| u8::from(a.part_faces.binary_search(&(f as u32)).is_ok())).collect(),
        None => Vec::new(),
    };
    Cloud { cloud, regions, part_ids }
}

fn prepare_key(source_hash: &str, recipe: &Recipe) -> String {
    key("prepare", &[source_hash, &json(&recipe.objects), &json(&recipe.remesh)])
}

/// Only the load and prepare stages of one object, through the cache: for work that needs the
/// watertight mesh but not the decomposition, cloud or labels (deformable bodies).
pub fn prepared_cached(spec: &ObjectSpec, recipe: &Recipe, cache: &Cache) -> anyhow::Result<Prepared> {
    let source_hash = source_hash(spec).map_err(|e| e.context(spec.source.clone()))?;
    let (prepared, _) = get_or_remember_failure(cache, "prepare", &prepare_key(&source_hash, recipe), || prepare(spec, recipe))?;
    Ok(prepared)
}

fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("parameters serialize")
}

/// Validate, normalize, remesh, check volume, recentre at the centre of mass.
pub fn prepare(spec: &ObjectSpec, recipe: &Recipe) -> anyhow::Result<Prepared> {
    let mut loaded_parts = None;
    let raw = match &spec.origin {
        Origin::File(path) => python::load_mesh(path)?,
        Origin::Procedural(shape) => procedural::mesh(shape, &recipe.remesh)?,
        Origin::Articulated(shape) => procedural::mesh(&shape.union(), &recipe.remesh)?,
        Origin::ArticulatedUrdf(path) => {
            let parts = crate::urdf_objects::load(path)?;
            let mut both = parts.base.clone();
            let base = both.vertices.len() as u32;
            both.vertices.extend(&parts.part.vertices);
            both.faces.extend(parts.part.faces.iter().map(|f| f.map(|i| i + base)));
            loaded_parts = Some(parts);
            both
        }
    };
    let input_faces = raw.faces.len();
    let (mesh, findings) = validate::validate(raw, recipe.objects.max_input_faces)?;
    let mut notes = Vec::new();
    if findings.degenerate_faces > 0 {
        notes.push(format!("{} zero-area faces (collapsed by the remesh)", findings.degenerate_faces));
    }
    let (unit, similarity) = unit_box(&mesh);
    let remeshed = remesh(&unit, &recipe.remesh)?;
    if remeshed.pieces_out < remeshed.pieces_in {
        notes.push(format!("kept {} of {} disjoint pieces (dropped the negligible ones)", remeshed.pieces_out, remeshed.pieces_in));
    }
    if remeshed.route == Route::Rebuilt {
        notes.push("not a closed manifold: rebuilt from a distance field".into());
    }
    if remeshed.simplify_tolerance > 0.0 {
        notes.push(format!("simplified with tolerance {:.1e}", remeshed.simplify_tolerance));
    }
    let mass = mass_properties(&remeshed.mesh);
    anyhow::ensure!(
        mass.volume >= recipe.objects.min_volume,
        "volume {:.4} of the unit box is below objects.min_volume = {} (thin or tiny object)",
        mass.volume,
        recipe.objects.min_volume
    );
    let com = mass.center_of_mass;
    let centred = remeshed.mesh.transformed(|p| [p[0] - com[0], p[1] - com[1], p[2] - com[2]]);
    let mass_unit = mass_properties(&centred);
    let mut prepared = Prepared {
        mesh_hash: centred.content_hash(),
        mesh: centred,
        similarity,
        com_unit: com,
        mass_unit,
        route: remeshed.route,
        input_faces,
        notes,
        articulation: None,
    };
    match &spec.origin {
        Origin::Articulated(shape) => prepared.articulation = Some(articulation(&shape.joint, &prepared, |x| shape.on_part(x))?),
        Origin::ArticulatedUrdf(_) => {
            let parts = loaded_parts.as_ref().expect("URDF objects load their parts");
            let split = articulated::MeshParts::new(&parts.base, &parts.part).map_err(anyhow::Error::msg)?;
            prepared.articulation = Some(articulation(&parts.joint, &prepared, |x| split.on_part(x))?);
        }
        _ => {}
    }
    Ok(prepared)
}

/// From the prepared (unit, centred) frame back to the frame the source shape is described in.
fn to_shape_frame(p: &Prepared, x: [f64; 3]) -> [f64; 3] {
    let (c, k, com) = (p.similarity.center, p.similarity.factor, p.com_unit);
    [0, 1, 2].map(|i| (x[i] + com[i]) / k + c[i])
}

/// The joint moved into the prepared frame, and the faces of the prepared mesh on the part.
fn articulation(joint: &Joint, p: &Prepared, on_part_source: impl Fn([f64; 3]) -> bool) -> anyhow::Result<Articulation> {
    let (c, k, com) = (p.similarity.center, p.similarity.factor, p.com_unit);
    let mut joint = joint.clone();
    joint.origin = [0, 1, 2].map(|i| (joint.origin[i] - c[i]) * k - com[i]);
    if joint.kind == JointKind::Prismatic {
        joint.range = joint.range.map(|r| r * k);
    }
    articulated::split(&p.mesh, joint, |x| on_part_source(to_shape_frame(p, x))).map_err(anyhow::Error::msg)
}
