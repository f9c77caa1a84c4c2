//! `contactforge validate <shards...>`: re-derive every stored rigid label through the
//! refinement steps and write a report (success per hand and object, failure reasons, timings).
//!
//! Two questions per label. *Is it achievable?* The friction-cone force step at its stored
//! contacts reproduces its wrench, and those forces move the object (true mass and inertia, in
//! rapier) onto its target cloud: that is `validated`. *Can it be recovered from its heatmap
//! alone?* NMS contacts from the heatmap, seats for the hand on them (palm poses from its own
//! reachable fingertip configurations, fingers placed by the generator's IK and judge), the
//! iterative wrench-based refinement from each seat in turn (else from the rest-pose fit), and
//! the physics check with the refined forces at the refined contacts: that is `recovered`
//! (`contactforge_stages::refine::recover`). Examples are checked in parallel.

use crate::input::hands::{self, HandSources, LoadedHand};
use crate::measure::thread_cpu_seconds;
use anyhow::Context;
use contactforge_shards::{HandRecord, Kind, ObjectRecord, RigidExampleRecord, ShardReader};
use contactforge_stages::articulated::{self, Joint, JointKind};
use contactforge_stages::refine::optimize::Refined;
use contactforge_stages::refine::recover::{self, RecoverParams};
use contactforge_stages::refine::{physics, wrench};
use contactforge_stages::rigid::scene::{Scene, SceneError};
use contactforge_stages::rigid::{HandContext, LabelParams};
use contactforge_stages::seed;
use nalgebra::{Matrix3, Point3, Vector3, Vector6};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

// A label validates when the force step reproduces its wrench within WRENCH_TOLERANCE
// (relative) and those forces move the object onto the target cloud (the paper's rigid
// success, PHYSICS_*).
use contactforge_stages::refine::physics::{SUCCESS_STEPS as PHYSICS_STEPS, SUCCESS_TOLERANCE as PHYSICS_TOLERANCE};
const WRENCH_TOLERANCE: f64 = 1e-6;

#[derive(Default, Serialize)]
struct Tally {
    examples: usize,
    validated: usize,
    failures: BTreeMap<String, usize>,
    /// Recovered from the heatmap alone (NMS, initialization, refinement, physics).
    recovered: usize,
    recovery_failures: BTreeMap<String, usize>,
}

#[derive(Serialize)]
pub struct ExampleResult {
    shard: String,
    index: usize,
    object_id: String,
    pub hand: String,
    /// On an articulated object: validated and recovered in joint space.
    pub articulated: bool,
    pub validated: bool,
    pub reason: Option<String>,
    /// None when the hand's config is not at hand (no kinematics to refine with).
    pub recovered: Option<bool>,
    pub recovery_reason: Option<String>,
    refine_iterations: usize,
    ms_refine: f64,
    wrench_residual: f64,
    physics_mean_error_m: f64,
    nms_recall: f64,
    /// Soft IoU of the rest-pose fit, when the recovery fell back to it.
    init_iou: Option<f64>,
    /// Seats found for the hand on the NMS contacts, and refinements run.
    seats: usize,
    refinements: usize,
    ms_force: f64,
    ms_physics: f64,
}

#[derive(Serialize)]
struct Report {
    examples: usize,
    validated: usize,
    recovered: usize,
    /// Of `examples`, those on articulated objects (validated in joint space, not recovered).
    articulated: usize,
    per_hand: BTreeMap<String, Tally>,
    per_object: BTreeMap<String, Tally>,
    median_ms: BTreeMap<String, f64>,
    results: Vec<ExampleResult>,
}

/// Validates the rigid examples of one shard after another, keeping what they share: hands
/// (rebuilt once per content hash from the copies the shards carry, with the label context
/// recovery seats them with) and, within a shard, each object record's label scene per hand.
/// [`Validator::prepare`] builds what an example needs; [`Validator::check`] then only reads,
/// so a shard's examples are checked in parallel.
pub struct Validator<'a> {
    /// Folders of hand configs to compare the shards' hands with (by name): a config whose
    /// content differs from the hand a shard was made with is refused.
    hands_dirs: &'a [PathBuf],
    /// Hands by content hash, each with its label context. A hand lives as long as the
    /// program (it is leaked once per distinct hand): the context borrows it.
    hands: BTreeMap<String, (&'static LoadedHand, HandContext<'static>)>,
    /// The current shard's hands: name to content hash.
    shard_hands: BTreeMap<String, String>,
    scenes: BTreeMap<(String, u32, String), Result<Scene, SceneError>>,
}

