//! `contactforge bench-refine`: the paper's Table II protocol on our own labels. For each
//! ground-truth grasp: palm moved 30 cm back, turned by a random rotation of up to 60 degrees and
//! shifted by up to 5 cm, fingers at rest (a failed attempt is retried once from the palm pose
//! fitting the rest fingertips onto the contacts); refine towards the label's target wrench
//! (task-oriented) and towards force closure. Success is the paper's rigid success: fingertips
//! within 5 mm of the surface, no hand sample deeper than 1 mm in the object, no finger-finger
//! sphere collision, and (task-oriented) the refined forces push the object in rapier onto the
//! target cloud within 1 mm mean distance; force closure, having no motion, must converge
//! (wrench residual < 1e-6). The share of task-oriented refinements that also converge is
//! printed too.
//!
//! Then recovery from the heatmap alone, what `validate` runs on stored labels and users run on
//! a network's output (NMS contacts, seats for the hand, refinement, physics towards the
//! label's wrench; no ground-truth pose), on each label's clean heatmap and on degraded copies:
//! blurred over the cloud, binarised at 0.5, contacts shifted 5 and 10 mm along the surface,
//! and a spurious blob away from the contacts.
//!
//! Articulated labels (the built-in lidded boxes, drawers and doors) get the same protocol in
//! joint space: the refinement aims at the label's generalized force about the joint, and the
//! joint physics (base fixed, the part on its joint) judges the refined forces.

use crate::input::hands::{self, LoadedHand};
use crate::input::recipe::Recipe;
use crate::measure::{median, thread_cpu_seconds};
use contactforge_stages::articulated::JointKind;
use contactforge_stages::object::{label_scene, Cloud, Prepared};
use contactforge_stages::refine::noise;
use contactforge_stages::refine::optimize::{refine_with_restart, RefineParams, Refined};
use contactforge_stages::refine::physics::{self, SUCCESS_STEPS as PHYSICS_STEPS, SUCCESS_TOLERANCE as PHYSICS_TOLERANCE};
use contactforge_stages::refine::recover::{self, RecoverParams};
use contactforge_stages::refine::wrench::Aim;
use contactforge_stages::rigid::forces::Motion;
use contactforge_stages::rigid::scene::Scene;
use contactforge_stages::rigid::{dense, generate, grid_cell, palm_isometry, Grasp, HandContext, LabelParams};
use contactforge_stages::seed;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use rayon::prelude::*;
use std::path::PathBuf;

pub fn bench_refine(
    meshes: &std::path::Path,
    hands_cfg: &[PathBuf],
    objects: usize,
    articulated: usize,
    examples: usize,
    list_failures: bool,
) -> anyhow::Result<()> {
    let (recipe, objects_ready) = crate::bench::labels::preprocess(meshes, objects)?;
    let jointed = if articulated == 0 {
        Vec::new()
    } else {
        let r = Recipe::parse(&format!("name = \"bench\"\n[[sources]]\narticulated = {{ count = {articulated} }}\n"))?;
        crate::bench::labels::preprocess_recipe(&r)?
    };
    println!(
        "refinement, Table II protocol: {} objects and {} articulated ones (lidded box, drawer, door) x 2 scales, up to {examples} ground-truth grasps each",
        objects_ready.len(),
        jointed.len()
    );
    println!("(start: palm 30 cm back along its approach axis, random rotation <= 60 deg, shift <= 5 cm, fingers at rest;");
    println!(" an attempt that fails is retried once from the palm pose fitting the rest fingertips onto the contacts;");
    println!(" success: on the surface, penetration <= 1 mm, no finger collision, and physics reaches the target within 1 mm (task) or the residual < 1e-6 (force closure);");
    println!(
        " articulated labels are refined towards their generalized force about the joint and judged by the joint physics, the base fixed)"
    );
    for h in hands_cfg {
        let hand: LoadedHand = hands::load(h)?;
        let params = LabelParams { examples, ..LabelParams::default() };
        let ctx = HandContext::new(&hand.model, &params);
        let cell = grid_cell(&hand.model, &params);
        let cases = |ready: &[crate::bench::labels::Preprocessed]| -> anyhow::Result<Vec<Case>> {
            let mut out = Vec::new();
            for o in ready {
                for s in [0.1, 0.2] {
                    out.push(Case::new(&o.prepared, &o.cloud, recipe.objects.density, s, cell)?);
                }
            }
            Ok(out)
        };
        let (rigid, joints) = (cases(&objects_ready)?, cases(&jointed)?);
        let mut rng = seed::rng(9);
        // Ground-truth grasps of each case, each refined on the Table II protocol as it comes.
        let mut label_all = |cases: &[Case]| {
            let mut labels = Vec::new();
            let mut table = TableTwo::default();
            for (s, case) in cases.iter().enumerate() {
                let (grasps, _) = generate(&case.scene, &ctx, &params, &mut rng);
                for g in &grasps {
                    table.attempt(case, &hand, g, list_failures, &mut rng);
                }
                labels.extend(grasps.into_iter().map(|g| (s, g)));
            }
            (labels, table)
        };
        let (rigid_labels, table) = label_all(&rigid);
        let (joint_labels, joint_table) = label_all(&joints);
        table.print(&hand.model.name, "");
        if !joints.is_empty() {
            joint_table.print(&hand.model.name, "articulated, ");
        }
        recoveries(&rigid, &rigid_labels, &ctx, "recover").print(&hand.model.name, "");
        if !joints.is_empty() {
            recoveries(&joints, &joint_labels, &ctx, "recover-joint").print(&hand.model.name, "articulated, ");
        }
    }
    Ok(())
}

