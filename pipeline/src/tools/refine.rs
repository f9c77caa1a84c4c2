//! `contactforge refine <input.json> --hand <config>`: one input from outside (a trained
//! network's output, say): an object cloud with inward normals, a contact heatmap, a target
//! wrench (none for force closure, or a generalized force about an articulated object's
//! joint) and a friction coefficient, and optionally the object's mesh. Prints NMS contacts, the
//! rest-pose palm fit with its fingertip assignment, and friction-cone forces for the wrench at
//! the contacts; with a mesh, also what `validate`'s recovery does (the hand seated on the
//! contacts, then the iterative wrench-based refinement: palm pose, joints, forces, residual),
//! which needs the surface's exact distance. `validate --failures DIR` writes the labels it could
//! not recover in this input format.

use crate::input::hands;
use contactforge_stages::refine::{init, nms, recover, wrench};
use contactforge_stages::rigid::scene::Scene;
use nalgebra::{Point3, Vector3, Vector6};
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Input {
    points: Vec<[f64; 3]>,
    normals: Vec<[f64; 3]>,
    heatmap: Vec<f32>,
    /// Target wrench about the cloud's origin; absent for force closure (w = 0, normalized).
    #[serde(default)]
    wrench: Option<[f64; 6]>,
    /// Articulated objects, instead of `wrench`: reach the generalized force `effort` about the
    /// joint, `projection . wrench` (for a revolute joint with unit axis a through o:
    /// [o x a, a]; prismatic: [a, 0]).
    #[serde(default)]
    joint: Option<JointInput>,
    #[serde(default = "default_friction")]
    friction: f64,
    /// The object's surface, in the cloud's frame: enables the refinement.
    #[serde(default)]
    mesh: Option<MeshInput>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointInput {
    projection: [f64; 6],
    effort: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshInput {
    vertices: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
}

fn default_friction() -> f64 {
    0.5
}

pub fn refine(input: &Path, hand_config: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(input).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", input.display()))?;
    let inp: Input = serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", input.display()))?;
    anyhow::ensure!(
        inp.points.len() == inp.normals.len() && inp.points.len() == inp.heatmap.len() && !inp.points.is_empty(),
        "{}: points, normals and heatmap must have the same, non-zero length ({}, {}, {})",
        input.display(),
        inp.points.len(),
        inp.normals.len(),
        inp.heatmap.len()
    );
    let hand = hands::load(hand_config)?;
    let points: Vec<Point3<f64>> = inp.points.iter().map(|p| Point3::from(*p)).collect();
    let normals: Vec<Vector3<f64>> = inp.normals.iter().map(|n| Vector3::from(*n).normalize()).collect();
    let (lo, hi) =
        points.iter().fold((Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)), |(a, b), p| (a.inf(&p.coords), b.sup(&p.coords)));
    let extent = (hi - lo).max();
    let graph = contactforge_stages::rigid::scene::knn_graph(&points, contactforge_stages::rigid::scene::GRAPH_NEIGHBOURS);
    let nms_params = contactforge_stages::refine::recover::NmsParams::default();
    let contacts = nms::nms(&points, &graph, &inp.heatmap, hand.model.tips.len(), extent * nms_params.radius, nms_params.threshold);
    anyhow::ensure!(!contacts.is_empty(), "the heatmap has no point above 0.5: nothing to grasp");
    let start = init::initialize(&hand.model, &points, &normals, &inp.heatmap, &contacts, extent / 25.0)
        .ok_or_else(|| anyhow::anyhow!("palm initialization failed"))?;
    let cp: Vec<Point3<f64>> = contacts.iter().map(|&i| points[i]).collect();
    let cn: Vec<Vector3<f64>> = contacts.iter().map(|&i| normals[i]).collect();
    let aim = match (&inp.wrench, &inp.joint) {
        (Some(_), Some(_)) => anyhow::bail!("{}: give either `wrench` or `joint`, not both", input.display()),
        (Some(w), None) => wrench::Aim::Wrench(Vector6::from_row_slice(w)),
        (None, Some(j)) => wrench::Aim::Joint { projection: Vector6::from_row_slice(&j.projection), effort: j.effort },
        (None, None) => wrench::Aim::ForceClosure,
    };
    let step =
        wrench::solve(&cp, &cn, inp.friction, &Point3::origin(), &aim).ok_or_else(|| anyhow::anyhow!("the force step did not solve"))?;
    let t = start.palm_pose.translation.vector;
    let q = start.palm_pose.rotation.coords;
    let refined = match &inp.mesh {
        Some(m) => {
            let mesh = contactforge_stages::mesh::TriMesh { vertices: m.vertices.clone(), faces: m.faces.clone() };
            // Mass and inertia do not enter the refinement; the scene needs some.
            let cell = contactforge_stages::rigid::grid_cell(&hand.model, &contactforge_stages::rigid::LabelParams::default());
            let scene = Scene::new(
                &mesh,
                &inp.points,
                &inp.normals,
                &vec![0; inp.points.len()],
                1.0,
                [[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 1e-3]],
                cell,
            )
            .map_err(|e| anyhow::anyhow!("{}: mesh: {e}", input.display()))?;
            // What validate's recovery runs, without a target to push towards: the first seat
            // (or, failing every seat, the rest-pose fit) whose refinement ends in a grasp.
            let label = contactforge_stages::rigid::LabelParams::default();
            let ctx = contactforge_stages::rigid::HandContext::new(&hand.model, &label);
            let params = recover::RecoverParams::default();
            let mut rng = contactforge_stages::seed::rng(contactforge_stages::seed::derive(hand.model.seed, &["refine"]));
            let found = recover::recover(&scene, &ctx, &label, &inp.heatmap, inp.friction, &aim, &params, |_| true, &mut rng);
            let Some(r) = found.refined else { anyhow::bail!("no contact in the heatmap") };
            let (rt, rq) = (r.palm_pose.translation.vector, r.palm_pose.rotation.coords);
            serde_json::json!({
                "seats_tried": found.seats,
                "fingertips": found.tips,
                "grasp": r.has_grasp(&params.refine),
                "converged": r.converged,
                "iterations": r.iterations,
                "palm_pose": [rt.x, rt.y, rt.z, rq[0], rq[1], rq[2], rq[3]],
                "joints": r.q,
                "contact_points": r.contact_points.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
                "contact_normals": r.contact_normals.iter().map(|n| [n.x, n.y, n.z]).collect::<Vec<_>>(),
                "forces": r.forces.iter().map(|f| [f.x, f.y, f.z]).collect::<Vec<_>>(),
                "wrench_residual": r.residual,
                "fingertip_distance_max": r.contact_error,
                "penetration": r.penetration,
                "retreated": r.retreated,
            })
        }
        None => serde_json::json!(null),
    };
    let out = serde_json::json!({
        "contacts": contacts,
        "fingertips": start.assignment,
        "palm_pose": [t.x, t.y, t.z, q[0], q[1], q[2], q[3]],
        "init_iou": start.iou,
        "forces": step.forces.iter().map(|f| [f.x, f.y, f.z]).collect::<Vec<_>>(),
        "wrench_residual": step.residual,
        "mode": match aim { wrench::Aim::Wrench(_) => "task", wrench::Aim::ForceClosure => "force_closure", wrench::Aim::Joint { .. } => "joint" },
        "refined": refined,
        "note": if inp.mesh.is_some() { "palm_pose and forces above: the rest-pose fit and the force step at the NMS contacts; refined: the hand seated on the contacts and refined from there (validate's recovery, without the physics check)" } else { "no mesh given: palm pose from fingertip fitting, forces from the exact-cone SOCP at the NMS contacts (add \"mesh\": {vertices, faces} to refine joints and pose)" },
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
