//! The object stage graph for one object: load -> prepare (validate, normalize, remesh, volume
//! check, recentre, mass) -> decompose (CoACD, in a worker process with a timeout) -> cloud
//! (points, normals, regions). Each stage's output is cached under a key of its inputs. Also
//! turns a finished object into its object records.

use crate::input::python::{self, LoadError};
use crate::input::recipe::Recipe;
use crate::input::sources::{ObjectSpec, Origin};
use crate::kinds::coacd_worker as worker;
use crate::kinds::rigid::{label_object, HandLabelKey, Labeler};
use crate::rundir::cache::{key, Cache};
use contactforge_shards::{ArticulationRecord, ObjectRecord};
use contactforge_stages::articulated::{self, MeshParts};
use contactforge_stages::object::{self, PartSource};
pub use contactforge_stages::object::{Cloud, ObjectSeeds, Prepared};
use contactforge_stages::{procedural, Deadline, TimedOut, TriMesh};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::time::Instant;

/// A deterministic stage failure, cached like a result so reruns skip it quickly.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Outcome<T> {
    Ok(T),
    Failed(String),
    /// A failure with the underlying library's own message (see [`LoadError`]).
    Rejected {
        reason: String,
        detail: String,
    },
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
    /// What a library said about the failure (a mesh parser's exception): run.json only, the
    /// console prints the reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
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
    /// The failure was a stage's time limit (the shard is redone on the next run).
    pub timed_out: bool,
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
    timed_out: bool,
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
                self.stages.push((name, StageReport { status, reason: None, detail: None, seconds }));
                Ok(value)
            }
            Err(e) => {
                self.timed_out = timed_out(&e);
                let reason = format!("{e:#}");
                let detail = e.chain().find_map(|c| c.downcast_ref::<LoadError>()).map(|l| l.detail.clone()).filter(|d| !d.is_empty());
                self.stages.push((name, StageReport { status: Status::Failed, reason: Some(reason.clone()), detail, seconds }));
                let after = STAGE_ORDER.iter().position(|s| *s == name).map_or(STAGE_ORDER.len(), |i| i + 1);
                for later in &STAGE_ORDER[after..] {
                    self.stages.push((later, StageReport { status: Status::Skipped, reason: None, detail: None, seconds: 0.0 }));
                }
                Err(reason)
            }
        }
    }

    fn skip(&mut self, name: &'static str, why: &str) {
        self.stages.push((name, StageReport { status: Status::Skipped, reason: Some(why.into()), detail: None, seconds: 0.0 }));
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
        Origin::ArticulatedUrdf(path) => crate::input::urdf_objects::content_hash(path)?,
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
            Err(e) if timed_out(&e) => return Err(e.context(format!("{stage} (objects.timeout_s)"))),
            Err(e) => match e.chain().find_map(|c| c.downcast_ref::<LoadError>()) {
                Some(l) => Outcome::Rejected { reason: format!("{e:#}"), detail: l.detail.clone() },
                None => Outcome::Failed(format!("{e:#}")),
            },
        })
    })?;
    match outcome {
        Outcome::Ok(v) => Ok((v, cached)),
        Outcome::Failed(reason) => Err(anyhow::anyhow!(reason)),
        Outcome::Rejected { reason, detail } => Err(LoadError { reason, detail }.into()),
    }
}