/// One object at one size as the bench judges it: its label scene, and for an articulated
/// object the joint physics (the moving part on its joint, the base fixed) and which cloud points
/// move.
struct Case {
    scene: Scene,
    joint: Option<(physics::JointBody, Vec<bool>)>,
}

impl Case {
    fn new(prepared: &Prepared, cloud: &Cloud, density: f64, s: f64, cell: f64) -> anyhow::Result<Case> {
        let scene = label_scene(prepared, cloud, density, s, cell)?;
        let joint = prepared.articulation.as_ref().map(|a| {
            let a = a.scaled(s);
            let body = physics::JointBody {
                revolute: a.joint.kind == JointKind::Revolute,
                axis: Vector3::from(a.joint.axis).normalize(),
                origin: Point3::from(a.joint.origin),
                part_mass: a.part.volume * density,
                part_com: Point3::from(a.part.center_of_mass),
                part_inertia: Matrix3::from_fn(|r, c| a.part.inertia_unit_density[r][c] * density),
            };
            (body, cloud.part_ids.iter().map(|&p| p == 1).collect())
        });
        Ok(Case { scene, joint })
    }

    /// Where the label's motion takes each cloud point (on an articulated object only the
    /// part's points move).
    fn targets(&self, g: &Grasp) -> Vec<Point3<f64>> {
        let motion = Motion { translation: Vector3::from(g.translation), rotation: Vector3::from(g.rotation) };
        match &self.joint {
            Some((_, part)) => self.scene.points.iter().zip(part).map(|(p, &on)| if on { motion.apply(p) } else { *p }).collect(),
            None => self.scene.points.iter().map(|p| motion.apply(p)).collect(),
        }
    }

    /// What a refinement aims at for this label, `scale` times smaller: the wrench, or on an
    /// articulated object the generalized force about the joint.
    fn aim(&self, g: &Grasp, scale: f64) -> Aim {
        match &g.joint {
            Some(j) => Aim::Joint { projection: Vector6::from(j.projection), effort: j.effort / scale },
            None => Aim::Wrench(Vector6::from_row_slice(&g.wrench) / scale),
        }
    }

    /// Whether `forces` at `contacts` move the object (or its part) onto `targets` within 1 mm.
    fn reaches(&self, targets: &[Point3<f64>], dt: f64, contacts: &[Point3<f64>], forces: &[Vector3<f64>]) -> bool {
        let s = &self.scene;
        match &self.joint {
            Some((body, part)) => {
                physics::check_joint(&s.points, part, targets, body, contacts, forces, dt, PHYSICS_STEPS, PHYSICS_TOLERANCE).success
            }
            None => physics::check(&s.points, targets, s.mass, &s.inertia, contacts, forces, dt, PHYSICS_STEPS, PHYSICS_TOLERANCE).success,
        }
    }
}

/// Table II tallies of one hand on one set of objects.
#[derive(Default)]
struct TableTwo {
    n: usize,
    ok_task: usize,
    n_fc: usize,
    ok_fc: usize,
    converged_task: usize,
    ms: Vec<f64>,
    reasons: std::collections::BTreeMap<&'static str, usize>,
}