impl<'a> Validator<'a> {
    pub fn new(hands_dirs: &'a [PathBuf]) -> Validator<'a> {
        Validator { hands_dirs, hands: BTreeMap::new(), shard_hands: BTreeMap::new(), scenes: BTreeMap::new() }
    }

    /// Call before the examples of another shard: its object records are other ones, and its
    /// hands come from its own attachments. Refuses (naming the shard, the hand and both
    /// hashes) when a config in `hands_dirs` has the hand's name but other content.
    pub fn next_shard(&mut self, reader: &ShardReader, shard: &Path) -> anyhow::Result<()> {
        self.scenes.clear();
        self.shard_hands.clear();
        for (name, record) in reader.hands().with_context(|| format!("{}: hand attachments", shard.display()))? {
            let r = HandRecord::from_record(&record).with_context(|| format!("{}: hand attachment `{name}`", shard.display()))?;
            if !self.hands.contains_key(&r.content_hash) {
                for dir in self.hands_dirs {
                    let config = dir.join(format!("{name}.toml"));
                    if config.exists() {
                        let given = hands::load(&config)?;
                        anyhow::ensure!(
                            given.content_hash == r.content_hash,
                            "{}: hand `{name}` was made from content {}.., but {} has content {}..: refusing to judge its labels with another hand (leave out --hands-dir to use the shard's own hand)",
                            shard.display(),
                            &r.content_hash[..12],
                            config.display(),
                            &given.content_hash[..12]
                        );
                    }
                }
                let sources = HandSources {
                    config_text: r.config_text.clone(),
                    urdf_text: r.urdf_text.clone(),
                    mesh_files: r.mesh_files.iter().cloned().collect(),
                };
                let hand = hands::from_sources(sources, &format!("{} (hand attachment `{name}`)", shard.display()))?;
                anyhow::ensure!(
                    hand.content_hash == r.content_hash,
                    "{}: hand attachment `{name}` rebuilds with content {}.., not the {}.. it records (a damaged or hand-edited shard)",
                    shard.display(),
                    &hand.content_hash[..12],
                    &r.content_hash[..12]
                );
                let hand: &'static LoadedHand = Box::leak(Box::new(hand));
                self.hands.insert(r.content_hash.clone(), (hand, HandContext::new(&hand.model, &LabelParams::default())));
            }
            self.shard_hands.insert(name, r.content_hash);
        }
        Ok(())
    }

    /// Builds what [`Validator::check`] needs for example `e` on object record `obj`: its
    /// label scene.
    pub fn prepare(&mut self, obj: &ObjectRecord, e: &RigidExampleRecord) {
        if let Some((hand, _)) = self.shard_hands.get(&e.hand).and_then(|hash| self.hands.get(hash)) {
            self.scenes.entry((e.object_id.clone(), e.scale_index, e.hand.clone())).or_insert_with(|| scene_of(obj, hand));
        }
    }

    /// Example `index` of shard `shard`, whose object record is `obj` (prepared): in joint
    /// space on articulated objects, else the label check and the recovery from its heatmap.
    /// An object whose mesh makes no label scene fails its examples with that reason.
    pub fn check(&self, shard: &str, index: usize, obj: &ObjectRecord, e: &RigidExampleRecord) -> ExampleResult {
        let Some((hand, ctx)) = self.shard_hands.get(&e.hand).and_then(|hash| self.hands.get(hash)) else {
            return ExampleResult {
                reason: Some(format!("hand `{}` is not attached to the shard", e.hand)),
                ..ExampleResult::new(shard, index, e)
            };
        };
        let scene = match self.scenes.get(&(e.object_id.clone(), e.scale_index, e.hand.clone())) {
            Some(Ok(scene)) => scene,
            Some(Err(why)) => return ExampleResult { reason: Some(format!("label scene: {why}")), ..ExampleResult::new(shard, index, e) },
            None => panic!("Validator::check before Validator::prepare for this example"),
        };
        let found = Found { hand, ctx, scene };
        if e.joint.is_some() {
            validate_joint(shard, index, obj, e, &found)
        } else {
            validate_one(shard, index, obj, e, &found)
        }
    }
}

/// What an example is checked with: its hand, the hand's label context and the scene.
struct Found<'v> {
    hand: &'v LoadedHand,
    ctx: &'v HandContext<'static>,
    scene: &'v Scene,
}