pub fn run_object(spec: &ObjectSpec, recipe: &Recipe, cache: &Cache, labeler: Option<&Labeler>) -> ObjectRun {
    let mut rec = Recorder { stages: Vec::new(), timed_out: false };
    let result = (|| -> Result<(StageKeys, Vec<String>), String> {
        // load: read and hash the bytes; the mesh itself is parsed inside prepare, on a miss.
        let t = Instant::now();
        let source_hash = rec.step("load", t, source_hash(spec).map(|h| (h, false)))?;

        let t = Instant::now();
        let prep_key = prepare_key(&source_hash, recipe);
        let prepared = rec.step("prepare", t, get_or_remember_failure(cache, "prepare", &prep_key, || prepare(spec, recipe)))?;

        let t = Instant::now();
        let mut notes = prepared.notes.clone();
        let decompose = if recipe.decompose.enabled {
            let dkey = key("decompose", &[&prepared.mesh_hash, &json(&recipe.decompose.coacd)]);
            // When CoACD failed and a fallback made the pieces, a note beside them says so.
            let note_key = format!("{dkey}.fallback");
            // A cached entry is not even parsed: only its presence matters here.
            let computed = if cache.contains("decompose", &dkey) {
                notes.extend(cache.get::<String>("decompose", &note_key));
                Ok(((), true))
            } else {
                python::coacd_library()
                    .and_then(|lib| {
                        let (pieces, note) =
                            worker::decompose_robustly(&prepared.mesh, &recipe.decompose.coacd, &lib, recipe.objects.timeout_s);
                        if let Some(note) = note {
                            cache.put("decompose", &note_key, &note)?;
                            notes.push(note);
                        }
                        cache.put("decompose", &dkey, &pieces)
                    })
                    .map(|()| ((), false))
            };
            rec.step("decompose", t, computed.map_err(|e| e.context("convex decomposition")))?;
            Some(dkey)
        } else {
            rec.skip("decompose", "disabled in recipe");
            None
        };

        let t = Instant::now();
        let seeds = ObjectSeeds::new(recipe.seed, &spec.id);
        let sizes = seeds.sizes(&recipe.scales);
        let ckey = key(
            "cloud",
            &[
                &prepared.mesh_hash,
                &json(&recipe.cloud),
                &seeds.object.to_string(),
                &format!("{:?}", object::inward_steps(&recipe.cloud, &sizes)),
            ],
        );
        // An object too thin for the inward step gets a note, kept beside its cloud.
        let thin_key = format!("{ckey}.thin");
        let computed = if cache.contains("cloud", &ckey) {
            notes.extend(cache.get::<String>("cloud", &thin_key));
            Ok(((), true))
        } else {
            object::checked_cloud(&prepared, &recipe.cloud, &seeds, &sizes, stage_deadline(recipe))
                .map_err(|e| anyhow::Error::new(e).context("cloud (objects.timeout_s)"))
                .and_then(|(cloud, thin)| {
                    let noted = match thin {
                        Some(note) => cache.put("cloud", &thin_key, &note).map(|()| notes.push(note)),
                        None => Ok(()),
                    };
                    noted.and_then(|()| cache.put("cloud", &ckey, &cloud)).map(|()| ((), false))
                })
        };
        rec.step("cloud", t, computed)?;

        let t = Instant::now();
        let labels = match labeler {
            Some(l) => {
                let load_cloud = || cache.get::<Cloud>("cloud", &ckey).ok_or_else(|| anyhow::anyhow!("cached cloud missing"));
                rec.step(
                    "labels",
                    t,
                    label_object(l, recipe, &sizes, &seeds, &prepared, &ckey, load_cloud, cache).map_err(|e| e.context("labels")),
                )?
            }
            None => {
                rec.skip("labels", "no [rigid] section in the recipe");
                Vec::new()
            }
        };
        let keys = StageKeys { source_hash, prepare: prep_key, decompose, cloud: ckey, labels };
        Ok((keys, notes))
    })();
    ObjectRun { stages: rec.stages, result, timed_out: rec.timed_out }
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

/// Load the object's source (a mesh file through trimesh, a procedural shape, a URDF object)
/// and run the prepare stage on it, within `objects.timeout_s`.
pub fn prepare(spec: &ObjectSpec, recipe: &Recipe) -> anyhow::Result<Prepared> {
    let (objects, remesh) = (&recipe.objects, &recipe.remesh);
    let deadline = stage_deadline(recipe);
    let prepared = match &spec.origin {
        Origin::File(path) => object::prepare(python::load_mesh(path)?, None, objects, remesh, deadline),
        Origin::Procedural(shape) => object::prepare(procedural::mesh(shape, remesh)?, None, objects, remesh, deadline),
        Origin::Articulated(shape) => {
            let on_part = |x: [f64; 3]| shape.on_part(x);
            let part = PartSource { joint: &shape.joint, on_part: &on_part };
            object::prepare(procedural::mesh(&shape.union(), remesh)?, Some(part), objects, remesh, deadline)
        }
        Origin::ArticulatedUrdf(path) => {
            let parts = crate::input::urdf_objects::load(path)?;
            let mut both: TriMesh = parts.base.clone();
            let base = both.vertices.len() as u32;
            both.vertices.extend(&parts.part.vertices);
            both.faces.extend(parts.part.faces.iter().map(|f| f.map(|i| i + base)));
            let split = MeshParts::new(&parts.base, &parts.part)?;
            let on_part = |x: [f64; 3]| split.on_part(x);
            object::prepare(both, Some(PartSource { joint: &parts.joint, on_part: &on_part }), objects, remesh, deadline)
        }
    };
    Ok(prepared?)
}

/// The time limit of each object stage, from the stage's start.
pub(crate) fn stage_deadline(recipe: &Recipe) -> Deadline {
    Deadline::after_seconds(recipe.objects.timeout_s)
}

/// Did this error come from a stage's time limit? Such a failure depends on the machine, so it
/// is never cached, and its message names the key that sets the limit.
pub(crate) fn timed_out(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<TimedOut>())
}