impl TableTwo {
    /// Refine one ground-truth grasp from the perturbed start, task-oriented and (where its
    /// contacts admit it) towards force closure, and judge each.
    fn attempt(&mut self, case: &Case, hand: &LoadedHand, g: &Grasp, list_failures: bool, rng: &mut impl Rng) {
        let refine_params = RefineParams::default();
        let truth = palm_isometry(&g.palm_pose);
        let start = perturb(&truth, hand, rng);
        let tips: Vec<usize> = g.fingertip_ids.iter().map(|&t| t as usize).collect();
        let goals: Vec<Point3<f64>> = g.contact_points.iter().map(|p| Point3::from(*p)).collect();
        let targets = case.targets(g);
        self.n += 1;
        // The task aims at the unit wrench (the paper's target); force closure is asked only
        // of grasps whose contacts admit it.
        let scale = Vector6::from_row_slice(&g.wrench).norm();
        let task = case.aim(g, scale);
        let modes: Vec<(&str, Aim)> = if g.closure_forces.is_some() {
            self.n_fc += 1;
            vec![("task", task), ("closure", Aim::ForceClosure)]
        } else {
            vec![("task", task)]
        };
        for (mode, aim) in modes {
            let t0 = thread_cpu_seconds();
            let r = refine_with_restart(
                &case.scene,
                &hand.model,
                start,
                hand.model.rest.clone(),
                &tips,
                &goals,
                g.friction,
                &aim,
                &refine_params,
            );
            self.ms.push((thread_cpu_seconds() - t0) * 1e3);
            let verdict = judge(case, hand, g, scale, &targets, &aim, &r, &refine_params);
            // Converged implies on the surface, no penetration and no finger collision.
            if mode == "task" && r.converged {
                self.converged_task += 1;
            }
            match verdict {
                Ok(()) if mode == "task" => self.ok_task += 1,
                Ok(()) => self.ok_fc += 1,
                Err(why) => {
                    *self.reasons.entry(why).or_default() += 1;
                    if list_failures {
                        let off: Vec<String> =
                            r.contact_points.iter().zip(&goals).map(|(a, b)| format!("{:.1}", (a - b).norm() * 1e3)).collect();
                        println!("  failed {mode}: {why}; {} contacts, wrench residual {:.1e}, fingertips within {:.1} mm of the surface, {} iterations, penetration {:.2} mm, contacts [{}] mm from their goals",
                            tips.len(), r.residual, r.contact_error * 1e3, r.iterations, r.penetration * 1e3, off.join(", "));
                    }
                }
            }
        }
    }

    fn print(&self, hand: &str, what: &str) {
        let closure = if self.n_fc == 0 {
            "no force-closure grasps among them".to_string()
        } else {
            format!("force closure {:.1} % of the {} force-closure ones", crate::measure::percent(self.ok_fc, self.n_fc), self.n_fc)
        };
        println!("\n{hand}: {what}success task-oriented {:.1} % of {} grasps, {closure} (paper, LeapHand: 91.9 / 95.1 %; our target for LeapHand >= 95 / 95); median {:.1} CPU-ms per refinement (target <= 50)",
            crate::measure::percent(self.ok_task, self.n), self.n, median(self.ms.clone()));
        println!(
            "  task-oriented refinements that also reach a wrench residual below 1e-6: {:.1} %",
            crate::measure::percent(self.converged_task, self.n)
        );
        println!("  failures: {}", self.reasons.iter().map(|(r, c)| format!("{r} {c}")).collect::<Vec<_>>().join(", "));
    }
}

/// Recovery of every label from its heatmaps, one label per task (each seeded by its index and
/// `stream`: the same at any thread count).
fn recoveries(cases: &[Case], labels: &[(usize, Grasp)], ctx: &HandContext, stream: &str) -> Recoveries {
    let parts: Vec<Recoveries> = labels
        .par_iter()
        .enumerate()
        .map(|(i, (s, g))| {
            let mut one = Recoveries::default();
            one.add(&cases[*s], ctx, g, &mut seed::rng(seed::derive(9, &[stream, &i.to_string()])));
            one
        })
        .collect();
    let mut all = Recoveries::default();
    for p in parts {
        all.merge(p);
    }
    all
}

/// The heatmap variants recovery is measured on: the label's own, and degraded the way a
/// network's output is.
const VARIANTS: [&str; 6] = ["clean", "blurred", "binarised", "shifted 5 mm", "shifted 10 mm", "spurious blob"];

/// Recovery from the heatmap alone (what `validate` runs: NMS, seats, refinement, physics
/// towards the label's wrench), per heatmap variant.
#[derive(Default)]
struct Recoveries {
    tried: [usize; VARIANTS.len()],
    recovered: [usize; VARIANTS.len()],
    /// Milliseconds per recovered clean label.
    ms: Vec<f64>,
}