pub fn validate(shards: &[PathBuf], hands_dirs: &[PathBuf], report_path: Option<&Path>, failures: Option<&Path>) -> anyhow::Result<()> {
    if let Some(dir) = failures {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut validator = Validator::new(hands_dirs);
    let mut results = Vec::new();
    let mut articulated = 0;
    let mut done = 0;
    for (s, shard) in shards.iter().enumerate() {
        let reader = ShardReader::open(shard)?;
        let mut objects: BTreeMap<(String, u32), ObjectRecord> = BTreeMap::new();
        validator.next_shard(&reader, shard)?;
        let name = shard.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let mut examples = Vec::new();
        for i in 0..reader.len() {
            // Only objects and rigid examples are decoded; the kind comes from the channel.
            match reader.kind(i) {
                Some(Kind::Object) => {
                    let o = ObjectRecord::from_record(&reader.record(i)?)?;
                    objects.insert((o.object_id.clone(), o.scale_index), o);
                }
                Some(Kind::RigidExample) => {
                    let e = RigidExampleRecord::from_record(&reader.record(i)?)?;
                    let Some(obj) = objects.get(&(e.object_id.clone(), e.scale_index)) else {
                        anyhow::bail!("{name} record {i}: example before its object record (shards must be whole)");
                    };
                    articulated += usize::from(e.joint.is_some());
                    validator.prepare(obj, &e);
                    examples.push((i, e));
                }
                _ => {}
            }
        }
        // Every example is checked on its own (seeded by its object and scale): in parallel,
        // collected in shard order, so the report does not depend on the thread count.
        let validator = &validator;
        results.extend(
            examples
                .par_iter()
                .map(|(i, e)| validator.check(&name, *i, &objects[&(e.object_id.clone(), e.scale_index)], e))
                .collect::<Vec<_>>(),
        );
        if let Some(dir) = failures {
            let stem = shard.file_stem().unwrap_or_default().to_string_lossy().into_owned();
            for ((i, e), r) in examples.iter().zip(&results[results.len() - examples.len()..]) {
                if r.recovered == Some(false) {
                    let input = refine_input(&objects[&(e.object_id.clone(), e.scale_index)], e);
                    crate::rundir::atomic::write_atomic(&dir.join(format!("{stem}-{i}-{}.json", e.hand)), &serde_json::to_vec(&input)?)?;
                }
            }
        }
        done += examples.len();
        if shards.len() > 1 {
            eprintln!("[{}/{}] {name}: {done} examples checked", s + 1, shards.len());
        }
    }
    let mut report = Report {
        examples: results.len(),
        validated: 0,
        recovered: 0,
        articulated,
        per_hand: BTreeMap::new(),
        per_object: BTreeMap::new(),
        median_ms: BTreeMap::new(),
        results: Vec::new(),
    };
    for r in &results {
        for tally in [report.per_hand.entry(r.hand.clone()).or_default(), report.per_object.entry(r.object_id.clone()).or_default()] {
            tally.examples += 1;
            if r.validated {
                tally.validated += 1;
            } else {
                *tally.failures.entry(r.reason.clone().unwrap_or_default()).or_default() += 1;
            }
            match r.recovered {
                Some(true) => tally.recovered += 1,
                Some(false) => *tally.recovery_failures.entry(r.recovery_reason.clone().unwrap_or_default()).or_default() += 1,
                None => {}
            }
        }
        report.validated += usize::from(r.validated);
        report.recovered += usize::from(r.recovered == Some(true));
    }
    for (label, get) in [
        ("force_step", (|r: &ExampleResult| r.ms_force) as fn(&ExampleResult) -> f64),
        ("physics", |r| r.ms_physics),
        ("recover", |r| r.ms_refine),
    ] {
        report.median_ms.insert(label.into(), crate::measure::median(results.iter().map(get).collect()));
    }
    println!(
        "validated {} of {} rigid examples ({:.1} %){}",
        report.validated,
        report.examples,
        crate::measure::percent(report.validated, report.examples),
        if articulated > 0 { format!("; {articulated} of them on articulated objects, checked in joint space") } else { String::new() }
    );
    for (h, t) in &report.per_hand {
        println!("  {h}: {} of {} ({:.1} %)", t.validated, t.examples, crate::measure::percent(t.validated, t.examples));
        for (why, n) in &t.failures {
            println!("    {n} failed: {why}");
        }
    }
    let attempted = results.iter().filter(|r| r.recovered.is_some()).count();
    println!(
        "recovered {} of {attempted} from their heatmap alone (NMS contacts, the hand seated on them, refinement, physics) ({:.1} %){}",
        report.recovered,
        crate::measure::percent(report.recovered, attempted),
        if articulated > 0 {
            let of_joint = results.iter().filter(|r| r.articulated && r.recovered.is_some()).count();
            let ok_joint = results.iter().filter(|r| r.articulated && r.recovered == Some(true)).count();
            format!("; {ok_joint} of the {of_joint} articulated ones, in joint space (refined towards their generalized force about the joint, joint physics), and {} of the {} others",
                report.recovered - ok_joint, attempted - of_joint)
        } else {
            String::new()
        }
    );
    for (h, t) in &report.per_hand {
        let tried = t.recovered + t.recovery_failures.values().sum::<usize>();
        println!("  {h}: {} of {tried} ({:.1} %)", t.recovered, crate::measure::percent(t.recovered, tried));
        for (why, n) in &t.recovery_failures {
            println!("    {n} not recovered: {why}");
        }
    }
    let recalls: Vec<f64> = results.iter().map(|r| r.nms_recall).filter(|r| r.is_finite()).collect();
    let recall = recalls.iter().sum::<f64>() / recalls.len().max(1) as f64;
    let tried: Vec<&ExampleResult> = results.iter().filter(|r| r.recovered.is_some()).collect();
    let seated = tried.iter().filter(|r| r.seats > 0).count();
    let fallback = tried.iter().filter(|r| r.init_iou.is_some()).count();
    println!(
        "  heatmap NMS recovers {:.1} % of the stored contacts; the hand was seated on them in {seated} of {} examples, {fallback} fell back to the rest-pose fit",
        100.0 * recall,
        tried.len()
    );
    println!(
        "  median CPU-ms per example: force step {:.3}, physics {:.3}, recovery from the heatmap {:.1}",
        report.median_ms["force_step"], report.median_ms["physics"], report.median_ms["recover"]
    );
    report.results = results;
    if let Some(path) = report_path {
        crate::rundir::atomic::write_atomic(path, &serde_json::to_vec_pretty(&report)?)?;
        println!("report: {}", path.display());
    }
    Ok(())
}

/// Example `e` on object record `obj` as the input of `contactforge refine`.
fn refine_input(obj: &ObjectRecord, e: &RigidExampleRecord) -> serde_json::Value {
    let mut input = serde_json::json!({
        "points": obj.points,
        "normals": obj.normals,
        "heatmap": e.heatmap,
        "friction": e.friction,
        "mesh": { "vertices": obj.mesh_vertices, "faces": obj.mesh_faces },
    });
    match (&obj.articulation, &e.joint) {
        (Some(a), Some((_, effort, _))) => {
            let revolute = a.joint_kind == JointKind::Revolute.as_str();
            let joint = Joint {
                kind: if revolute { JointKind::Revolute } else { JointKind::Prismatic },
                axis: a.joint_axis,
                origin: a.joint_origin,
                range: [0.0; 2],
            };
            input["joint"] = serde_json::json!({ "projection": articulated::projection(&joint), "effort": effort });
        }
        _ => input["wrench"] = serde_json::json!(e.wrench),
    }
    input
}

/// The label scene of an object record for a hand: its mesh, cloud, mass and inertia.
fn scene_of(obj: &ObjectRecord, hand: &LoadedHand) -> Result<Scene, SceneError> {
    let mesh = contactforge_stages::mesh::TriMesh {
        vertices: obj.mesh_vertices.iter().map(|v| v.map(f64::from)).collect(),
        faces: obj.mesh_faces.clone(),
    };
    let points: Vec<[f64; 3]> = obj.points.iter().map(|p| p.map(f64::from)).collect();
    let normals: Vec<[f64; 3]> = obj.normals.iter().map(|n| n.map(f64::from)).collect();
    let inertia = std::array::from_fn(|r| std::array::from_fn(|c| obj.inertia[3 * r + c]));
    let cell = contactforge_stages::rigid::grid_cell(&hand.model, &contactforge_stages::rigid::LabelParams::default());
    Scene::new(&mesh, &points, &normals, &obj.region_ids, obj.mass_kg, inertia, cell)
}

/// What the recovery from the heatmap alone found.
struct Recovery {
    /// None when the hand's config is not at hand.
    recovered: Option<bool>,
    reason: Option<String>,
    iterations: usize,
    ms_refine: f64,
    nms_recall: f64,
    init_iou: Option<f64>,
    seats: usize,
    refinements: usize,
}

/// Steps 1-4 from the heatmap alone ([`contactforge_stages::refine::recover`]): NMS contacts,
/// seats for the hand on them, refinement from each towards `aim` until `physics` with the
/// refined contacts and forces succeeds, else the rest-pose fit's refinement.
fn recover(
    obj: &ObjectRecord,
    e: &RigidExampleRecord,
    found: &Found,
    aim: &wrench::Aim,
    physics: impl Fn(&Refined) -> physics::PhysicsCheck,
) -> Recovery {
    let points = cloud_of(obj);
    let extent = recover::extent(&points);
    let (hand, scene) = (found.hand, found.scene);
    let params = RecoverParams::default();
    let mut out = Recovery {
        recovered: None,
        reason: None,
        iterations: 0,
        ms_refine: 0.0,
        nms_recall: 0.0,
        init_iou: None,
        seats: 0,
        refinements: 0,
    };

    let t = thread_cpu_seconds();
    let label = LabelParams::default();
    // The same draws for every label of a hand, whatever the order labels are checked in.
    let mut rng = seed::rng(seed::derive(hand.model.seed, &["recover", &e.object_id, &e.scale_index.to_string()]));
    let got = recover::recover(scene, found.ctx, &label, &e.heatmap, e.friction, aim, &params, |r| physics(r).success, &mut rng);
    out.ms_refine = (thread_cpu_seconds() - t) * 1e3;
    // How many stored contacts the recovery's NMS found again: a pick within half the
    // heatmap's width (extent / 25) of it.
    let near = extent / 50.0;
    let again = e.contact_ids.iter().filter(|&&c| got.contacts.iter().any(|&p| (points[p] - points[c as usize]).norm() <= near)).count();
    out.nms_recall = again as f64 / e.contact_ids.len().max(1) as f64;
    out.init_iou = got.fallback_iou;
    out.seats = got.seats;
    out.refinements = got.refinements;
    let Some(r) = got.refined else {
        out.recovered = Some(false);
        out.reason = Some("NMS found no contact in the heatmap".into());
        return out;
    };
    out.iterations = r.iterations;
    // A refinement that stops short of a 1e-6 residual with its fingertips on the surface still
    // recovers the label when its forces produce the target motion: physics decides (a grasp of
    // one or two contacts seldom matches all six wrench components exactly once its contacts
    // moved from the stored ones).
    let failure = if got.accepted {
        None
    } else if r.retreated {
        Some("refinement: every grasp it reached penetrates the object".to_string())
    } else if r.contact_error >= params.refine.contact_distance {
        Some("refinement: fingertips did not reach the surface".into())
    } else if r.penetration > params.refine.penetration_tolerance {
        Some("refinement: the hand penetrates the object".into())
    } else if hand.model.self_collides(&hand.model.poses(&r.q)) {
        Some("refinement: fingers collide".into())
    } else {
        Some(format!(
            "physics with the refined forces: mean point distance above {} mm{}",
            PHYSICS_TOLERANCE * 1e3,
            if r.converged { "" } else { " after an unconverged refinement" }
        ))
    };
    out.recovered = Some(failure.is_none());
    out.reason = failure;
    out
}

impl ExampleResult {
    /// The physics check with the stored forces decides `validated` (timed); `why` words a miss.
    fn judge_stored(&mut self, check: impl FnOnce() -> physics::PhysicsCheck, why: impl FnOnce(&physics::PhysicsCheck) -> String) {
        let t = thread_cpu_seconds();
        let c = check();
        self.ms_physics = (thread_cpu_seconds() - t) * 1e3;
        self.physics_mean_error_m = c.mean_error;
        if c.success {
            self.validated = true;
        } else {
            self.reason = Some(why(&c));
        }
    }

    fn with_recovery(self, r: Recovery) -> ExampleResult {
        ExampleResult {
            recovered: r.recovered,
            recovery_reason: r.reason,
            refine_iterations: r.iterations,
            ms_refine: r.ms_refine,
            nms_recall: r.nms_recall,
            init_iou: r.init_iou,
            seats: r.seats,
            refinements: r.refinements,
            ..self
        }
    }

    fn new(shard: &str, index: usize, e: &RigidExampleRecord) -> ExampleResult {
        ExampleResult {
            shard: shard.into(),
            index,
            object_id: e.object_id.clone(),
            hand: e.hand.clone(),
            articulated: e.joint.is_some(),
            validated: false,
            reason: None,
            recovered: None,
            recovery_reason: None,
            refine_iterations: 0,
            ms_refine: 0.0,
            wrench_residual: f64::NAN,
            physics_mean_error_m: f64::NAN,
            nms_recall: f64::NAN,
            init_iou: None,
            seats: 0,
            refinements: 0,
            ms_force: 0.0,
            ms_physics: 0.0,
        }
    }
}

/// The force step at the stored contacts for the stored wrench. Records its time and relative
/// residual in `result`, and the reason when it fails.
fn stored_force_step(e: &RigidExampleRecord, result: &mut ExampleResult) -> Option<(Vec<Point3<f64>>, wrench::ForceStep)> {
    let contacts: Vec<Point3<f64>> = e.contact_points.iter().map(|p| Point3::from(*p)).collect();
    let cn: Vec<Vector3<f64>> = e.contact_normals.iter().map(|n| Vector3::from(*n)).collect();
    let w = Vector6::from_row_slice(&e.wrench);
    let t = thread_cpu_seconds();
    let step = wrench::solve(&contacts, &cn, e.friction, &Point3::origin(), &wrench::Aim::Wrench(w));
    result.ms_force = (thread_cpu_seconds() - t) * 1e3;
    let Some(step) = step else {
        result.reason = Some("force step: solver failed".into());
        return None;
    };
    result.wrench_residual = step.residual / w.norm().max(1e-12);
    if result.wrench_residual > WRENCH_TOLERANCE {
        result.reason = Some(format!("force step cannot reach the wrench within {WRENCH_TOLERANCE:e} (relative)"));
        return None;
    }
    Some((contacts, step))
}

/// An articulated label, in joint space: the force step at its stored contacts reproduces its
/// wrench; that wrench's generalized force about the object's joint (recomputed from the
/// joint's axis and origin) is the stored effort; and rapier, with the base fixed and the part
/// on the joint, moves the cloud onto the target within 1 mm under those forces. Recovery
/// refines towards that generalized force (the refinement's joint-space mode) and runs the
/// same joint physics with the refined forces.
fn validate_joint(shard: &str, index: usize, obj: &ObjectRecord, e: &RigidExampleRecord, found: &Found) -> ExampleResult {
    let mut result = ExampleResult::new(shard, index, e);
    let (Some(a), Some((_, effort, _))) = (&obj.articulation, &e.joint) else {
        result.reason = Some("articulated example on an object record without a joint".into());
        return result;
    };
    let (points, target) = cloud_and_target(obj, e);
    let revolute = a.joint_kind == JointKind::Revolute.as_str();
    let axis = Vector3::from(a.joint_axis).normalize();
    let origin = Point3::from(a.joint_origin);
    let joint = Joint {
        kind: if revolute { JointKind::Revolute } else { JointKind::Prismatic },
        axis: a.joint_axis,
        origin: a.joint_origin,
        range: [0.0; 2],
    };
    let projection = Vector6::from(articulated::projection(&joint));
    let body = physics::JointBody {
        revolute,
        axis,
        origin,
        part_mass: a.part_mass_kg,
        part_com: Point3::from(a.part_com),
        part_inertia: Matrix3::from_row_slice(&a.part_inertia),
    };
    let part: Vec<bool> = a.part_ids.iter().map(|&p| p == 1).collect();
    let joint_physics = |contacts: &[Point3<f64>], forces: &[Vector3<f64>]| {
        physics::check_joint(&points, &part, &target, &body, contacts, forces, e.dt, PHYSICS_STEPS, PHYSICS_TOLERANCE)
    };
    let aim = wrench::Aim::Joint { projection, effort: *effort };
    result = result.with_recovery(recover(obj, e, found, &aim, |r| joint_physics(&r.contact_points, &r.forces)));
    if let Some(why) = hand_geometry_fault(e, found) {
        result.reason = Some(why);
        return result;
    }

    let Some((contacts, step)) = stored_force_step(e, &mut result) else { return result };
    let recomputed = projection.dot(&Vector6::from_row_slice(&e.wrench));
    if (recomputed - effort).abs() > 1e-9 * effort.abs().max(1e-9) {
        result.reason = Some(format!("the wrench's generalized force about the joint is {recomputed:.6e}, the label says {effort:.6e}"));
        return result;
    }
    result.judge_stored(
        || joint_physics(&contacts, &step.forces),
        |c| format!("joint physics: mean point distance {:.2} mm above {} mm", c.mean_error * 1e3, PHYSICS_TOLERANCE * 1e3),
    );
    result
}

/// A rigid label: the force step at its stored contacts reproduces its wrench and those forces
/// move the object onto the target (validated); and the recovery from its heatmap towards the
/// stored wrench, judged by the same physics.
fn validate_one(shard: &str, index: usize, obj: &ObjectRecord, e: &RigidExampleRecord, found: &Found) -> ExampleResult {
    let (points, target) = cloud_and_target(obj, e);
    let inertia = Matrix3::from_row_slice(&obj.inertia);
    let rigid_physics = |contacts: &[Point3<f64>], forces: &[Vector3<f64>]| {
        physics::check(&points, &target, obj.mass_kg, &inertia, contacts, forces, e.dt, PHYSICS_STEPS, PHYSICS_TOLERANCE)
    };
    let aim = wrench::Aim::Wrench(Vector6::from_row_slice(&e.wrench));
    let mut result =
        ExampleResult::new(shard, index, e).with_recovery(recover(obj, e, found, &aim, |r| rigid_physics(&r.contact_points, &r.forces)));
    if let Some(why) = hand_geometry_fault(e, found) {
        result.reason = Some(why);
        return result;
    }

    // Force step at the stored contacts for the stored wrench, then physics with its forces.
    let Some((contacts, step)) = stored_force_step(e, &mut result) else { return result };
    result.judge_stored(
        || rigid_physics(&contacts, &step.forces),
        |_| format!("physics: mean point distance above {} mm", PHYSICS_TOLERANCE * 1e3),
    );
    result
}

/// The stored hand pose judged on the exact geometry: no link deeper than 1 mm in the object
/// (both ways), no link pair outside the allowed-collision matrix overlapping by more than 1 mm.
fn hand_geometry_fault(e: &RigidExampleRecord, found: &Found) -> Option<String> {
    let (hand, scene) = (found.hand, found.scene);
    let m = &hand.model;
    if e.joint_pos.len() != m.kin.dof() {
        return Some(format!("{} joint values for a hand with {}", e.joint_pos.len(), m.kin.dof()));
    }
    let pose = contactforge_stages::rigid::palm_isometry(&e.palm_pose);
    let world: Vec<_> = m.poses(&e.joint_pos).into_iter().map(|p| pose * p).collect();
    let all: Vec<usize> = (0..m.kin.links.len()).collect();
    let depth = contactforge_stages::rigid::exact::object_depth(scene, m, &world, &all);
    if depth > JUDGE_PENETRATION {
        return Some(format!("hand penetrates the object by {:.1} mm (exact geometry)", depth * 1e3));
    }
    if let Some((a, b, d)) = m.exact.deepest(&world, None).filter(|w| w.2 > contactforge_stages::hand::SELF_COLLISION_TOLERANCE) {
        return Some(format!("links `{}` and `{}` overlap by {:.1} mm", m.kin.links[a].name, m.kin.links[b].name, d * 1e3));
    }
    None
}

/// Deepest hand-object penetration a label may have (m).
const JUDGE_PENETRATION: f64 = 1e-3;

/// The object record's cloud, and where the example's target motion takes it.
fn cloud_and_target(obj: &ObjectRecord, e: &RigidExampleRecord) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
    let points = cloud_of(obj);
    let target = points.iter().zip(&e.target_motion).map(|(p, m)| p + Vector3::new(m[0] as f64, m[1] as f64, m[2] as f64)).collect();
    (points, target)
}

fn cloud_of(obj: &ObjectRecord) -> Vec<Point3<f64>> {
    obj.points.iter().map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect()
}