/// The object records of a finished object, one per size: the cloud, mesh and pieces scaled
/// from the unit box, with mass properties at the recipe's density.
pub fn object_records(recipe: &Recipe, spec: &ObjectSpec, f: &Finished) -> Vec<ObjectRecord> {
    let p = &f.prepared;
    let seeds = ObjectSeeds::new(recipe.seed, &spec.id);
    let object_seed = seeds.object;
    let mut piece_vertex_start = vec![0u32];
    let mut piece_face_start = vec![0u32];
    for piece in &f.pieces {
        piece_vertex_start.push(piece_vertex_start.last().unwrap() + piece.vertices.len() as u32);
        piece_face_start.push(piece_face_start.last().unwrap() + piece.faces.len() as u32);
    }
    seeds
        .sizes(&recipe.scales)
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let mass = p.mass_unit.scaled(s);
            let f32s = |v: &[[f64; 3]]| v.iter().map(|q| q.map(|c| (c * s) as f32)).collect::<Vec<_>>();
            ObjectRecord {
                object_id: spec.id.clone(),
                source: spec.source.clone(),
                source_hash: f.source_hash.clone(),
                mesh_hash: p.mesh_hash.clone(),
                remesh_route: p.route.as_str().to_string(),
                seed: object_seed,
                scale_index: i as u32,
                scale_m: s,
                density: recipe.objects.density,
                mass_kg: mass.volume * recipe.objects.density,
                volume_m3: mass.volume,
                inertia: std::array::from_fn(|k| mass.inertia_unit_density[k / 3][k % 3] * recipe.objects.density),
                norm_center: p.similarity.center,
                norm_factor: p.similarity.factor,
                com_unit: p.com_unit,
                points: f32s(&f.cloud.cloud.points),
                normals: f.cloud.cloud.normals.iter().map(|n| n.map(|c| c as f32)).collect(),
                region_ids: f.cloud.regions.clone(),
                thin_points: f.cloud.thin.clone(),
                mesh_vertices: f32s(&p.mesh.vertices),
                mesh_faces: p.mesh.faces.clone(),
                piece_vertices: f.pieces.iter().flat_map(|m| f32s(&m.vertices)).collect(),
                piece_faces: f.pieces.iter().flat_map(|m| m.faces.clone()).collect(),
                piece_vertex_start: piece_vertex_start.clone(),
                piece_face_start: piece_face_start.clone(),
                articulation: p.articulation.as_ref().map(|a| {
                    let a = a.scaled(s);
                    let rho = recipe.objects.density;
                    ArticulationRecord {
                        joint_kind: a.joint.kind.as_str().to_string(),
                        joint_axis: a.joint.axis,
                        joint_origin: a.joint.origin,
                        joint_range: a.joint.range,
                        joint_inertia: articulated::joint_inertia(&a.joint, &a.part, rho),
                        part_mass_kg: a.part.volume * rho,
                        part_com: a.part.center_of_mass,
                        part_inertia: std::array::from_fn(|k| a.part.inertia_unit_density[k / 3][k % 3] * rho),
                        part_ids: f.cloud.part_ids.clone(),
                    }
                }),
            }
        })
        .collect()
}