impl Recoveries {
    fn add(&mut self, case: &Case, ctx: &HandContext, g: &Grasp, rng: &mut impl Rng) {
        let (scene, hand) = (&case.scene, ctx.hand);
        let heat = dense(g, &scene.view(), hand).heatmap;
        let ids: Vec<usize> = g.contact_ids.iter().map(|&i| i as usize).collect();
        let shifted = |moved: Vec<usize>| {
            let mut h = g.clone();
            h.contact_ids = moved.iter().map(|&i| i as u32).collect();
            dense(&h, &scene.view(), hand).heatmap
        };
        let extent = recover::extent(&scene.points);
        let blob = noise::far_point(&scene.points, &ids, extent / 5.0, rng)
            .map_or_else(|| heat.clone(), |c| noise::add_blob(&heat, &scene.points, &scene.points[c], extent / 25.0, 0.8));
        let variants = [
            heat.clone(),
            noise::blur(&heat, &scene.graph, 3),
            noise::binarize(&heat, 0.5),
            shifted(noise::shift_contacts(&scene.points, &scene.normals, &ids, 0.005, rng)),
            shifted(noise::shift_contacts(&scene.points, &scene.normals, &ids, 0.010, rng)),
            blob,
        ];
        let targets = case.targets(g);
        let aim = case.aim(g, 1.0);
        let label = LabelParams::default();
        let params = RecoverParams::default();
        for (v, h) in variants.iter().enumerate() {
            let t0 = thread_cpu_seconds();
            let push = |r: &Refined| case.reaches(&targets, g.dt, &r.contact_points, &r.forces);
            let found = recover::recover(scene, ctx, &label, h, g.friction, &aim, &params, push, rng);
            self.tried[v] += 1;
            self.recovered[v] += usize::from(found.accepted);
            if v == 0 && found.accepted {
                self.ms.push((thread_cpu_seconds() - t0) * 1e3);
            }
        }
    }

    fn merge(&mut self, o: Recoveries) {
        for v in 0..VARIANTS.len() {
            self.tried[v] += o.tried[v];
            self.recovered[v] += o.recovered[v];
        }
        self.ms.extend(o.ms);
    }

    fn print(&self, hand: &str, what: &str) {
        let rates: Vec<String> = VARIANTS
            .iter()
            .enumerate()
            .map(|(v, name)| format!("{name} {:.1} %", crate::measure::percent(self.recovered[v], self.tried[v])))
            .collect();
        println!(
            "  {hand}: {what}recovered from the heatmap alone (NMS, seats, refinement, physics) of {} labels: {}; median {:.1} CPU-ms per recovered clean label (target <= 20)",
            self.tried[0],
            rates.join(", "),
            median(self.ms.clone())
        );
    }
}

/// The paper's rigid success for one refinement, or why it failed: a penetration-free grasp on
/// the surface whose forces move the object onto the target (task-oriented; its forces aim at
/// the unit wrench, so they are scaled by the label's wrench norm for the push), or that
/// converges (force closure, which has no motion to reach).
fn judge(
    case: &Case,
    hand: &LoadedHand,
    g: &Grasp,
    scale: f64,
    targets: &[Point3<f64>],
    aim: &Aim,
    r: &Refined,
    params: &RefineParams,
) -> Result<(), &'static str> {
    // `r.penetration` is the deepest of all the hand's collision samples.
    let penetrates = r.penetration > params.penetration_tolerance;
    let crossed = hand.model.self_collides(&hand.model.poses(&r.q));
    let on_surface = !r.retreated && r.contact_error < params.contact_distance;
    let reached = match aim {
        Aim::ForceClosure => r.converged,
        _ if on_surface => {
            let forces: Vec<Vector3<f64>> = r.forces.iter().map(|f| f * scale).collect();
            case.reaches(targets, g.dt, &r.contact_points, &forces)
        }
        _ => false,
    };
    if r.retreated {
        Err("no penetration-free grasp reached")
    } else if !on_surface {
        Err("fingertips off the surface")
    } else if penetrates {
        Err("penetration")
    } else if crossed {
        Err("finger-finger collision")
    } else if !reached && !matches!(aim, Aim::ForceClosure) {
        Err("physics misses the target")
    } else if !reached {
        Err("wrench residual")
    } else {
        Ok(())
    }
}

fn perturb(truth: &Isometry3<f64>, hand: &LoadedHand, rng: &mut impl Rng) -> Isometry3<f64> {
    let approach = truth.rotation * hand.model.approach.into_inner();
    let axis = Unit::new_normalize(Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
    let turn = UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.0..60f64.to_radians()));
    let shift = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize()
        * rng.random_range(0.0..0.05);
    let origin = Point3::from(truth.translation.vector) - approach * 0.3 + shift;
    Isometry3::from_parts(Translation3::from(origin.coords), turn * truth.rotation)
}
