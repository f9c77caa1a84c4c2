//! The object stage graph for one object: load -> prepare (validate, normalize, remesh, volume
//! check, recentre, mass) -> decompose (CoACD, in a worker process with a timeout) -> cloud
//! (points, normals, regions). Each stage's output is cached under a key of its inputs.

use crate::cache::{key, Cache};
use crate::recipe::Recipe;
use crate::sources::{ObjectSpec, Origin};
use crate::{python, worker};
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
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cloud {
    pub cloud: PointCloud,
    pub regions: Vec<u16>,
}

/// A deterministic stage failure, cached like a result so reruns skip it quickly.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Outcome<T> {
    Ok(T),
    Failed(String),
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Done,
    Cached,
    Failed,
    Skipped,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StageReport {
    pub status: Status,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub seconds: f64,
}

/// Everything needed to write the object's records, plus the per-stage report.
pub struct Finished {
    pub source_hash: String,
    pub prepared: Prepared,
    pub pieces: Vec<TriMesh>,
    pub cloud: Cloud,
}

pub struct ObjectRun {
    pub stages: Vec<(&'static str, StageReport)>,
    pub result: Result<Finished, String>,
}

fn report(status: Status, reason: Option<String>, t: Instant) -> StageReport {
    StageReport { status, reason, seconds: t.elapsed().as_secs_f64() }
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
    })
}

pub fn run_object(spec: &ObjectSpec, recipe: &Recipe, cache: &Cache) -> ObjectRun {
    let mut stages = Vec::new();
    let order = ["load", "prepare", "decompose", "cloud"];
    let fail = |mut stages: Vec<(&'static str, StageReport)>, at: usize, reason: String| {
        for name in &order[at + 1..] {
            stages.push((*name, StageReport { status: Status::Skipped, reason: None, seconds: 0.0 }));
        }
        ObjectRun { stages, result: Err(reason) }
    };

    // load: read bytes and hash them (meshes themselves are parsed inside prepare, on a miss).
    let t = Instant::now();
    let source_hash = match source_hash(spec) {
        Ok(h) => h,
        Err(e) => {
            stages.push(("load", report(Status::Failed, Some(e.to_string()), t)));
            return fail(stages, 0, e.to_string());
        }
    };
    stages.push(("load", report(Status::Done, None, t)));

    // prepare
    let t = Instant::now();
    let prep_key = key("prepare", &[&source_hash, &json(&recipe.objects), &json(&recipe.remesh)]);
    let prepared = match cache.get::<Outcome<Prepared>>("prepare", &prep_key) {
        Some(o) => (o, true),
        None => {
            let o = match prepare(spec, recipe) {
                Ok(p) => Outcome::Ok(p),
                Err(e) => Outcome::Failed(format!("{e:#}")),
            };
            if let Err(e) = cache.put("prepare", &prep_key, &o) {
                return fail(stages, 1, format!("cannot write cache: {e:#}"));
            }
            (o, false)
        }
    };
    let prepared = match prepared {
        (Outcome::Ok(p), cached) => {
            stages.push(("prepare", report(if cached { Status::Cached } else { Status::Done }, None, t)));
            p
        }
        (Outcome::Failed(reason), _) => {
            stages.push(("prepare", report(Status::Failed, Some(reason.clone()), t)));
            return fail(stages, 1, reason);
        }
    };

    // decompose
    let t = Instant::now();
    let pieces = if recipe.decompose.enabled {
        let dkey = key("decompose", &[&prepared.mesh_hash, &json(&recipe.decompose.coacd)]);
        let computed = cache.get_or("decompose", &dkey, || {
            let lib = python::coacd_library()?;
            worker::decompose_with_timeout(&prepared.mesh, &recipe.decompose.coacd, &lib, recipe.objects.timeout_s)
        });
        match computed {
            Ok((p, cached)) => {
                stages.push(("decompose", report(if cached { Status::Cached } else { Status::Done }, None, t)));
                p
            }
            Err(e) => {
                let reason = format!("convex decomposition: {e:#}");
                stages.push(("decompose", report(Status::Failed, Some(reason.clone()), t)));
                return fail(stages, 2, reason);
            }
        }
    } else {
        stages.push(("decompose", report(Status::Skipped, Some("disabled in recipe".into()), t)));
        Vec::new()
    };

    // cloud
    let t = Instant::now();
    let object_seed = seed::derive(recipe.seed, &[&spec.id]);
    let ckey = key("cloud", &[&prepared.mesh_hash, &json(&recipe.cloud), &object_seed.to_string()]);
    let cloud = cache.get_or("cloud", &ckey, || {
        let cloud = surface::sample(&prepared.mesh, &recipe.cloud, seed::derive(object_seed, &["cloud"]));
        let regions = regions::regions(&cloud.points, &cloud.normals, recipe.cloud.regions, seed::derive(object_seed, &["regions"]));
        Ok(Cloud { cloud, regions })
    });
    let cloud = match cloud {
        Ok((c, cached)) => {
            stages.push(("cloud", report(if cached { Status::Cached } else { Status::Done }, None, t)));
            c
        }
        Err(e) => {
            stages.push(("cloud", report(Status::Failed, Some(format!("{e:#}")), t)));
            return fail(stages, 3, format!("{e:#}"));
        }
    };
    ObjectRun { stages, result: Ok(Finished { source_hash, prepared, pieces, cloud }) }
}

fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("parameters serialize")
}

/// Validate, normalize, remesh, check volume, recentre at the centre of mass.
pub fn prepare(spec: &ObjectSpec, recipe: &Recipe) -> anyhow::Result<Prepared> {
    let raw = match &spec.origin {
        Origin::File(path) => python::load_mesh(path)?,
        Origin::Procedural(shape) => procedural::mesh(shape, &recipe.remesh)?,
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
    Ok(Prepared {
        mesh_hash: centred.content_hash(),
        mesh: centred,
        similarity,
        com_unit: com,
        mass_unit,
        route: remeshed.route,
        input_faces,
        notes,
    })
}
